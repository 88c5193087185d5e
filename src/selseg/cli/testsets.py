"""``selseg make-ood-testset`` and ``selseg make-shifted-testset``."""

from __future__ import annotations

from selseg.conventions import IGNORE_INDEX, OOD_LABEL
from selseg.errors import ArgumentError
from selseg.cli.common import config_error, overwrite_arg, progress_bar, quiet_arg


def add_make_testset(sub) -> None:
    p = sub.add_parser("make-ood-testset", help="paste OoD objects (COCO masks or RGBA cut-outs) into test frames")
    p.add_argument("--in-dist", required=True, help="in-distribution dataset root")
    p.add_argument("--format", default="segnet", help="its layout: segnet (CamVid), cityscapes, bdd100k, wilddash, idd_lite, idd")
    p.add_argument("--class-table", help="its class table (default: the format's own)")
    p.add_argument("--split", default="test")
    p.add_argument("--part", choices=("val", "test"),
                   help="only this fixed part of the split (whole sequences on one side; e.g. IDD Lite's train "
                        "split as a validation and a test part)")
    p.add_argument("--coco-annotations", help="COCO instances_*.json (with --coco-images)")
    p.add_argument("--coco-images", help="the folder of the COCO images")
    p.add_argument("--exclude", nargs="*", help="COCO categories never pasted (default: the driving classes)")
    p.add_argument("--cutouts", help="a folder of RGBA cut-outs (alpha = object), instead of COCO")
    p.add_argument("--shapes-from", metavar="FOLDER", help="natural images cut with random shape masks, instead of "
                                                          "COCO (e.g. the OoD pool, with --shapes-part holdout)")
    p.add_argument("--shapes-part", default="holdout", choices=("all", "train", "holdout"),
                   help="which part of --shapes-from (the fixed CRC32 split of data.ood; default holdout)")
    p.add_argument("--shapes-holdout-fraction", type=float, default=0.2)
    p.add_argument("--shapes-half", type=int, choices=(0, 1), help="only one half of that part (a second fixed rule): "
                                                                  "e.g. 0 for a validation set, 1 for the test set")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects", type=int, nargs=2, default=[1, 2], metavar=("MIN", "MAX"), help="objects per frame")
    p.add_argument("--height", type=float, nargs=2, default=[0.15, 0.4], metavar=("MIN", "MAX"),
                   help="object height as a fraction of the frame height")
    p.add_argument("--ood-id", type=int, default=OOD_LABEL)
    p.add_argument("--ignore-id", type=int, default=IGNORE_INDEX)
    p.add_argument("--limit", type=int, help="only the first N frames")
    p.add_argument("--in-dist-pastes", type=float, default=0.0, metavar="FRACTION",
                   help="this share of the pastes are shape cut-outs of other frames of the split, keeping their "
                        "labels: pasted regions that are not OoD, a control for detectors of seams")
    p.add_argument("--feather", type=float, default=0.0, metavar="SIGMA",
                   help="soft-edged pastes: the object's mask blurred by a Gaussian of SIGMA pixels is its opacity "
                        "(labels follow its 0.5 level); 0: hard edges")
    overwrite_arg(p)
    quiet_arg(p)
    p.set_defaults(func=cmd_make_testset)


def cmd_make_testset(args) -> int:
    from selseg.api import make_ood_testset
    from selseg.data.object_sources import CocoSource, ShapeSource

    if bool(args.coco_annotations) != bool(args.coco_images):
        raise ArgumentError("--coco-annotations and --coco-images go together")
    coco = CocoSource(args.coco_annotations, args.coco_images, args.exclude) if args.coco_annotations else None
    shapes = (ShapeSource(args.shapes_from, args.shapes_part, args.shapes_holdout_fraction, args.shapes_half)
              if args.shapes_from else None)
    with progress_bar(args.quiet) as progress:
        out = make_ood_testset(args.in_dist, out=args.out, format=args.format, class_table=args.class_table,
                               split=args.split, coco=coco, shapes=shapes, cutouts=args.cutouts, seed=args.seed,
                               objects=tuple(args.objects), height=tuple(args.height), ood_id=args.ood_id,
                               ignore_id=args.ignore_id, limit=args.limit, in_dist_pastes=args.in_dist_pastes,
                               feather=args.feather, part=args.part, overwrite=args.overwrite, progress=progress)
    print(f"selseg: wrote {out}/images, {out}/labels (OoD id {args.ood_id}, ignore id {args.ignore_id}) "
          f"and {out}/manifest.json")
    return 0


def add_make_shifted(sub) -> None:
    p = sub.add_parser("make-shifted-testset", help="frames of a labelled set under distribution shifts (ImageNet-C "
                                                    "corruptions, colour shifts), labels unchanged")
    source = p.add_argument_group("source: a labelled folder (--images, --labels) or a dataset split (--in-dist)")
    source.add_argument("--images", help="a folder of frames, e.g. a make-ood-testset folder's images/")
    source.add_argument("--labels", help="their label maps (same stems)")
    source.add_argument("--in-dist", help="a dataset root instead (with --format, --split)")
    source.add_argument("--format", default="segnet", help="its layout: segnet (CamVid), cityscapes, bdd100k, wilddash, idd_lite, idd")
    source.add_argument("--class-table", help="the class table (default: the format's, or the source manifest's)")
    source.add_argument("--split", default="test")
    p.add_argument("--out", help="the folder to write (images/, labels/, manifest.json)")
    p.add_argument("--corruptions", nargs="+", default=["all"], metavar="NAME",
                   help="corruptions or families (noise, blur, weather, digital, colour) or all (default)")
    p.add_argument("--severities", type=int, nargs="+", default=[1, 2, 3, 4, 5], metavar="S", help="of 1-5")
    p.add_argument("--copies", type=int, help="(corruption, severity) pairs per frame, dealt evenly over the pool "
                                              "(default: every pair for every frame)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"),
                   help="corrupt (and write) at this size: the size the model is evaluated at")
    p.add_argument("--ood-id", type=int, help="recorded in the manifest (default: the source's)")
    p.add_argument("--ignore-id", type=int, help="void label value (default: the source's; 255 for --in-dist)")
    p.add_argument("--limit", type=int, help="only the first N source frames")
    p.add_argument("--preview", metavar="FRAME", help="instead: draw FRAME under every corruption into --preview-out")
    p.add_argument("--preview-out", metavar="PNG", help="the preview grid to write")
    p.add_argument("--list", action="store_true", help="instead: list the corruptions and their families")
    overwrite_arg(p)
    quiet_arg(p)
    p.set_defaults(func=cmd_make_shifted)


def cmd_make_shifted(args) -> int:
    from selseg.api import make_shifted_testset, preview_corruptions
    from selseg.evaluation.corruptions import CORRUPTIONS

    if args.list:
        for c in CORRUPTIONS.values():
            print(f"{c.name:18s} {c.family}")
        return 0
    if args.preview_out and not args.preview:
        raise ArgumentError("--preview-out goes with --preview FRAME (the frame to draw)")
    if args.preview:
        if not args.preview_out:
            raise config_error("--preview needs --preview-out PNG")
        out = preview_corruptions(args.preview, out=args.preview_out, corruptions=tuple(args.corruptions),
                                  severities=tuple(args.severities), resize=args.resize, seed=args.seed)
        print(f"selseg: wrote {out}")
        return 0
    if not args.out:
        raise config_error("--out is required (or --preview / --list)")
    with progress_bar(args.quiet) as progress:
        out = make_shifted_testset(out=args.out, images=args.images, labels=args.labels, in_dist=args.in_dist,
                                   format=args.format, class_table=args.class_table, split=args.split,
                                   corruptions=tuple(args.corruptions), severities=tuple(args.severities),
                                   copies=args.copies, seed=args.seed, resize=args.resize, ood_id=args.ood_id,
                                   ignore_id=args.ignore_id, limit=args.limit, overwrite=args.overwrite,
                                   progress=progress)
    frames = sum(1 for _ in (out / "images").glob("*.png"))
    print(f"selseg: wrote {frames} shifted frames to {out}/images, {out}/labels and {out}/manifest.json")
    return 0
