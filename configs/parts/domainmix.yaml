# DomainMix as every *_domainmix.yaml config uses it (a fragment: `_base_: [METHOD.yaml, ../parts/domainmix.yaml]`).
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
