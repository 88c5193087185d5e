"""The compact Table-I analogue of docs/results.md, from a published summary.json.

    .venv/bin/python experiments/table1_markdown.py docs/results/summary.json [--group main|ablation] [--validation | --shift | --real-shift]

One line per row: COCO best IoU [interval] / IoU at the validation threshold / AUROC / AP /
FPR95, shapes and mixed best IoU / AP, test mIoU, mIoU at 60% coverage [interval], AURC,
seeds, training wall time. Cells with two seeds give the mean, then each seed's value.
``--validation``: the same rows on the validation sets instead (best IoU / AP of each OoD
task's validation set, mIoU and AURC of clean CamVid val), the numbers to choose rows by.
``--shift``: the distribution-shift table instead: mIoU of the accepted pixels at 60% coverage
[seed 0's interval] (mIoU at 100% in brackets) on clean CamVid test (``coverage``), the shifted
pool (``coverage-shifted``) and the baseline's hardest quarter of it (``coverage-hardest``);
the pool per corruption family (``coverage-shifted/FAMILY``, no intervals); COCO objects in
shifted frames (``coco-shifted``: best IoU / AP). Rows without the shifted tasks are left out.
``--real-shift``: the IDD table instead: mIoU at 60% coverage [seed 0's interval] (mIoU at 100%)
on clean CamVid test, the IDD test part (``coverage-idd``) and the baseline's hardest quarter of
it (``coverage-idd-hardest``), then the IDD test part's AURC, E-AURC and frame-level Spearman
correlation of score and risk. Rows without ``coverage-idd`` are left out.
"""

from __future__ import annotations

import argparse
import json


def cell(entry: dict, key: str, interval: bool = False) -> str:
    mean, seeds = entry["numbers"].get(key), entry["per_seed"].get(key, [])
    if mean is None:
        return "n/a"
    text = f"{mean:.3f}"
    if len(seeds) > 1:
        text += " (" + ", ".join("n/a" if v is None else f"{v:.3f}" for v in seeds) + ")"
    bounds = entry["interval_seed0"].get(key) if interval else None
    if bounds:
        text += f" [{bounds[0]:.2f}, {bounds[1]:.2f}]"
    return text


def wall(entry: dict) -> str:
    times = [t for t in entry["wall_time_s"] if t is not None]
    return " / ".join(f"{t / 60:.1f}" for t in times) + " min" if times else "n/a"


def table(summary: dict, group: str) -> str:
    """The compact table; with a ``coco-soft`` task in the summary (soft-edged COCO pastes of
    other sizes), its best IoU / AP as one more column."""
    coco, shapes, mixed, cov = (summary[t] for t in ("coco", "shapes", "mixed", "coverage"))
    soft = summary.get("coco-soft")
    lines = ["| row | score | seeds | COCO: best IoU | COCO: IoU at val thr. | COCO: AUROC | COCO: AP | COCO: FPR95 "
             "| shapes: best IoU / AP | mixed: best IoU / AP | " + ("COCO soft: best IoU / AP | " if soft else "")
             + "test mIoU | mIoU@60% | AURC | train wall time |", "|" + "---|" * (15 if soft else 14)]
    for name, c in coco.items():
        if c["group"] != group or name not in cov:
            continue
        s, m, v = shapes.get(name), mixed.get(name), cov[name]
        pair = (lambda e: f"{cell(e, 'best_iou')} / {cell(e, 'ap')}" if e else "n/a")
        lines.append(f"| {name} | {c['score']} | {len(c['seeds'])} | {cell(c, 'best_iou', True)} | {cell(c, 'val_iou')} "
                     f"| {cell(c, 'auroc')} | {cell(c, 'ap')} | {cell(c, 'fpr95')} | {pair(s)} | {pair(m)} | "
                     + (f"{pair(soft.get(name))} | " if soft else "")
                     + f"{cell(v, 'miou')} | {cell(v, 'miou@0.6', True)} | {cell(v, 'aurc')} | {wall(c)} |")
    return "\n".join(lines)


def validation_table(summary: dict, group: str) -> str:
    coco, shapes, mixed, cov = (summary[t] for t in ("coco", "shapes", "mixed", "coverage"))
    lines = ["| row | score | seeds | val-coco: best IoU / AP | val-shapes: best IoU / AP | val-mixed: best IoU / AP "
             "| CamVid val: mIoU | CamVid val: AURC |", "|" + "---|" * 8]
    pair = (lambda e: f"{cell(e, 'validation.best_iou')} / {cell(e, 'validation.ap')}" if e else "n/a")
    for name, c in coco.items():
        if c["group"] != group or name not in cov:
            continue
        lines.append(f"| {name} | {c['score']} | {len(c['seeds'])} | {pair(c)} | {pair(shapes.get(name))} "
                     f"| {pair(mixed.get(name))} | {cell(cov[name], 'validation.miou')} "
                     f"| {cell(cov[name], 'validation.aurc')} |")
    return "\n".join(lines)


FAMILIES = ("noise", "blur", "weather", "digital", "colour")


def shift_table(summary: dict, group: str) -> str:
    pool = summary.get("coverage-shifted", {})
    number = (lambda e, key: cell(e, key) if e else "n/a")
    at60 = (lambda e: f"{cell(e, 'miou@0.6', True)} ({cell(e, 'miou')})" if e else "n/a")
    lines = ["| row | score | seeds | clean test | shifted pool | hardest quarter | "
             + " | ".join(FAMILIES) + " | COCO on shifted frames: best IoU / AP |",
             "|" + "---|" * (7 + len(FAMILIES))]
    for name, entry in pool.items():
        if entry["group"] != group:
            continue
        get = (lambda task: summary.get(task, {}).get(name))
        coco = get("coco-shifted")
        families = " | ".join(number(get(f"coverage-shifted/{f}"), "miou@0.6") for f in FAMILIES)
        lines.append(f"| {name} | {entry['score']} | {len(entry['seeds'])} | {at60(get('coverage'))} | {at60(entry)} "
                     f"| {at60(get('coverage-hardest'))} | {families} "
                     f"| {number(coco, 'best_iou')} / {number(coco, 'ap')} |")
    return "\n".join(lines)


def real_shift_table(summary: dict, group: str) -> str:
    idd = summary.get("coverage-idd", {})
    at60 = (lambda e: f"{cell(e, 'miou@0.6', True)} ({cell(e, 'miou')})" if e else "n/a")
    lines = ["| row | score | seeds | clean CamVid test | IDD test part | IDD hardest quarter | IDD: AURC | IDD: E-AURC "
             "| IDD: frame score-risk Spearman |", "|" + "---|" * 9]
    for name, entry in idd.items():
        if entry["group"] != group:
            continue
        get = (lambda task: summary.get(task, {}).get(name))
        lines.append(f"| {name} | {entry['score']} | {len(entry['seeds'])} | {at60(get('coverage'))} | {at60(entry)} "
                     f"| {at60(get('coverage-idd-hardest'))} | {cell(entry, 'aurc')} | {cell(entry, 'eaurc')} "
                     f"| {cell(entry, 'frames.spearman')} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("summary")
    parser.add_argument("--group", default="main", choices=("main", "ablation"))
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--validation", action="store_true", help="the validation-set numbers instead")
    which.add_argument("--shift", action="store_true", help="the distribution-shift table instead")
    which.add_argument("--real-shift", action="store_true", help="the IDD (real shift) table instead")
    args = parser.parse_args()
    chosen = (validation_table if args.validation else shift_table if args.shift else
              real_shift_table if args.real_shift else table)
    with open(args.summary) as f:
        print(chosen(json.load(f), args.group))


if __name__ == "__main__":
    main()
