# The paper's system on its datasets: stage 1 = weighted CE + OoDCon on DomainMix samples
# (encoder, ASPP decoder, projection head); stage 2 = BCE on the OoD decoder only.
#   selseg train --config configs/cityscapes_bdd100k/oodcon_domainmix.yaml
# Several GPUs: --set trainer.devices=4 --set trainer.strategy=ddp (each process draws its own
# share of the weighted mixed sampler).
_base_: [base.yaml, ../parts/domainmix.yaml]
name: cityscapes-bdd100k-oodcon-domainmix
stages:
  stage1:
    trainable: [encoder, seg_decoder, projection_head]
    losses: {ce: 1.0, oodcon: 1.0}
    max_steps: 40000
    lr: 0.001
    weight_decay: 0.0001
    val_every_n_steps: 4000
    checkpoint_every_n_steps: 2000
  stage2:
    trainable: [ood_decoder]
    losses: {bce: 1.0}
    max_steps: 4000
    lr: 0.001
    val_every_n_steps: 2000
    checkpoint_every_n_steps: 1000
