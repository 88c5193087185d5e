# Ours, not the paper's: the paper's system (oodcon_domainmix.yaml) with a stage-2 objective in
# which the OoD decoder also learns where the frozen segmenter is wrong (losses/failure_bce.py:
# target = OoD pixel or misclassified in-distribution pixel). Beside the OoD BCE a weight w puts
# wrong in-distribution pixels at w / (1 + w) between correct ones (0) and OoD (1): w = 1, 0.5.
# Stage 1 is oodcon_domainmix.yaml's (the experiment reuses its weights: stages_of).
_base_: oodcon_domainmix.yaml
name: camvid-oodcon-domainmix-failure
stages:
  stage2:
    losses: {bce: 1.0, failure: 1.0}
