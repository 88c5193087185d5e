# The shipped real-time network (issue 47, docs/zoo.md): the quality network's recipe
# (camvid_idd_quality.yaml: the same two domains, crops, pastes, losses and steps) at output
# stride 16 with DeepLabV3+'s light skip from the encoder's stride-4 features and the OoD
# decoder joined by the same features (the deployed path's fast network, docs/performance.md
# "Real time"). Deploy it as an int8 graph: selseg export --checkpoint NAME --int8
# --calibration-images DIR.
# Rerun: selseg train --config configs/zoo/camvid_idd_realtime.yaml --no-eval
_base_: camvid_idd_quality.yaml
name: zoo-camvid-idd-realtime
model: {output_stride: 16, seg_decoder: deeplabv3plus, ood_decoder_skip: true}
