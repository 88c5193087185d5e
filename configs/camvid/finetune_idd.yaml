# Fine-tuning a CamVid network on IDD frames labelled in IDD's level-1 classes (issue 36: the
# active-learning loop). The network keeps CamVid's 11 classes; its cross-entropy is taken on
# their probabilities summed per IDD class (data.label_map camvid:idd_level1), so it still
# segments in CamVid's table. The OoD decoder is kept as the checkpoint has it (not trained);
# finetune_idd_ood.yaml retrains it. Give the network and the labelled frames:
#   selseg train --config configs/camvid/finetune_idd.yaml --set model.init_checkpoint=RUN/checkpoints/stage1.ckpt \
#       --set data.in_dist.train_frames=queue.csv
# model.* must describe the checkpoint's network (the experiment's cpu schedule: --set
# model.backbone=resnet18 --set model.pretrained=false). No split is validated during training
# (a few labelled frames, none to spare); evaluate on held-out IDD frames afterwards:
#   selseg evaluate --checkpoint RUN/checkpoints/finetune.ckpt --test-set idd_lite:../shared/data/idd-lite:train:test \
#       --label-map camvid:idd_level1 --resize 180 240
# The schedule (300 steps, lr 5e-4, poly) is fixed beforehand, not tuned on any IDD frame.
_base_: base.yaml
name: camvid-finetune-idd
data:
  in_dist: {format: idd_lite, root: ../shared/data/idd-lite, class_table: null, train_split: train, val_split: null,
            test_split: train}
  ood: {part: none}
  label_map: camvid:idd_level1
  void_is_ood: false  # IDD's void (255) is unlabelled, not OoD
model: {init_checkpoint: null}  # must be set: the CamVid network to fine-tune
augmentation: {name: none}
stages:
  finetune:
    trainable: [encoder, seg_decoder]
    losses: {ce: 1.0}
    max_steps: 300
    lr: 0.0005
    checkpoint_every_n_steps: 100
evaluation: {enabled: false}  # its test split would be the frames trained on: evaluate a held-out part
