"""``selseg compare``: the table and plots of several evaluations."""

from __future__ import annotations



def add_compare(sub) -> None:
    p = sub.add_parser("compare", help="Table-I-like markdown, coverage plot and ROC/PR plots of several runs")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders or metrics.json files")
    p.add_argument("--out", required=True)
    p.add_argument("--scores", nargs="+", default=["ood_decoder", "max_softmax"])
    p.set_defaults(func=cmd_compare)


def cmd_compare(args) -> int:
    from selseg.api import compare

    out = compare(args.runs, out=args.out, scores=tuple(args.scores))
    print(f"selseg: wrote {out}/table.md, {out}/coverage.png, {out}/roc_pr.png")
    return 0
