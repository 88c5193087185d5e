"""Every subcommand, every path and number it takes, each class of bad value: exit status 2, one
line on stderr that names the value, no traceback, nothing written. The cases are generated from
the parser: a new option fails :func:`test_every_option_has_a_kind` until it is given a kind
here, and is then covered by every case of its kind."""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

import pytest

from selseg.cli.main import build_parser, main
from tests.anomaly_layouts import write_anomaly_folder
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = str(resources.files("selseg") / "configs" / "demo.yaml")
CHECKPOINT = str(Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt")
READ_ONLY = "/sys/selseg-never"  # /sys is read-only, for root too


def _read_only_here() -> bool:
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(dir="/sys")
    except OSError:
        return True
    os.close(fd)
    os.unlink(probe)
    return False

# what each option (or positional) holds; None: not a path or number (a flag, a name, a choice, text)
KINDS = {
    "checkpoint": "in_file", "config": "in_file", "calibration": "in_file", "coco_annotations": "in_file",
    "preview": "in_file", "file": "in_file",
    "images": "in_dir", "labels": "in_dir", "in_dist": "in_dir", "coco_images": "in_dir", "cutouts": "in_dir",
    "shapes_from": "in_dir", "calibration_images": "in_dir", "parity_images": "in_dir", "parity_labels": "in_dir",
    "parity_ood_images": "in_dir", "parity_ood_labels": "in_dir", "restore": "in_dir", "root": "in_dir",
    "images_root": "in_dir",
    "inputs": "in_path", "runs": "in_path", "pool": "in_dir", "path": "in_path",
    "run_dir": "out_dir", "copy_to": "out_dir", "publish": "out_dir",
    "json": "out_file", "preview_out": "out_file",
    "count": "number", "seed": "number", "height": "number", "width": "number", "opset": "number",
    "calibration_count": "number", "batch_size": "number", "bootstrap": "number", "examples": "number",
    "component_sizes": "number", "ood_id": "number", "ignore_id": "number", "resize": "number", "tpr": "number",
    "coverages": "number", "threshold": "number", "coverage": "number", "fps": "number", "max_frames": "number",
    "threads": "number", "limit": "number", "in_dist_pastes": "number", "feather": "number", "objects": "number",
    "shapes_holdout_fraction": "number", "copies": "number", "severities": "number", "tta_scales": "number",
    "workers": "number", "in_dist_values": "number", "anomaly_values": "number", "figure_frames": "number", "candidates": "number",
    "parity_ignore_id": "number", "parity_resize": "number", "parity_ood_id": "number",
    "risk": "number", "delta": "number", "bag": "in_path",
}
OUT_FILE_COMMANDS = {"calibrate", "select-hardest", "export", "preview-augment", "export-weights"}  # their --out is a file
NOT_PATHS = {"help", "overrides", "resume", "no_eval", "verbose", "quiet", "format", "class_table", "split", "part",
             "exclude", "shapes_part", "shapes_half", "score", "label_map", "tta_flip", "group_by", "by", "int8",
             "calibration_method", "parity_score", "video", "ood_only", "corruptions", "list", "overwrite",
             "schedule", "rows", "seeds", "tasks", "no_train", "summary_only", "reevaluate", "splits", "verify",
             "test_set", "scores", "data_command", "command", "suite", "export", "method", "rule", "fp32", "names",
             "risk_method", "per_class_risk", "topic", "out_format", "copy_input"}


def commands() -> dict[str, object]:
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    found = {}
    for name, parser in sub.choices.items():
        if name == "data":
            inner = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
            found.update({f"data {n}": p for n, p in inner.choices.items()})
        else:
            found[name] = parser
    return found


def kind(command: str, dest: str) -> str | None:
    if dest == "out":
        return "out_file" if command in OUT_FILE_COMMANDS else "out_dir"
    return KINDS.get(dest)


def test_every_option_has_a_kind():
    unknown = sorted(f"{c}: {a.dest}" for c, p in commands().items() for a in p._actions
                     if a.dest != "out" and a.dest not in KINDS and a.dest not in NOT_PATHS)
    assert not unknown, f"give these options a kind in {__file__}: {unknown}"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Valid inputs of every kind, a base command line per subcommand that would run, and the bad values."""
    tmp = tmp_path_factory.mktemp("paths")
    seg, ood = write_segnet_tree(tmp / "id", {"train": 2, "val": 1, "test": 2}), write_ood_folder(tmp / "ood")
    images, labels = seg / "test", seg / "testannot"
    (tmp / "empty.bin").write_bytes(b"")
    (tmp / "binary.bin").write_bytes(os.urandom(2048))
    (tmp / "a_file.txt").write_text("not a folder\n")
    (tmp / "a_folder").mkdir()
    anomaly_folder, _ = write_anomaly_folder(tmp / "anomaly")
    metrics = tmp / "metrics.json"
    metrics.write_text(json.dumps({"not": "metrics"}))
    experiment = tmp / "e.yaml"
    experiment.write_text(f"name: e\nout: {tmp / 'e-out'}\nrows: [{{name: a, config: {DEMO}}}]\n")
    new = lambda name: str(tmp / "new" / name)  # noqa: E731  outputs that must not appear
    base = {
        "train": ["train", "--config", DEMO, *sum((["--set", o] for o in tiny_overrides(tmp, seg, ood, (1, 1))), []),
                  "--run-dir", new("run")],
        "demo": ["demo", "--out", new("demo")],
        "preview-augment": ["preview-augment", "--config", DEMO, "--set", f"data.in_dist.root={seg}", "--set",
                            f"data.ood.root={ood}", "--set", "data.in_dist.class_table=synthetic_streets",
                            "--out", new("grid.png")],
        "export": ["export", "--checkpoint", CHECKPOINT, "--out", new("m.onnx"), "--height", "32", "--width", "32"],
        "evaluate": ["evaluate", "--checkpoint", CHECKPOINT, "--images", str(images), "--labels", str(labels),
                     "--out", new("eval")],
        "make-ood-testset": ["make-ood-testset", "--in-dist", str(seg), "--class-table", "synthetic_streets",
                             "--shapes-from", str(ood), "--out", new("testset")],
        "make-shifted-testset": ["make-shifted-testset", "--images", str(images), "--labels", str(labels),
                                 "--corruptions", "gaussian_noise", "--severities", "1", "--out", new("shifted")],
        "calibrate": ["calibrate", "--checkpoint", CHECKPOINT, "--images", str(images), "--labels", str(labels),
                      "--out", new("cal.json")],
        "predict": ["predict", "--checkpoint", CHECKPOINT, str(images), "--out", new("pred")],
        "select-hardest": ["select-hardest", "--checkpoint", CHECKPOINT, "--images", str(images), "--labels",
                           str(labels), "--count", "1", "--out", new("h.json")],
        "compare": ["compare", str(metrics), "--out", new("compare")],
        "select-for-labelling": ["select-for-labelling", str(images), "--checkpoint", CHECKPOINT, "--count", "1",
                                 "--rule", "random", "--out", new("queue.csv")],
        "benchmark": ["benchmark", "folder", "--root", str(anomaly_folder), "--checkpoint", CHECKPOINT,
                      "--out", new("bench")],
        "experiment": ["experiment", str(experiment), "--summary-only", "--publish", new("published")],
        "data check": ["data", "check", str(seg), "--format", "segnet", "--json", new("check.json")],
        "weights": ["weights"],
        "models": ["models"],
        "export-weights": ["export-weights", "--checkpoint", CHECKPOINT, "--out", new("w.safetensors")],
    }
    bad = {
        "in_file": [str(tmp / "missing.ckpt"), str(tmp / "a_folder"), str(tmp / "empty.bin"), str(tmp / "binary.bin")],
        "in_dir": [str(tmp / "missing"), str(tmp / "a_file.txt")],
        "in_path": [str(tmp / "missing"), str(tmp / "empty.bin"), str(tmp / "binary.bin")],
        "out_dir": [str(tmp / "a_file.txt"), *([f"{READ_ONLY}/out"] if _read_only_here() else [])],
        "out_file": [str(tmp / "a_folder"), *([f"{READ_ONLY}/out.json"] if _read_only_here() else [])],
        "number": ["-7", "abc"],
    }
    return base, bad, tmp / "new"


def cases():
    for command, parser in commands().items():
        for action in parser._actions:
            k = kind(command, action.dest)
            if k is not None:
                yield command, action, k


CASES = list(cases())


@pytest.mark.parametrize("command, action, k", CASES, ids=[f"{c} {a.dest}" for c, a, _ in CASES])
def test_a_bad_value_stops_the_command_before_it_writes(world, command, action, k, capsys):
    base, bad, new = world
    for value in bad[k]:
        argv = list(base[command])
        flag = action.option_strings[-1] if action.option_strings else None
        n = 1 if action.nargs in (None, "?") else (action.nargs if isinstance(action.nargs, int) else 1)
        replaced = flag in argv or flag is None
        if flag in argv:
            i = argv.index(flag)
            argv[i + 1:i + 1 + n] = [value] * n
        elif flag is not None:
            argv += [flag, *[value] * n]
        else:  # a positional: replace the base's (predict's images, compare's run, the experiment file, the data root)
            positional = {"predict": 3, "compare": 1, "experiment": 1, "data check": 2, "select-for-labelling": 1}[command]
            argv[positional] = value
        if command == "train" and action.dest == "config":
            argv = [a for a in argv if a != "--set"][:1] + ["--config", value, "--run-dir", str(new / "run")]
        try:
            code = main(argv)
        except SystemExit as exit:  # argparse: not a number
            code = exit.code
        err = capsys.readouterr().err
        assert code == 2, f"{argv}: exit {code}; stderr: {err[-500:]}"
        assert "Traceback" not in err and err.count("\n") >= 1, err
        if not (k == "number" and value == "abc"):  # argparse's own usage message is two lines
            assert err.count("\n") == 1 and err.startswith("selseg: error: "), err
            shown = value if k != "number" else value.lstrip("-")
            if replaced:  # the base's other values are valid: the refusal must be about this one
                assert shown in err or Path(value).name in err, f"{argv}: the error does not name {value!r}: {err}"
        assert not new.exists() or not any(new.iterdir()), f"{argv} wrote {sorted(new.rglob('*'))}"
