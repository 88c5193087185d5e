"""The active-learning loop of issue 36 (selseg.experiment.active_learning): a CamVid network
chooses frames of IDD's validation part to be labelled, round after round, by each rule; the
CamVid network is fine-tuned on every frame labelled so far (configs/camvid/finetune_idd.yaml,
through the class map camvid:idd_level1) and evaluated on IDD's test part. The pool is the
experiment's val-idd test-set folder (its frames named SEQ_ID.png, frames of IDD Lite's train
split); the test part's sequences are disjoint from it (checked).

    PYTHONPATH=ARCHIVE/src .venv/bin/python experiments/active_learning.py \\
        --checkpoint runs/experiments/camvid-table1/baseline/seed0/checkpoints/stage1.ckpt \\
        --pool runs/experiments/camvid-table1/test_sets/val-idd/images --out runs/al-idd/baseline \\
        --rules random rejected-share --rounds 25 50 100 200 --seeds 0 \\
        --set model.backbone=resnet18 --set model.pretrained=false
"""

from __future__ import annotations

import argparse


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="the network trained in the first domain")
    p.add_argument("--pool", required=True, help="unlabelled frames of the new domain (named as frames of the split)")
    p.add_argument("--out", required=True)
    p.add_argument("--config", default="configs/camvid/finetune_idd.yaml")
    p.add_argument("--test-set", default="idd_lite:../shared/data/idd-lite:train:test")
    p.add_argument("--label-map", default="camvid:idd_level1")
    p.add_argument("--rules", nargs="+", default=["random", "rejected-share"])
    p.add_argument("--rounds", type=int, nargs="+", default=[25, 50, 100, 200])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--score", default="max_softmax")
    p.add_argument("--coverage", type=float, default=0.6)
    p.add_argument("--resize", type=int, nargs=2, default=[180, 240])
    p.add_argument("--bootstrap", type=int, default=1000)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="fine-tuning config overrides")
    p.add_argument("--publish", metavar="DIR", help="then copy the curves and every round's queue and metrics to DIR")
    p.add_argument("--summary-only", action="store_true",
                   help="start nothing: the curves of the rounds evaluated so far (each chain to its first unfinished round)")
    a = p.parse_args()
    from selseg.cli.main import user_errors  # after parsing: --help and usage errors answer at once
    from selseg.experiment.active_learning import LoopPlan, publish_loop, run_active_learning

    plan = LoopPlan(checkpoint=a.checkpoint, config=a.config, pool=a.pool, test_set=a.test_set, out=a.out,
                    rounds=tuple(a.rounds), rules=tuple(a.rules), seeds=tuple(a.seeds), score=a.score,
                    coverage=a.coverage, resize=tuple(a.resize), label_map=a.label_map, overrides=tuple(a.set),
                    bootstrap=a.bootstrap)
    try:
        plan.check()
    except ValueError as err:  # bad --rules / --rounds
        p.error(str(err))
    try:
        run_active_learning(plan, log=lambda line: print(f"active-learning: {line}", flush=True),
                            summary_only=a.summary_only)
        if a.publish:
            written = publish_loop(a.out, a.publish)
            print(f"active-learning: published {len(written)} files to {a.publish}")
    except user_errors() as err:  # a missing file or folder, a bad dataset: one line, exit status 2
        p.exit(2, f"active-learning: error: {err}\n")


if __name__ == "__main__":
    main()
