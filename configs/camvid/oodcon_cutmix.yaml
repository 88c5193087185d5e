# The paper's method on CamVid: stage 1 = weighted CE + OoDCon (encoder, ASPP decoder,
# projection head); stage 2 = BCE on the OoD decoder only. Short CPU schedule (~15 min).
_base_: base.yaml
name: camvid-oodcon
stages:
  stage1:
    trainable: [encoder, seg_decoder, projection_head]
    losses: {ce: 1.0, oodcon: 1.0}
    max_steps: 600
    lr: 0.001
    weight_decay: 0.0001
    val_every_n_steps: 200
    checkpoint_every_n_steps: 100
  stage2:
    trainable: [ood_decoder]
    losses: {bce: 1.0}
    max_steps: 200
    lr: 0.001
    val_every_n_steps: 200
    checkpoint_every_n_steps: 100
