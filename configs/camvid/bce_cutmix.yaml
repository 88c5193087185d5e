# A BCE OoD head trained jointly with segmentation in one stage: the OoD decoder's gradient
# reaches the encoder (unlike OoDCon's stage 2). Score: its sigmoid. 600 steps.
_base_: base.yaml
name: camvid-bce-cutmix
stages:
  stage1:
    trainable: [encoder, seg_decoder, ood_decoder]
    losses: {ce: 1.0, bce: 1.0}
    max_steps: 600
    val_every_n_steps: 200
