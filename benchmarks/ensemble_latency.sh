#!/bin/bash
# Latency of a 2-member Lite0 OS8 ensemble and of test-time augmentation (flip; flip x 3 scales) of
# one member, int8 and fp32 ONNX, beside one member alone, at 360x480, 1 and 2 threads.
# Untrained members (1 step each): latency does not depend on the weights.
set -e
cd "$(dirname "$0")/.."
L=runs/lat
rm -rf $L; mkdir -p $L
for s in 0 1; do
  .venv/bin/selseg demo --out $L/m$s --quiet --set model.backbone=tf_efficientnet_lite0 --set model.pretrained=false \
    --set model.output_stride=8 --set stages.stage1.max_steps=1 --set stages.stage2.max_steps=1 --set seed=$s > $L/m$s.log 2>&1
done
CAL=../shared/data/camvid/train
M0=$L/m0/checkpoints/stage2.ckpt
EXPORT=(.venv/bin/selseg export --height 360 --width 480 --int8 --calibration-images $CAL --calibration-count 16)
"${EXPORT[@]}" --checkpoint $M0 --out $L/one.onnx
"${EXPORT[@]}" --checkpoint $M0 $L/m1/checkpoints/stage2.ckpt --out $L/ens.onnx
"${EXPORT[@]}" --checkpoint $M0 --tta-flip --out $L/flip.onnx
"${EXPORT[@]}" --checkpoint $M0 --tta-flip --tta-scales 0.75 1 1.25 --out $L/flip3.onnx
.venv/bin/python benchmarks/deployed_paths.py --paths "pytorch one=$M0" "onnx fp32 one=$L/one.onnx" \
   "onnx int8 one=$L/one.int8.onnx" "onnx fp32 ensemble of 2=$L/ens.onnx" "onnx int8 ensemble of 2=$L/ens.int8.onnx" \
   "onnx fp32 tta flip=$L/flip.onnx" "onnx int8 tta flip=$L/flip.int8.onnx" \
   "onnx fp32 tta flip x 3 scales=$L/flip3.onnx" "onnx int8 tta flip x 3 scales=$L/flip3.int8.onnx" \
   --sizes 360x480 --threads 1 2 --repeats 20 --out $L/latency.json
