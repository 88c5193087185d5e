# oodcon_domainmix_failure.yaml's stage-2 objective on the CutMix row (oodcon_cutmix.yaml)
_base_: oodcon_cutmix.yaml
name: camvid-oodcon-cutmix-failure
stages:
  stage2:
    losses: {bce: 1.0, failure: 1.0}
