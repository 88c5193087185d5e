# Segmentation only on Cityscapes + BDD100K (Hendrycks & Gimpel's baseline, OoD score
# 1 - max softmax): no OoD images, no pastes, void ignored. Same stage-1 steps as the method.
_base_: base.yaml
name: cityscapes-bdd100k-baseline
data:
  ood: {part: none}
  void_is_ood: false
augmentation: {name: none}
stages:
  stage1:
    trainable: [encoder, seg_decoder]
    losses: {ce: 1.0}
    max_steps: 40000
    val_every_n_steps: 4000
    checkpoint_every_n_steps: 2000
