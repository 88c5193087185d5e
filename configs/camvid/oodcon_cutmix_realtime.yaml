# The deployed path's fast network (issue 39, docs/performance.md "Real time"): the paper's method
# with CutMix pastes (oodcon_cutmix.yaml) at output stride 16, DeepLabV3+'s light skip from the
# encoder's stride-4 features restoring the detail stride 16 loses, and the OoD decoder at stride
# 4 as well (its deep layers joined by the same stride-4 features). Export it with
# `selseg export --int8 --calibration-images DIR`. The experiment row oodcon-cutmix-os16-skip-ood
# (experiments/camvid_table1.yaml, --schedule cpu-imagenet) is this network; its accuracy and
# where it loses (synthetic noise) are in docs/performance.md.
_base_: oodcon_cutmix.yaml
name: camvid-oodcon-cutmix-realtime
model: {output_stride: 16, seg_decoder: deeplabv3plus, ood_decoder_skip: true}
