# finetune_idd.yaml with the OoD decoder retrained on the new domain: the segmentation stage
# with OoDCon on DomainMix pastes of the OoD dataset into the labelled IDD frames (as
# oodcon_domainmix.yaml trains on CamVid), then the OoD decoder alone with BCE.
_base_: [finetune_idd.yaml, ../parts/domainmix.yaml]
name: camvid-finetune-idd-ood
data:
  ood: {part: train}
stages:
  finetune:
    trainable: [encoder, seg_decoder, projection_head]
    losses: {ce: 1.0, oodcon: 1.0}
  ood_decoder:
    trainable: [ood_decoder]
    losses: {bce: 1.0}
    max_steps: 200
    lr: 0.001
    checkpoint_every_n_steps: 100
