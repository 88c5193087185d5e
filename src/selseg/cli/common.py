"""What the commands share: the errors that are the user's, the progress bar, argument helpers."""

from __future__ import annotations

from selseg.errors import ArgumentError, InputFileError

# what the parser and --help need is imported at the top of each command's module; torch,
# Lightning and the library below a command are imported when the command runs (``selseg --help``
# answers at once)


def user_errors() -> tuple[type[BaseException], ...]:
    """The errors that are the user's to fix: one line on stderr and exit status 2."""
    from selseg.config import ConfigError
    from selseg.data.errors import DatasetError
    from selseg.evaluation.result import ResultFileError
    from selseg.model.checkpoint import CheckpointError
    from selseg.model.pretrained_weights import PretrainedWeightsUnavailable
    from selseg.training.run_folder import RunFolderError

    return (ArgumentError, CheckpointError, ConfigError, DatasetError, PretrainedWeightsUnavailable,
            ResultFileError, RunFolderError, InputFileError, FileNotFoundError)


def progress_bar(quiet: bool):
    from selseg.cli.progress import progress_bar as bar

    return bar(quiet)


def check_positive(value, name: str):
    from selseg.api.arguments import check_positive as check

    return check(value, name)


def check_non_negative(value, name: str):
    from selseg.api.arguments import check_non_negative as check

    return check(value, name)


def format_number(value) -> str:
    from selseg.evaluation.result import format_number as fmt

    return fmt(value)


def config_error(message: str) -> Exception:
    from selseg.config import ConfigError

    return ConfigError(message)


def overwrite_arg(p, what: str = "what --out holds (refused without it: evaluations made on it would describe "
                                  "frames that are gone)") -> None:
    p.add_argument("--overwrite", action="store_true", help=f"replace {what}")


def quiet_arg(p) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bar (there is none when stderr is not a terminal)")


def size(values) -> tuple[int, int] | None:
    return tuple(values) if values else None


def checkpoints_arg(p) -> None:
    p.add_argument("--checkpoint", required=True, nargs="+", metavar="CKPT",
                   help="a checkpoint or a shipped network's name (selseg models); several of one class table are "
                        "scored as their ensemble (mean probabilities)")


def one_or_list(paths: list[str]):
    return paths[0] if len(paths) == 1 else paths


def tta_args(p) -> None:
    p.add_argument("--tta-flip", action="store_true", help="test-time augmentation: also the mirrored frame")
    p.add_argument("--tta-scales", type=float, nargs="+", metavar="S",
                   help="test-time augmentation: the frame at these scales too (e.g. 0.75 1 1.25), probabilities "
                        "averaged over the views")


def label_map_arg(p) -> None:
    p.add_argument("--label-map", metavar="SOURCE:TARGET",
                   help="score the network in another class table through a shipped class map, e.g. "
                        "camvid:idd_level1 (labels in the target table's train ids; see docs/evaluation.md)")


def test_data_args(p, images_help: str, labels_help: str) -> None:
    g = p.add_argument_group("test data: a labelled folder pair (--images, --labels) or a dataset split (--test-set)")
    g.add_argument("--images", help=images_help)
    g.add_argument("--labels", help=labels_help)
    g.add_argument("--test-set", metavar="FORMAT:ROOT:SPLIT[:PART]",
                   help="a labelled split as published, every labelled pixel in-distribution, e.g. "
                        "idd_lite:../shared/data/idd-lite:train:test (PART val or test: a fixed part of the split)")


def test_data(args) -> dict:
    return dict(images=args.images, labels=args.labels, test_set=args.test_set)


def describe_machine(m: dict) -> str:
    from selseg.provenance import describe_machine as describe

    return describe(m)
