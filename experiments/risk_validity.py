"""Issue 48's measurements: does a certified error rate of accepted pixels keep its promise on
real frames, and does the alarm notice when it breaks?

1. ``record``: one evaluation of a checkpoint on a labelled set, keeping per frame what a
   certificate needs (the per-image coverage cells of every scorer and the frames' mean
   scores) in ``OUT/NAME.npz``:

       PYTHONPATH=src .venv/bin/python experiments/risk_validity.py record --checkpoint CKPT \\
           --test-set segnet:../shared/data/camvid:val --resize 360 480 --name camvid-val --out OUT

   (``--label-map camvid:idd_level1`` for IDD Lite; ``--images/--labels`` for a folder such as a
   shifted test set.)
2. ``analyse``: random calibration / test splits and streams from the recorded sets:

       PYTHONPATH=src .venv/bin/python experiments/risk_validity.py analyse --out OUT \\
           --home camvid-val camvid-test --shifted idd-zoo-test camvid-test-shifted --score max_softmax

   in-domain: the home sets pooled, 200 splits of --calibration-frames to certify on and the rest
   to test on, alpha in {0.05, 0.10, 0.20}, delta in {0.05, 0.10}; shifted: calibrated on the home
   pool, tested on each shifted set, and recalibrated from K = 10, 25, 50 of its frames; the
   alarm: its delay after a switch from home frames to each shifted set and its false alarms on
   permutations of the home frames that were not calibrated on. ``OUT/risk_validity.json``.
3. ``plot``: the curves of docs/evaluation.md from analyse's JSON:

       PYTHONPATH=src .venv/bin/python experiments/risk_validity.py plot --result OUT/risk_validity.json \\
           --figures docs/figures
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def record(args) -> None:
    from selseg.api.evaluation import open_test_data
    from selseg.api.network import load_network
    from selseg.conventions import IGNORE_INDEX, OOD_LABEL
    from selseg.evaluation.evaluate import evaluate
    from selseg.evaluation.scores import scorer_names

    model, meta, table = load_network(args.checkpoint, args.label_map)
    data, source = open_test_data(args.images, args.labels, args.test_set, table=table, meta=meta, class_table=None,
                                  ood_id=OOD_LABEL, ignore_id=IGNORE_INDEX, ood_only=False,
                                  resize=tuple(args.resize) if args.resize else None)
    scorers = tuple(s for s in scorer_names(class_mapped=args.label_map is not None) if s in args.scores)
    ev = evaluate(model, data, table.class_names, 4, scorers=scorers, per_image=True, what="recording")
    arrays = {}
    for name in scorers:
        arrays[f"{name}.cells"] = np.stack([c.numpy() for c in ev.per_image.coverage[name]])
        arrays[f"{name}.means"] = np.array(ev.per_image.frame_means[name])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / f"{args.name}.npz", **arrays)
    (out / f"{args.name}.json").write_text(json.dumps({"checkpoint": str(args.checkpoint), "source": source,
                                                        "resize": args.resize, "label_map": args.label_map,
                                                        "frames": int(ev.images), "scorers": list(scorers)}, indent=2))
    print(f"recorded {ev.images} frames of {source} -> {out / (args.name + '.npz')}")


def _load(out: Path, names: list[str], score: str):
    from selseg.evaluation.risk_control import FrameCounts

    cells, means = [], []
    for name in names:
        if not (out / f"{name}.npz").is_file():
            sys.exit(f"risk_validity.py: {out / (name + '.npz')} does not exist: record {name!r} first (record --name "
                     f"{name} --out {out})")
        with np.load(out / f"{name}.npz") as f:
            cells.append(f[f"{score}.cells"])
            means.append(f[f"{score}.means"])
    return FrameCounts.from_coverage_cells(np.concatenate(cells)), np.concatenate(means)


def analyse(args) -> None:
    from selseg.evaluation import risk_control
    from selseg.experiment.risk_validity import alarm_streams, in_domain_splits, shifted_splits

    if args.bet_fraction is not None:
        if not 0 < args.bet_fraction < 1:
            sys.exit(f"risk_validity.py: --bet-fraction {args.bet_fraction} must lie in (0, 1)")
        risk_control.WSR_BET_FRACTION = args.bet_fraction
    out = Path(args.out)
    home, home_means = _load(out, args.home, args.score)
    result = {"score": args.score, "home": args.home, "calibration_frames": args.calibration_frames,
              "splits": args.splits, "wsr_bet_fraction": risk_control.WSR_BET_FRACTION, "in_domain": {}, "shifted": {},
              "alarm": {}}
    for method in args.methods:
        result["in_domain"][method] = in_domain_splits(home, args.alphas, args.deltas, splits=args.splits,
                                                       calibration_frames=args.calibration_frames, method=method)
    rng = np.random.default_rng(0)
    order = rng.permutation(home.frames)
    calibration, stream = order[:args.calibration_frames], order[args.calibration_frames:]
    for name in args.shifted:
        shifted, shifted_means = _load(out, [name], args.score)
        result["shifted"][name] = [row for method in args.methods for row in shifted_splits(
            home, shifted, args.alphas, args.deltas, splits=args.splits, calibration_frames=args.calibration_frames,
            recalibration=tuple(args.recalibration), method=method)]
        result["alarm"][name] = alarm_streams(home_means[calibration], home_means[stream], shifted_means,
                                              runs=args.splits)
    (out / (args.name or "risk_validity.json")).write_text(json.dumps(result, indent=2))
    for method, rows in result["in_domain"].items():
        for r in rows:
            print(f"in-domain {method} alpha {r['alpha']} delta {r['delta']}: violations {r['violation_rate']:.3f} "
                  f"{[round(x, 3) for x in r['violation_interval']]}, coverage {r['coverage']:.3f} "
                  f"(oracle {r['oracle_coverage']:.3f})")
    for name, rows in result["shifted"].items():
        for r in rows:
            print(f"{name} {r['method']} recalibrated from {r['recalibrate']} alpha {r['alpha']} delta {r['delta']}: violations "
                  f"{r['violation_rate']:.3f}, coverage {r['coverage']:.3f} (oracle {r['oracle_coverage']:.3f})")
        a = result["alarm"][name]
        print(f"{name} alarm: median delay {a['median_delay']}, within 10 frames {a['within_10']:.2f}, false alarms "
              f"{a['false_alarms_per_1000']:.2f} per 1000 home frames")


def plot(args) -> None:
    """The curves of docs/evaluation.md "Certified risk": violation rate and coverage against
    alpha per method (in-domain splits), and the same under shift with a home calibration
    and recalibrated from K frames; the alarm's delay per shifted set."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    result = json.loads(Path(args.result).read_text())
    out = Path(args.figures)
    out.mkdir(parents=True, exist_ok=True)
    fig, (ax_v, ax_c) = plt.subplots(1, 2, figsize=(9, 3.4))
    for method, rows in result["in_domain"].items():
        for delta in sorted({r["delta"] for r in rows}, key=lambda d: -1 if d is None else d):
            sel = [r for r in rows if r["delta"] == delta]
            label = method if delta is None else f"{method}, delta {delta}"
            a = [r["alpha"] for r in sel]
            line, = ax_v.plot(a, [r["violation_rate"] for r in sel], marker="o", label=label)
            ax_v.fill_between(a, [r["violation_interval"][0] for r in sel], [r["violation_interval"][1] for r in sel],
                              color=line.get_color(), alpha=0.12)
            ax_c.plot(a, [r["coverage"] for r in sel], marker="o", color=line.get_color(), label=label)
    any_rows = next(iter(result["in_domain"].values()))
    ax_c.plot([r["alpha"] for r in any_rows if r["delta"] in (None, any_rows[0]["delta"])],
              [r["oracle_coverage"] for r in any_rows if r["delta"] in (None, any_rows[0]["delta"])], "k--", label="oracle")
    for d in sorted({r["delta"] for rows in result["in_domain"].values() for r in rows if r["delta"] is not None}):
        ax_v.axhline(d, color="grey", lw=0.8, ls=":")
    ax_v.set_xlabel("alpha (error rate of accepted pixels)")
    ax_v.set_ylabel("share of splits whose test part exceeds alpha")
    ax_c.set_xlabel("alpha")
    ax_c.set_ylabel("coverage kept on the test part")
    ax_c.legend(fontsize=7)
    fig.suptitle(f"{', '.join(result['home'])}: {result['splits']} splits, {result['calibration_frames']} calibration frames, "
                 f"{result['score']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "risk_in_domain.png", dpi=120)
    plt.close(fig)
    if result["shifted"]:
        names = list(result["shifted"])
        fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3.4), squeeze=False)
        for ax, name in zip(axes[0], names):
            rows = [r for r in result["shifted"][name] if r["delta"] in (None, 0.1)]
            for (method, k) in dict.fromkeys((r["method"], r["recalibrate"]) for r in rows):
                sel = [r for r in rows if r["method"] == method and r["recalibrate"] == k]
                ax.plot([r["alpha"] for r in sel], [r["violation_rate"] for r in sel], marker="o",
                        label=f"{method}, " + ("home calibration" if k == 0 else f"recalibrated on {k}"))
            ax.axhline(0.1, color="grey", lw=0.8, ls=":")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("alpha")
            ax.set_ylabel("violation rate (delta 0.1)")
        axes[0][-1].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out / "risk_shifted.png", dpi=120)
        plt.close(fig)
    print(f"wrote {out}/risk_in_domain.png" + (f" and {out}/risk_shifted.png" if result["shifted"] else ""))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record")
    r.add_argument("--checkpoint", required=True)
    r.add_argument("--test-set")
    r.add_argument("--images")
    r.add_argument("--labels")
    r.add_argument("--label-map")
    r.add_argument("--resize", type=int, nargs=2)
    r.add_argument("--scores", nargs="+", default=["max_softmax", "ood_decoder", "entropy"])
    r.add_argument("--name", required=True)
    r.add_argument("--out", required=True)
    a = sub.add_parser("analyse")
    a.add_argument("--out", required=True)
    a.add_argument("--home", nargs="+", required=True)
    a.add_argument("--shifted", nargs="*", default=[])
    a.add_argument("--score", default="max_softmax")
    a.add_argument("--alphas", type=float, nargs="+", default=[0.05, 0.10, 0.20])
    a.add_argument("--deltas", type=float, nargs="+", default=[0.05, 0.10])
    a.add_argument("--splits", type=int, default=200)
    a.add_argument("--calibration-frames", type=int, default=200)
    a.add_argument("--recalibration", type=int, nargs="+", default=[10, 25, 50])
    a.add_argument("--methods", nargs="+", default=["ltt", "ltt-wsr", "crc"], choices=["ltt", "ltt-wsr", "crc"])
    a.add_argument("--bet-fraction", type=float, help="the betting p-value's largest bet (ltt-wsr), as a fraction of "
                   "1 / (1 - alpha); default selseg.evaluation.risk_control.WSR_BET_FRACTION")
    a.add_argument("--name", help="the result file in --out (default risk_validity.json)")
    p = sub.add_parser("plot")
    p.add_argument("--result", required=True, help="analyse's JSON")
    p.add_argument("--figures", required=True, help="the folder for the PNGs")
    args = parser.parse_args()
    {"record": record, "analyse": analyse, "plot": plot}[args.command](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
