"""``selseg preview-augment``: augmented training samples drawn."""

from __future__ import annotations

from pathlib import Path

from selseg.cli.common import check_positive


def add_preview(sub) -> None:
    p = sub.add_parser("preview-augment", help="draw augmented training samples with the OoD label outlined")
    p.add_argument("--config", required=True, help="YAML experiment config (its data and augmentation)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--count", type=int, default=8, help="number of samples (default 8)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_preview)


def cmd_preview(args) -> int:
    from selseg.augmentation.preview import augmented_samples, draw_grid
    from selseg.config import load_config

    from selseg.api.paths import check_input_file, check_output_file

    check_positive(args.count, "--count")
    check_input_file(args.config, "--config", "YAML config")
    check_output_file(args.out, "--out")
    cfg = load_config(args.config, list(args.overrides))
    out = draw_grid(augmented_samples(cfg, args.count, args.seed), Path(args.out),
                    title=f"{cfg.augmentation.name}: top row in-distribution backgrounds, bottom row OoD backgrounds"
                    if cfg.augmentation.name == "domainmix" else cfg.augmentation.name)
    print(f"selseg: wrote {out}")
    return 0
