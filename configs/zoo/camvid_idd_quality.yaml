# The shipped quality network (issue 47, docs/zoo.md): EfficientNet-Lite0 from its ImageNet
# weights at output stride 8, the paper's method (weighted CE + OoDCon, then the OoD decoder on
# CutMix pastes: CutMix chosen over DomainMix on validation, docs/results.md), trained at
# CamVid's own 360x480 on two real domains at once:
# - CamVid's train split in its 11 classes (its val split validates, its test split measures);
# - IDD Lite's train split, its zoo-train part only (65% of its sequences; zoo-val chooses,
#   zoo-test measures: selseg.data.labelled.DIVISIONS), labelled in IDD's 7 level-1 classes and
#   trained through the groups of CamVid's classes they hold (camvid:idd_level1: "far objects"
#   = building or tree), its frames (320x227) resized to 480 wide; its void is not OoD.
# Rerun: selseg train --config configs/zoo/camvid_idd_quality.yaml --no-eval
# (224x224 crops, batch 8: ~4.5 s a stage-1 step, about 2 h on 2 cores of an AMD EPYC,
# benchmarks/training_throughput.py; the shipped weights: selseg models)
_base_: ../camvid/base.yaml
name: zoo-camvid-idd-quality
data:
  in_dist: {format: segnet, root: ../shared/data/camvid, class_table: camvid, weight: 1.0}
  extra_in_dist:
    - {format: idd_lite, root: ../shared/data/idd-lite, class_table: null, train_split: train, train_part: zoo-train,
       val_split: null, weight: 1.0, resize: [340, 480], label_map: "camvid:idd_level1", void_is_ood: false}
  resize: [360, 480]
  crop_size: [224, 224]
  random_scale: [0.75, 1.5]
  batch_size: 8
  val_batch_size: 4
augmentation: {name: cutmix, probability: 1.0, max_crops: 2, crop_area: [0.05, 0.3]}
stages:
  stage1:
    trainable: [encoder, seg_decoder, projection_head]
    losses: {ce: 1.0, oodcon: 1.0}
    max_steps: 1300
    lr: 0.001
    weight_decay: 0.0001
    val_every_n_steps: 325
    checkpoint_every_n_steps: 100
  stage2:
    trainable: [ood_decoder]
    losses: {bce: 1.0}
    max_steps: 400
    lr: 0.001
    val_every_n_steps: 400
    checkpoint_every_n_steps: 100
