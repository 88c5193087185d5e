"""docs/results.md, the findings report, from experiments/report.yaml and the published result
folders (docs/results*/summary.json and their metrics.json files).

    .venv/bin/python experiments/results_report.py            # writes docs/results.md
    .venv/bin/python experiments/results_report.py --check    # exit 1 if docs/results.md is stale

report.yaml holds the words (each question, its answer, the regimes) and says which tables to
draw from which folder; every number in the report comes from the folders. In the words,
``{{s:ALIAS|TASK|ROW|KEY}}`` is a summary's number (mean over seeds; ``|ci`` appended: seed 0's
95% interval instead) and ``{{m:FILE|SCORER|KEY}}`` a published metrics.json's (``KEY``
``miou@0.6`` / ``aurc`` / ``miou``; ``|ci`` likewise), so a re-published folder changes the words'
numbers too. The dated history the report replaced is docs/notebook.md.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
SPEC = REPO / "experiments" / "report.yaml"
OUT = REPO / "docs" / "results.md"
PLACEHOLDER = re.compile(r"\{\{(s|m):([^}]+)\}\}")


def fmt(value) -> str:
    return "n/a" if value is None or value != value else f"{value:.3f}"


def fmt_ci(bounds) -> str:
    return "" if not bounds else f"[{bounds[0]:.3f}, {bounds[1]:.3f}]"


class Report:
    def __init__(self, spec: dict, root: Path = REPO) -> None:
        self.spec, self.root = spec, root
        self.summaries = {alias: json.loads((root / path).read_text()) for alias, path in spec["summaries"].items()}

    def entry(self, alias: str, task: str, row: str) -> dict:
        try:
            return self.summaries[alias][task][row]
        except KeyError:
            raise KeyError(f"report.yaml: no row {row!r} of task {task!r} in summary {alias!r} "
                           f"({self.spec['summaries'].get(alias)})") from None

    def metrics_number(self, path: str, scorer: str, key: str, ci: bool):
        metrics = json.loads((self.root / path).read_text())
        if ci:
            boot = metrics["bootstrap"]
            return fmt_ci(boot["seg.miou"] if key == "miou" else boot["coverage"][scorer][key])
        if key == "miou":
            return fmt(metrics["seg"]["miou"])
        cov = metrics["scorers"][scorer]["coverage"]
        return fmt(cov["aurc"] if key == "aurc" else cov["miou_at"][key.removeprefix("miou@")])

    def fill(self, text: str) -> str:
        def one(match: re.Match) -> str:
            kind, fields = match.group(1), match.group(2).split("|")
            ci = fields[-1] == "ci"
            fields = fields[:-1] if ci else fields
            if kind == "m":
                return self.metrics_number(*fields, ci)
            alias, task, row, key = fields
            e = self.entry(alias, task, row)
            return fmt_ci(e["interval_seed0"].get(key)) if ci else fmt(e["numbers"].get(key))
        return PLACEHOLDER.sub(one, text.strip())

    def cell(self, e: dict, key: str, interval: bool = True) -> str:
        text = fmt(e["numbers"].get(key))
        seeds = e["per_seed"].get(key, [])
        if len(seeds) > 1:
            text += " (" + ", ".join(fmt(v) for v in seeds) + ")"
        if interval and e["interval_seed0"].get(key):
            text += " " + fmt_ci(e["interval_seed0"][key])
        return text

    def table(self, t: dict) -> str:
        if "markdown" in t:
            return self.fill(t["markdown"])
        summary = self.summaries[t["summary"]]
        tasks = t["tasks"]
        rows = t.get("rows") or [r for r, e in summary[tasks[0]].items() if e["group"] == "main"]
        if t["kind"] == "ood":
            head = ["row", "score", "seeds"] + [f"{task}: best IoU [95%]" for task in tasks] + \
                   [f"{task}: AP" for task in tasks] + ["clean test mIoU"]
            lines = []
            for row in rows:
                es = [self.entry(t["summary"], task, row) for task in tasks]
                cov = summary.get("coverage", {}).get(row)
                lines.append([row, es[0]["score"], str(len(es[0]["seeds"]))] + [self.cell(e, "best_iou") for e in es]
                             + [self.cell(e, "ap", False) for e in es] + [self.cell(cov, "miou", False) if cov else "n/a"])
        else:  # coverage
            head = ["row", "score", "seeds"] + [f"{task}: mIoU@60% [95%] (mIoU at 100%)" for task in tasks]
            lines = []
            for row in rows:
                es = [summary[task].get(row) for task in tasks]
                first = next(e for e in es if e)
                lines.append([row, first["score"], str(len(first["seeds"]))] +
                             [f"{self.cell(e, 'miou@0.6')} ({fmt(e['numbers'].get('miou'))})" if e else "n/a"
                              for e in es])
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] +
                         ["| " + " | ".join(line) + " |" for line in lines])

    def render(self) -> str:
        s = self.spec
        out = [f"# {s['title']}", "", self.fill(s["intro"]), "", "## Findings", "",
               "| question | answer | regime | section |", "|---|---|---|---|"]
        for q in s["questions"]:
            out.append(f"| {q['question']} | {self.fill(q['short'])} | {q['regime']} | [{q['title']}](#{anchor(q['title'])}) |")
        out += ["", "Regimes:", ""]
        out += [f"* **{name}**: {self.fill(text)}" for name, text in s["regimes"].items()]
        for q in s["questions"]:
            out += ["", f"## {q['title']}", "", f"*{q['question']}* Regime: {q['regime']}.", "", self.fill(q["answer"])]
            for t in q.get("tables", []):
                source = t.get("source") or f"`{s['summaries'][t['summary']]}`"
                out += ["", f"{self.fill(t['caption'])} (from {source}):", "", self.table(t)]
        out += ["", "## Not measured", "", self.fill(s["not_measured"]), ""]
        return "\n".join(out)


def anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^a-z0-9 _-]", "", title.lower()).replace(" ", "-")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spec", default=str(SPEC))
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--check", action="store_true", help="compare with --out instead of writing it")
    args = p.parse_args(argv)
    text = Report(yaml.safe_load(Path(args.spec).read_text())).render()
    if args.check:
        if Path(args.out).read_text() != text:
            print(f"{args.out} is not what {args.spec} and the published folders give: rerun "
                  "experiments/results_report.py", file=sys.stderr)
            return 1
        return 0
    Path(args.out).write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
