# The trained networks shipped with selseg (selseg.model.zoo; `selseg models` lists them).
# NAME: {file: NAME.safetensors (beside this file), sha256: of the file (checked on every load),
#        summary: one line, config: the config that trains it, card: its model card,
#        figures: headline figures (their regimes in the card)}
camvid-idd-quality:
  file: camvid-idd-quality.safetensors
  sha256: 282b9c3fda8d440d5911005c2eea5bb8febc9b8de48da15e3839cdf97f6d6390
  summary: "EfficientNet-Lite0 (ImageNet) DeepLabV3 at output stride 8 + OoD decoder (OoDCon, CutMix); CamVid train + IDD Lite zoo-train at 360x480; fp16"
  config: configs/zoo/camvid_idd_quality.yaml
  card: docs/zoo/camvid-idd-quality.md
  figures:
    camvid_test_miou_360x480: 0.572
    idd_zoo_test_miou: 0.600
    pasted_coco_ap_ood_decoder: 0.913
    int8_ms_360x480: 59
camvid-idd-realtime:
  file: camvid-idd-realtime.safetensors
  sha256: 735265ff05b841edbdf40bc0c066d8688a1e656da202db6ed8b4241573a74460
  summary: "EfficientNet-Lite0 (ImageNet) at output stride 16, DeepLabV3+ skip, 128-wide ASPP, stride-4 OoD decoder (OoDCon, CutMix); CamVid train + IDD Lite zoo-train at 360x480; fp16; deploy as int8"
  config: configs/zoo/camvid_idd_realtime.yaml
  card: docs/zoo/camvid-idd-realtime.md
  figures:
    camvid_test_miou_360x480: 0.561
    idd_zoo_test_miou: 0.603
    pasted_coco_ap_ood_decoder: 0.905
    int8_ms_360x480: 34
