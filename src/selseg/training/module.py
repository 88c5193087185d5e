"""One LightningModule for every method and stage: the stage config says which parts train
and which loss terms apply."""

from __future__ import annotations

import random

import lightning as L
import numpy as np
import torch
from torch import nn

from selseg.conventions import IGNORE_INDEX, IN_DIST, OOD, UNLABELLED_NOT_OOD
from selseg.evaluation.confusion import ConfusionMatrix
from selseg.losses.criterion import Criterion
from selseg.model.class_mapped import mapped_outputs
from selseg.model.checkpoint import MODEL_PREFIX, checkpoint_version, migrate_state_dict
from selseg.training.freezing import apply_trainable, set_stage_modes


def initial_ood_target(seg: torch.Tensor, void_is_ood: bool) -> torch.Tensor:
    """OoD label of an unaugmented in-distribution batch: void (IGNORE_INDEX) pixels are OoD
    when ``void_is_ood``, else unlabelled; UNLABELLED_NOT_OOD pixels (void of a mixed dataset
    whose void is not OoD) unlabelled; every other pixel is in-distribution."""
    void = seg == IGNORE_INDEX
    target = torch.full_like(seg, IN_DIST, dtype=torch.uint8)
    target = target.masked_fill(void, OOD if void_is_ood else IGNORE_INDEX)
    return target.masked_fill(seg == UNLABELLED_NOT_OOD, IGNORE_INDEX)


class SelSegModule(L.LightningModule):
    """Trains one stage.

    Args:
        model: a :class:`~selseg.model.SelectiveSegmenter`.
        criterion: the stage's loss terms.
        augmentation: ``augmentation(batch, generator) -> batch``, applied to training
            batches on the device (after the loader).
        trainable: the model parts this stage updates; the others are frozen.
        lr, weight_decay, max_steps, lr_schedule: AdamW with poly (power 0.9) or constant lr.
        encoder_lr_factor: the encoder's learning rate is ``lr`` times this (e.g. 0.1 for an
            ImageNet encoder: fine-tuned more gently than the new heads).
        void_is_ood: void pixels are OoD pixels.
        num_classes: K, for the validation mIoU.
        metadata: stored in every checkpoint under ``"selseg"`` (class table, config).
        channels_last: feed images in NHWC memory format (the model should be converted too).
        compile: run the network through ``torch.compile`` (the weights stay in ``model``).
        class_map: the labels are in this map's target table and the network in its source:
            the loss terms and the validation read the grouped probabilities
            (:func:`~selseg.model.class_mapped.mapped_outputs`); ``num_classes`` is the target's.
    """

    def __init__(self, model: nn.Module, criterion: Criterion, augmentation, trainable: list[str], *,
                 lr: float, weight_decay: float, max_steps: int, lr_schedule: str, void_is_ood: bool,
                 num_classes: int, metadata: dict | None = None, channels_last: bool = False,
                 compile: bool = False, encoder_lr_factor: float = 1.0, class_map=None) -> None:
        super().__init__()
        self.model = model
        self.criterion = criterion
        self.augmentation = augmentation
        self.trainable = list(trainable)
        self.lr, self.weight_decay, self.max_steps, self.lr_schedule = lr, weight_decay, max_steps, lr_schedule
        self.encoder_lr_factor = encoder_lr_factor
        self.void_is_ood = void_is_ood
        self.num_classes = num_classes
        self.class_map = class_map
        self.metadata = metadata or {}
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        # kept out of the module tree, so parameters and state_dict keys stay those of `model`
        self.__dict__["_network"] = torch.compile(self.model) if compile else self.model
        self._val_confusion: ConfusionMatrix | None = None
        apply_trainable(self.model, self.trainable)

    def train(self, mode: bool = True):
        super().train(mode)
        if mode:
            set_stage_modes(self.model, self.trainable)
        return self

    def on_train_batch_start(self, batch, batch_idx: int) -> None:
        # Lightning restores the module modes it captured before validation, which can be
        # the previous stage's; re-assert this stage's modes before every step.
        set_stage_modes(self.model, self.trainable)

    def _inputs(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 or [0, 1] RGB, as the network takes it (it normalises), in the memory format."""
        return images.contiguous(memory_format=self.memory_format)

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return self._network(self._inputs(images), return_embeddings=False)

    def _prepare(self, batch: dict, stage: str) -> dict:
        batch = dict(batch)
        batch["ood_target"] = initial_ood_target(batch["seg"], self.void_is_ood)
        batch["seg"] = batch["seg"].masked_fill(batch["seg"] == UNLABELLED_NOT_OOD, IGNORE_INDEX)
        if stage == "train":
            batch = self.augmentation(batch)
        return batch

    def _common_step(self, batch: dict, stage: str) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        batch = self._prepare(batch, stage)
        # training computes only the logits the loss reads (stage 1 never runs the frozen OoD
        # decoder, stage 2 never the ASPP); validation also the segmentation, for the mIoU
        heads = self.criterion.heads if stage == "train" else tuple(dict.fromkeys(("seg_logits", *self.criterion.heads)))
        outputs = self._network(self._inputs(batch["image"]), return_embeddings=self.criterion.needs_embeddings,
                                heads=heads)
        if self.class_map is not None and "seg_logits" in outputs:
            outputs = mapped_outputs(outputs, self.class_map)
        terms = self.criterion(outputs, batch["seg"], batch["ood_target"])
        bs = batch["image"].shape[0]
        self.log_dict({f"{stage}/{k}": v.detach() for k, v in terms.items()}, batch_size=bs,
                      prog_bar=(stage == "train"), on_step=(stage == "train"), on_epoch=(stage != "train"),
                      sync_dist=(stage != "train"))
        return terms, {**outputs, "seg": batch["seg"]}

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        terms, _ = self._common_step(batch, "train")
        return terms["loss"]

    def on_validation_epoch_start(self) -> None:
        self._val_confusion = ConfusionMatrix(self.num_classes)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        _, outputs = self._common_step(batch, "val")
        self._val_confusion.update(outputs["seg_logits"].argmax(1), outputs["seg"])

    def on_validation_epoch_end(self) -> None:
        confusion = self.trainer.strategy.reduce(self._val_confusion.matrix.to(self.device), reduce_op="sum")
        # already pooled over ranks; every rank logs the same value
        self.log("val/miou", ConfusionMatrix.from_matrix(confusion).miou(), sync_dist=True)

    def configure_optimizers(self):
        trained = [p for p in self.model.parameters() if p.requires_grad]
        groups = [{"params": trained}]
        if self.encoder_lr_factor != 1.0:  # one group otherwise: checkpoints of earlier versions resume
            encoder = {id(p) for p in self.model.encoder.parameters()}
            groups = [g for g in ({"params": [p for p in trained if id(p) in encoder],
                                   "lr": self.lr * self.encoder_lr_factor},
                                  {"params": [p for p in trained if id(p) not in encoder]}) if g["params"]]
        optimizer = torch.optim.AdamW(groups, lr=self.lr, weight_decay=self.weight_decay)
        if self.lr_schedule == "constant":
            return optimizer
        poly = torch.optim.lr_scheduler.PolynomialLR(optimizer, total_iters=self.max_steps, power=0.9)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": poly, "interval": "step"}}

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["selseg"] = self.metadata
        # the random streams the augmentation and the loaders draw from, so that a resumed run
        # continues them (Lightning stores none)
        checkpoint["selseg_rng"] = rng_states()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # resuming from a checkpoint of an earlier version: its state dict in today's layout
        checkpoint["state_dict"] = migrate_state_dict(checkpoint["state_dict"], checkpoint_version(checkpoint),
                                                      MODEL_PREFIX)
        if "selseg_rng" in checkpoint:
            restore_rng_states(checkpoint["selseg_rng"])
        if getattr(self, "_trainer", None) is not None and self.trainer.world_size > 1:
            # a checkpoint of one device holds its training loader's epoch; DDP's loaders keep no
            # state (selseg.data.datamodule), so the interrupted epoch starts afresh there
            checkpoint.get("loops", {}).get("fit_loop", {}).get("state_dict", {}).pop("combined_loader", None)


def rng_states() -> dict:
    """torch's, numpy's and Python's global random states, as tensors and plain values (they
    load with ``weights_only=True``)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {"torch": torch.get_rng_state(), "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss,
                                                       cached], "python": random.getstate()}


def restore_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    kind, keys, pos, has_gauss, cached = states["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    version, state, gauss = states["python"]
    random.setstate((version, tuple(state), gauss))
