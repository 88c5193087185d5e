# Outlier exposure at the segmentation output: weighted CE on in-distribution pixels +
# KL(uniform || softmax) on OoD pixels (pasted OoD crops and void), weight 0.5 as in
# Hendrycks et al.'s outlier exposure. Score: 1 - max softmax. One stage, 600 steps.
_base_: base.yaml
name: camvid-kl-cutmix
stages:
  stage1:
    trainable: [encoder, seg_decoder]
    losses: {ce: 1.0, kl_uniform: 0.5}
    max_steps: 600
    val_every_n_steps: 200
