# The shipped real-time network (issue 47, docs/zoo.md): the quality network's recipe
# (camvid_idd_quality.yaml: the same two domains, crops, pastes, losses and steps) at output
# stride 16 with DeepLabV3+'s light skip from the encoder's stride-4 features and the OoD
# decoder joined by the same features (the deployed path's fast network, docs/performance.md
# "Real time"). Deploy it as an int8 graph: selseg export --checkpoint NAME --int8
# --calibration-images DIR.
# The ASPP is 128 wide instead of 256: its int8 graph at 360x480 through selseg.Predictor, 2 threads
# of an AMD EPYC, untrained, 32 ms median against 40 ms (benchmarks/decoder_latency.py, docs/zoo.md):
# the issue asks for about 30 ms, since machines of one type differ by 1.5x.
# Rerun: selseg train --config configs/zoo/camvid_idd_realtime.yaml --no-eval
_base_: camvid_idd_quality.yaml
name: zoo-camvid-idd-realtime
model: {output_stride: 16, seg_decoder: deeplabv3plus, ood_decoder_skip: true, decoder_channels: 128}
