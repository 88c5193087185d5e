# The paper's training data: Cityscapes (fine, train) and BDD100K (10k, train) mixed with one
# class table (the 19 Cityscapes classes; void pixels of both are OoD), ImageNet's train folder
# as the unlabelled OoD dataset (its labels unused), validation on Cityscapes val. Paths are
# relative to the directory selseg is started in; check them first with
#   selseg data check data/cityscapes --format cityscapes
#   selseg data check data/bdd100k --format bdd100k
#   selseg data check data/imagenet/train --format images
# A GPU schedule (our choice; the paper gives no step counts): Cityscapes frames at 512x1024,
# BDD100K at 512x910 (its own 16:9 aspect), 512x512 crops, batch 8, bf16.
seed: 0
data:
  # Cityscapes publishes no test labels: the report after training evaluates on val
  in_dist: {format: cityscapes, root: data/cityscapes, weight: 1.0, test_split: val}
  extra_in_dist:
    - {format: bdd100k, root: data/bdd100k, weight: 1.0, resize: [512, 910]}
  ood: {root: data/imagenet/train, part: train, holdout_fraction: 0.2, scale: [0.25, 1.0]}
  resize: [512, 1024]
  crop_size: [512, 512]
  batch_size: 8
  val_batch_size: 4
  num_workers: 8
  # decoded frames would take 2975 x 1.5 MB (Cityscapes) + 70000 x 1.4 MB (BDD100K) and 1.2 M
  # ImageNet images in the run folder: decoded per sample instead, by the 8 workers
  cache_frames: false
  void_is_ood: true
augmentation: {name: cutmix, probability: 1.0, max_crops: 2, crop_area: [0.05, 0.3]}
loss: {temperature: 0.1, rejection_ratio: 0.2, max_vectors: null}
# ImageNet EfficientNet-Lite0 at output stride 8, as the CamVid configs (docs/performance.md:
# the pretrained encoder the registry ships offline); the paper's ResNet-18 from scratch with
# --set model.backbone=resnet18 --set model.pretrained=false
model: {backbone: tf_efficientnet_lite0, pretrained: true, output_stride: 8, channels_last: true}
trainer: {accelerator: gpu, devices: 1, precision: bf16-mixed, log_every_n_steps: 50}
