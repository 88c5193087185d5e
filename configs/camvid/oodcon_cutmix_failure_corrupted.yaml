# Ours, not the paper's: oodcon_cutmix_failure.yaml's stage 2 (BCE + the failure term) on training
# frames of which half are corrupted (selseg/augmentation/frame_corruption.py), so that the frozen
# segmenter fails in stage 2 as it would on shifted frames and the OoD decoder learns where. The
# corruptions are ImageNet-C's four validation corruptions (speckle noise, Gaussian blur, spatter,
# saturate, severity 1-5), which no shifted test set contains. Stage 1 is oodcon_cutmix.yaml's.
_base_: oodcon_cutmix_failure.yaml
name: camvid-oodcon-cutmix-failure-corrupted
stages:
  stage2:
    corruption: {probability: 0.5}
