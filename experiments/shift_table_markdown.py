"""The distribution-shift table of docs/results.md, from a published summary.json.

    .venv/bin/python experiments/shift_table_markdown.py docs/results-imagenet/summary.json [--group main|ablation]

One line per row: mIoU of the accepted pixels at 60% coverage [seed 0's 95% bootstrap
interval] (mIoU at 100% in brackets) on clean CamVid test (task ``coverage``), on the shifted
pool (``coverage-shifted``) and on the baseline's hardest quarter of it (``coverage-hardest``);
the pool per corruption family (``coverage-shifted/FAMILY``: the pooled evaluation's groups,
no intervals); COCO objects pasted into shifted frames (``coco-shifted``: best IoU / AP).
Cells with two seeds give the mean, then each seed's value. Rows without the shifted tasks are
left out.
"""

from __future__ import annotations

import argparse
import json

FAMILIES = ("noise", "blur", "weather", "digital", "colour")


def number(entry: dict | None, key: str) -> str:
    if entry is None or entry["numbers"].get(key) is None:
        return "n/a"
    text = f"{entry['numbers'][key]:.3f}"
    seeds = entry["per_seed"].get(key, [])
    if len(seeds) > 1:
        text += " (" + ", ".join("n/a" if v is None else f"{v:.3f}" for v in seeds) + ")"
    return text


def at60(entry: dict | None) -> str:
    """mIoU@60% [interval] (mIoU)."""
    if entry is None:
        return "n/a"
    bounds = entry["interval_seed0"].get("miou@0.6")
    interval = f" [{bounds[0]:.2f}, {bounds[1]:.2f}]" if bounds else ""
    return f"{number(entry, 'miou@0.6')}{interval} ({number(entry, 'miou')})"


def table(summary: dict, group: str) -> str:
    pool = summary.get("coverage-shifted", {})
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("summary")
    parser.add_argument("--group", default="main", choices=("main", "ablation"))
    args = parser.parse_args()
    with open(args.summary) as f:
        print(table(json.load(f), args.group))


if __name__ == "__main__":
    main()
