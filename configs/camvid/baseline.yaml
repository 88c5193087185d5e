# Segmentation only (Hendrycks & Gimpel's baseline): in-distribution data only, no OoD images,
# no pastes, void pixels ignored (not OoD). Its OoD score is 1 - max softmax. Same 600
# segmentation steps as every method's (first) stage.
_base_: base.yaml
name: camvid-baseline
data:
  ood: {part: none}
  void_is_ood: false
augmentation: {name: none}
stages:
  stage1:
    trainable: [encoder, seg_decoder]
    losses: {ce: 1.0}
    max_steps: 600
    val_every_n_steps: 200
