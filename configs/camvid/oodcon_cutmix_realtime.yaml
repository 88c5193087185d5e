# The deployed path's fast network (issue 39, docs/performance.md "Real time"): the paper's method
# with CutMix pastes (oodcon_cutmix.yaml) at output stride 16, with DeepLabV3+'s light skip from
# the encoder's stride-4 features restoring the detail stride 16 loses. Export it with
# `selseg export --int8 --calibration-images DIR`; the experiment row oodcon-cutmix-os16-skip
# (experiments/camvid_table1.yaml, --schedule cpu-imagenet) is this config.
_base_: oodcon_cutmix.yaml
name: camvid-oodcon-cutmix-realtime
model: {output_stride: 16, seg_decoder: deeplabv3plus}
