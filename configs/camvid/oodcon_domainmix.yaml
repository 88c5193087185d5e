# The paper's system: OoDCon (stage 1) + BCE OoD decoder (stage 2), trained on DomainMix
# samples. Same short CPU schedule as oodcon.yaml (which uses CutMix-style pastes).
_base_: oodcon.yaml
name: camvid-oodcon-domainmix
augmentation:
  name: domainmix
  probability: 1.0
  max_crops: 3
  crop_area: [0.02, 0.2]
  ood_background_probability: 0.25
  same_dataset_probability: 0.25
  blend_sigma: [1.0, 3.0]
  match_hue_value: true
  jitter: [0.2, 0.2, 0.2, 0.05]
  border_label: hard
