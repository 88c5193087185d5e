from selseg.losses.bce import ood_bce
from selseg.losses.criterion import LOSS_TERMS, Criterion
from selseg.losses.feature_labels import majority_downsample, sample_balanced
from selseg.losses.kl_uniform import kl_to_uniform
from selseg.losses.oodcon import OoDConLoss, oodcon_loss
from selseg.losses.oodcon_streamed import streamed_oodcon_loss
from selseg.losses.pair_masks import anchor_masks, label_noise_keep, rejected_count
from selseg.losses.weighted_ce import enet_class_weights, weighted_cross_entropy

__all__ = ["ood_bce", "LOSS_TERMS", "Criterion", "majority_downsample", "sample_balanced", "kl_to_uniform",
           "OoDConLoss", "oodcon_loss", "streamed_oodcon_loss", "anchor_masks", "label_noise_keep", "rejected_count",
           "enet_class_weights", "weighted_cross_entropy"]
