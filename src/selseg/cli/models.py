"""``selseg models`` (the shipped networks) and ``selseg export-weights`` (a checkpoint's
network as a weights file): parsing and printing only."""

from __future__ import annotations

from pathlib import Path


def add_models(sub) -> None:
    p = sub.add_parser("models", help="list the trained networks shipped with selseg (use one with --checkpoint NAME)")
    p.add_argument("--names", action="store_true", help="the names alone, one a line (for scripts)")
    p.set_defaults(func=cmd_models)


def cmd_models(args) -> int:
    from selseg.api.zoo import list_models

    networks = list_models()
    if args.names:
        for n in networks:
            print(n.name)
        return 0
    if not networks:
        print("no shipped networks in this install")
        return 0
    keys = list(dict.fromkeys(k for n in networks for k in n.figures))
    print("| name | network | " + " | ".join(keys) + " | model card |")
    print("|---|---|" + "---|" * len(keys) + "---|")
    for n in networks:
        print(f"| {n.name} | {n.summary} | " + " | ".join(str(n.figures.get(k, "")) for k in keys) + f" | {n.card} |")
    print("\nUse one by name wherever a checkpoint goes: selseg predict --checkpoint NAME ..., "
          "load_checkpoint(NAME), model.init_checkpoint=NAME.")
    return 0


def add_export_weights(sub) -> None:
    p = sub.add_parser("export-weights", help="write a checkpoint's network as a safetensors weights file (weights and "
                                              "metadata only: what the shipped networks are)")
    p.add_argument("--checkpoint", required=True, help="a .ckpt of selseg train, or a shipped network's name")
    p.add_argument("--out", required=True, help="NAME.safetensors")
    p.add_argument("--fp32", action="store_true", help="keep fp32 tensors (default: fp16, half the size)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.set_defaults(func=cmd_export_weights)


def cmd_export_weights(args) -> int:
    from selseg.api.zoo import export_weights

    out, digest = export_weights(args.checkpoint, args.out, half=not args.fp32, overwrite=args.overwrite)
    print(f"wrote {out} ({Path(out).stat().st_size / 2**20:.1f} MiB, {'fp32' if args.fp32 else 'fp16'}), sha256 {digest}")
    return 0
