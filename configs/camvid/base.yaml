# CamVid (SegNet's 11-class split) as the in-distribution data, an unlabelled image folder as
# the OoD dataset. Paths are relative to the directory selseg is started in (the project root).
# CPU schedule: frames resized to 180x240, 128x128 random crops, batch 8 (about 1.3 s a step
# on 2 cores). For a GPU, use e.g. --set data.resize=[360,480] --set data.crop_size=[352,352]
# --set trainer.accelerator=gpu --set trainer.precision=bf16-mixed and longer stages.
seed: 0
data:
  in_dist: {format: segnet, root: ../shared/data/camvid, class_table: camvid}
  ood: {root: ../shared/data/ood-images, part: train, holdout_fraction: 0.2, scale: [0.25, 1.0]}
  resize: [180, 240]
  crop_size: [128, 128]
  batch_size: 8
  val_batch_size: 8
  # no loader workers: the frames are decoded once (data.cache_frames) and a sample costs ~1 ms;
  # worker processes on 2 cores take the cores the network's threads need (stage 2 trains 1.4x
  # faster without them: docs/performance.md, "Training throughput")
  num_workers: 0
  void_is_ood: true
# the encoder: EfficientNet-Lite0 from its offline ImageNet weights, output stride 8 (chosen by
# measurement: docs/performance.md, "Encoders"); the paper's ResNet-18 from scratch is the
# experiment's `cpu` schedule (experiments/camvid_table1.yaml)
model: {backbone: tf_efficientnet_lite0, pretrained: true, output_stride: 8}
augmentation: {name: cutmix, probability: 1.0, max_crops: 2, crop_area: [0.05, 0.3]}
loss: {temperature: 0.1, rejection_ratio: 0.2, max_vectors: 4096}
trainer: {accelerator: auto, devices: 1, precision: 32-true, log_every_n_steps: 10}
