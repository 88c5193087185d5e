"""The figures of a shipped network's model card (issue 47), every one through selseg's own
commands' functions, on data the network never trained on:

* ``val``: CamVid val (360x480) and IDD Lite's zoo-val part (340x480, 7 classes through
  ``camvid:idd_level1``): segmentation mIoU, for choices (fp16 against fp32, the checkpoint).
* ``test``: CamVid test at 360x480 (mIoU, and mIoU at 60% coverage at thresholds calibrated on
  CamVid val), IDD Lite's zoo-test part (mIoU, 7 classes), pasted COCO objects in CamVid test
  (best IoU, AP of the OoD decoder and of max-softmax; COCO val2017 objects, CamVid test frames).
* ``anomaly``: the real road-anomaly validation sets in ../shared/data/anomaly-val through
  ``selseg benchmark folder`` at their native resolution (AuPRC, FPR95, component F1).
* ``latency``: the int8 graph at 360x480 through ``selseg.Predictor``, 2 threads
  (benchmarks/deployed_paths.py's measurement).

    PYTHONPATH=src .venv/bin/python experiments/zoo_figures.py --checkpoint CKPT_OR_NAME --out DIR \\
        [--parts val test anomaly latency]

Writes ``DIR/figures.json`` (every figure with its regime) and ``DIR/figures.md``; each part's
selseg outputs (metrics.json, benchmark.json, graphs) stay under ``DIR``. A part already in
``figures.json`` is not run again.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

DATA = Path("../shared/data")
CAMVID = DATA / "camvid"
IDD = DATA / "idd-lite"
CAMVID_SIZE, IDD_SIZE = (360, 480), (340, 480)
ANOMALY_SETS = ("fishyscapes-laf-val", "smiyc-obstacle-val")


def _miou(result) -> float:
    return float(result.miou)


def part_val(checkpoint: str, out: Path) -> dict:
    import selseg

    camvid = selseg.evaluate_checkpoint(checkpoint, overwrite=True, test_set=f"segnet:{CAMVID}:val", resize=CAMVID_SIZE,
                                        out=out / "camvid-val")
    idd = selseg.evaluate_checkpoint(checkpoint, overwrite=True, test_set=f"idd_lite:{IDD}:train:zoo-val", resize=IDD_SIZE,
                                     label_map="camvid:idd_level1", out=out / "idd-zoo-val")
    return {"camvid_val_miou": _miou(camvid), "idd_zoo_val_miou": _miou(idd)}


def part_test(checkpoint: str, out: Path) -> dict:
    import selseg
    from selseg.data.object_sources import CocoSource

    calibration = selseg.calibrate(checkpoint, overwrite=True, test_set=f"segnet:{CAMVID}:val", resize=CAMVID_SIZE,
                                   out=out / "camvid-val.calibration.json")
    camvid = selseg.evaluate_checkpoint(checkpoint, overwrite=True, test_set=f"segnet:{CAMVID}:test", resize=CAMVID_SIZE,
                                        calibration=calibration.path, out=out / "camvid-test", examples=3)
    idd = selseg.evaluate_checkpoint(checkpoint, overwrite=True, test_set=f"idd_lite:{IDD}:train:zoo-test", resize=IDD_SIZE,
                                     label_map="camvid:idd_level1", out=out / "idd-zoo-test", examples=3)
    pasted_dir = out / "camvid-test-coco"
    if not (pasted_dir / "manifest.json").is_file():
        selseg.make_ood_testset(CAMVID, split="test", out=pasted_dir, seed=1, coco=CocoSource(
            str(DATA / "coco-tiny/annotations/instances_val2017.json"), str(DATA / "coco-tiny/val2017")))
    pasted = selseg.evaluate_checkpoint(checkpoint, overwrite=True, images=pasted_dir / "images", labels=pasted_dir / "labels",
                                        resize=CAMVID_SIZE, out=out / "camvid-test-coco-eval")
    at = camvid.to_dict()
    figures = {"camvid_test_miou": _miou(camvid), "camvid_test_class_iou": at["seg"]["per_class_iou"],
               "idd_zoo_test_miou": _miou(idd), "idd_zoo_test_class_iou": idd.to_dict()["seg"]["per_class_iou"]}
    for score in ("max_softmax", "ood_decoder"):
        calibrated = (at["scorers"][score]["calibrated"] or {}).get("coverage", {})
        at_60 = next((v for k, v in calibrated.items() if float(k) == 0.6), {})
        figures[f"camvid_test_miou_at_60_{score}"] = at_60.get("miou")
        figures[f"camvid_test_coverage_at_60_{score}"] = at_60.get("coverage")
        ood = pasted.to_dict()["scorers"][score]["ood"]
        figures[f"pasted_best_iou_{score}"], figures[f"pasted_ap_{score}"] = ood["best_iou"], ood["ap"]
    return figures


def part_anomaly(checkpoint: str, out: Path) -> dict:
    import selseg

    figures = {}
    for name in ANOMALY_SETS:
        result = selseg.run_benchmark("folder", DATA / "anomaly-val" / name, checkpoint, out=out / name, overwrite=True,
                                      in_dist=(0,), anomaly=(1,), component_sizes=(50, 10))
        figures[name] = {score: {"auprc": m["ap"], "fpr95": m["fpr95"], "auroc": m["auroc"],
                                 "mean_f1": (m.get("components") or {}).get("mean_f1")}
                         for score, m in result.scorers.items()}
    return figures


def part_latency(checkpoint: str, out: Path) -> dict:
    import selseg
    from selseg.deployment.predictor import Predictor

    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    from deployed_paths import measure  # the documented measurement: median, p95 after warm-up

    graph = out / "network.onnx"
    result = selseg.export_onnx(checkpoint, out=graph, height=CAMVID_SIZE[0], width=CAMVID_SIZE[1], int8=True,
                                calibration_images=CAMVID / "train", calibration_count=20, overwrite=True)
    import numpy as np

    frame = np.random.default_rng(0).integers(0, 255, (*CAMVID_SIZE, 3), dtype=np.uint8)
    median, p95 = measure(Predictor(result.int8_path, threads=2), frame, 30)
    return {"int8_360x480_2_threads_median_ms": 1000 * median, "int8_360x480_2_threads_p95_ms": 1000 * p95,
            "int8_frames_per_s": 1 / median}


PARTS = {"val": part_val, "test": part_test, "anomaly": part_anomaly, "latency": part_latency}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", required=True, help="a checkpoint, weights file or shipped name")
    parser.add_argument("--out", required=True)
    parser.add_argument("--parts", nargs="+", default=list(PARTS), choices=list(PARTS))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record_path = out / "figures.json"
    record = json.loads(record_path.read_text()) if record_path.is_file() else {
        "checkpoint": args.checkpoint, "machine": f"{platform.processor() or platform.machine()}", "parts": {}}
    from selseg.provenance import machine

    record["machine"] = machine()
    for part in args.parts:
        if part in record["parts"]:
            continue
        start = time.time()
        figures = PARTS[part](args.checkpoint, out / part)
        record["parts"][part] = {"figures": figures, "seconds": time.time() - start}
        record_path.write_text(json.dumps(record, indent=2))
        print(f"{part}: {json.dumps(figures)[:400]} ({time.time() - start:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
