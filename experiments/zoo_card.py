"""A shipped network's model card, ``docs/zoo/NAME.md``, written from what was measured: the
training run folder (its config, schedule, time, and validation mIoU against training time
from its TensorBoard log), ``experiments/zoo_figures.py``'s ``figures.json`` and the pictures of
the best and worst test frames that ``selseg evaluate --examples`` drew there.

    PYTHONPATH=src .venv/bin/python experiments/zoo_card.py --name NAME --run RUN --figures DIR \\
        --weights src/selseg/zoo/NAME.safetensors [--out docs/zoo]

Nothing in a card is typed by hand but the prose this script holds; rerun it when a figure
changes.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import yaml


def validation_curve(run: Path) -> list[tuple[str, int, float, float]]:
    """(stage, step, hours since the stage's first event, val mIoU) from the run's TensorBoard
    logs, in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points = []
    for stage_dir in sorted((run / "logs").iterdir()):
        for events in sorted(stage_dir.glob("events.out.tfevents.*")):
            acc = EventAccumulator(str(events))
            acc.Reload()
            if "val/miou" not in acc.Tags().get("scalars", []):
                continue
            start = min(e.wall_time for tag in acc.Tags()["scalars"] for e in acc.Scalars(tag))
            points += [(stage_dir.name, e.step, (e.wall_time - start) / 3600, e.value) for e in acc.Scalars("val/miou")]
    return points


def plot_curve(points, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for stage in dict.fromkeys(p[0] for p in points):
        xs = [p[2] for p in points if p[0] == stage]
        ys = [p[3] for p in points if p[0] == stage]
        ax.plot(xs, ys, marker="o", label=stage)
    ax.set_xlabel("training time of the stage (h, 2 CPU cores)")
    ax.set_ylabel("CamVid val mIoU (360x480)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _fmt(v, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def card(name: str, run: Path, figures: dict, weights: Path, pictures: dict[str, str], curve_png: str | None,
         points) -> str:
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    status = json.loads((run / "status.json").read_text())
    parts = figures["parts"]
    d = cfg["data"]
    stages = cfg["stages"]
    lines = [f"# {name}", "",
             f"`--checkpoint {name}` (or `selseg.load_checkpoint(\"{name}\")`); weights `{weights.name}` "
             f"({weights.stat().st_size / 2**20:.1f} MiB), trained by `{cfg.get('name')}`.", "",
             "## Network", "",
             f"DeepLabV3 ({cfg['model'].get('seg_decoder', 'deeplabv3')}, ASPP {cfg['model'].get('decoder_channels', 256)} "
             f"wide) on {cfg['model']['backbone']} "
             f"(ImageNet weights: {cfg['model']['pretrained']}) at output stride {cfg['model']['output_stride']}, "
             + ("the MLP OoD decoder joined by the encoder's stride-4 features; " if cfg['model'].get('ood_decoder_skip')
                else "the MLP OoD decoder; ") + "CamVid's 11 classes "
             "(sky, building, pole, road, pavement, tree, sign/symbol, fence, car, pedestrian, bicyclist).", "",
             "## Training", "",
             f"* CamVid train ({d['in_dist']['root']}, split {d['in_dist']['train_split']}) at "
             f"{d['resize'][0]}x{d['resize'][1]}, and IDD Lite's `{d['extra_in_dist'][0]['train_part']}` part "
             f"at {d['extra_in_dist'][0]['resize'][0]}x{d['extra_in_dist'][0]['resize'][1]} through "
             f"`{d['extra_in_dist'][0]['label_map']}` (shares {d['in_dist']['weight']}:{d['extra_in_dist'][0]['weight']});"
             " [docs/zoo.md](../zoo.md) says how the coarse IDD labels train the fine classes.",
             f"* {d['crop_size'][0]}x{d['crop_size'][1]} crops, random scale {d['random_scale']}, batch {d['batch_size']}, "
             f"OoD pastes: {cfg['augmentation']['name']}.",
             *[f"* {s}: {v['max_steps']} steps, losses {v['losses']}, lr {v['lr']} ({v.get('lr_schedule', 'poly')}), "
               f"trains {v['trainable']}" for s, v in stages.items()],
             f"* seed {cfg['seed']}; {status.get('wall_time_s', 0) / 3600:.1f} h of training on the machine below.",
             f"* Rerun: `selseg train --config {cfg.get('_config_path', 'configs/zoo/...')} --no-eval`.", ""]
    if points:
        lines += ["Validation mIoU (CamVid val, 360x480) during training:", "",
                  "| stage | step | hours | val mIoU |", "|---|---|---|---|",
                  *[f"| {s} | {step} | {h:.2f} | {v:.3f} |" for s, step, h, v in points], ""]
        if curve_png:
            lines += [f"![validation mIoU against training time]({curve_png})", ""]
    lines += ["## Figures", "",
              f"Measured on {figures['machine'].get('cpu', figures['machine'])} with "
              f"`PYTHONPATH=src .venv/bin/python experiments/zoo_figures.py --checkpoint {name} --out OUT`; "
              "no frame of these sets was trained on (IDD's zoo-val and zoo-test sequences are not in zoo-train).", ""]
    if "val" in parts:
        v = parts["val"]["figures"]
        lines += ["| validation (chooses) | mIoU |", "|---|---|",
                  f"| CamVid val, 360x480, 11 classes | {_fmt(v['camvid_val_miou'])} |",
                  f"| IDD Lite zoo-val, 340x480, 7 level-1 classes | {_fmt(v['idd_zoo_val_miou'])} |", ""]
        if "fp32" in parts["val"]:
            f = parts["val"]["fp32"]
            lines += [f"fp32 weights on the same frames: CamVid val {_fmt(f['camvid_val_miou'], 4)}, IDD zoo-val "
                      f"{_fmt(f['idd_zoo_val_miou'], 4)} (shipped: {parts['val'].get('dtype', 'fp16')}).", ""]
    if "test" in parts:
        t = parts["test"]["figures"]
        lines += ["| test (measured once) | value |", "|---|---|",
                  f"| CamVid test mIoU, 360x480 | {_fmt(t['camvid_test_miou'])} |",
                  *[f"| CamVid test mIoU at the threshold of 60% coverage on CamVid val, {score} (coverage reached "
                    f"on test) | {_fmt(t.get(f'camvid_test_miou_at_60_{score}'))} "
                    f"({_fmt(t.get(f'camvid_test_coverage_at_60_{score}'))}) |" for score in ("max_softmax", "ood_decoder")],
                  f"| IDD Lite zoo-test mIoU (7 classes) | {_fmt(t['idd_zoo_test_miou'])} |",
                  f"| pasted COCO objects in CamVid test: best IoU OoD decoder / max-softmax | "
                  f"{_fmt(t['pasted_best_iou_ood_decoder'])} / {_fmt(t['pasted_best_iou_max_softmax'])} |",
                  f"| pasted COCO objects: AP OoD decoder / max-softmax | {_fmt(t['pasted_ap_ood_decoder'])} / "
                  f"{_fmt(t['pasted_ap_max_softmax'])} |", ""]
        classes = t.get("camvid_test_class_iou") or {}
        if classes:
            worst = sorted(classes.items(), key=lambda kv: kv[1])[:3]
            lines += ["CamVid test IoU per class: " + ", ".join(f"{k} {_fmt(v)}" for k, v in classes.items())
                      + f". Weakest: {', '.join(k for k, _ in worst)}.", ""]
    if "anomaly" in parts:
        a = parts["anomaly"]["figures"]
        lines += ["| real anomalies (validation sets, native resolution) | score | AuPRC | FPR95 | component mean F1 |",
                  "|---|---|---|---|---|"]
        for suite, scores in a.items():
            for score in ("ood_decoder", "max_softmax"):
                if score in scores:
                    m = scores[score]
                    lines.append(f"| {suite} | {score} | {_fmt(m['auprc'])} | {_fmt(m['fpr95'])} | {_fmt(m['mean_f1'])} |")
        lines.append("")
    if "latency" in parts:
        lat = parts["latency"]["figures"]
        lines += [f"int8 graph at 360x480, 2 threads, through `selseg.Predictor`: median "
                  f"{_fmt(lat['int8_360x480_2_threads_median_ms'], 1)} ms, p95 {_fmt(lat['int8_360x480_2_threads_p95_ms'], 1)} ms "
                  f"({_fmt(lat['int8_frames_per_s'], 1)} frames/s)." + (f" {lat['note']}" if lat.get("note") else ""), ""]
    if pictures:
        lines += ["## Best and worst frames", ""]
        for caption, path in pictures.items():
            lines += [f"{caption}:", "", f"![{caption}]({path})", ""]
    lines += ["## Not trained on, and where it fails", "",
              "* Trained on two cities' worth of roads: Cambridge (CamVid, 2007-2008 daytime) and Indian roads "
              "(IDD Lite, low resolution). Not on night, rain, snow, motorways, other cameras' colours; no "
              "frame of Cityscapes, BDD100K or the anomaly sets.",
              "* IDD's coarse labels teach only groups: building against tree, and pole / sign / fence, are "
              "learnt from CamVid's frames alone.",
              "* The OoD decoder learnt from pasted natural-image crops (CutMix), not from real obstacles: read "
              "the anomaly rows above before relying on it on a road.", ""]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", required=True)
    parser.add_argument("--run", required=True, type=Path)
    parser.add_argument("--figures", required=True, type=Path)
    parser.add_argument("--weights", required=True, type=Path)
    parser.add_argument("--config", help="the config that trains it, as the card's rerun line names it")
    parser.add_argument("--out", type=Path, default=Path("docs/zoo"))
    args = parser.parse_args()
    figures = json.loads((args.figures / "figures.json").read_text())
    pictures_dir = args.out / args.name
    pictures_dir.mkdir(parents=True, exist_ok=True)
    pictures = {}
    for caption, source in (("CamVid test, worst frames by mIoU", "test/camvid-test/examples_worst.png"),
                            ("CamVid test, best frames by mIoU", "test/camvid-test/examples_best.png"),
                            ("IDD Lite zoo-test, worst frames", "test/idd-zoo-test/examples_worst.png"),
                            ("IDD Lite zoo-test, best frames", "test/idd-zoo-test/examples_best.png")):
        if (args.figures / source).is_file():
            dest = pictures_dir / source.replace("/", "_").removeprefix("test_")
            shutil.copyfile(args.figures / source, dest)
            pictures[caption] = f"{args.name}/{dest.name}"
    points = validation_curve(args.run)
    curve = plot_curve(points, pictures_dir / "validation_curve.png") if points else None
    text = card(args.name, args.run, figures, args.weights, pictures,
                f"{args.name}/{curve.name}" if curve else None, points)
    if args.config:
        text = text.replace("configs/zoo/...", args.config)
    (args.out / f"{args.name}.md").write_text(text)
    print(f"wrote {args.out / (args.name + '.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
