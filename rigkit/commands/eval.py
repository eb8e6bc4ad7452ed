"""`rigkit eval`: compare predicted depth maps with ground truth."""

from __future__ import annotations

from ._common import add_depth_scale, add_skip_missing  # stdlib only: keeps --help fast

DESCRIPTION = """\
Compare predicted depth maps with ground truth, overall and per frame. --pred and --gt are each
a file or a folder (frames pair by file-name stem); any depth format rigkit reads (.png 16-bit in
units of --depth-scale, .npy float metres, .pfm). --mask is an image (non-zero = evaluate) or a
folder of them.

Metrics, over pixels where the ground truth is known (and the mask is set):
  coverage    share that got a predicted depth
  AbsRel      mean |pred - gt| / gt over covered pixels
  RMSE        root mean square error in metres, covered pixels
  MedRel      median |pred - gt| / gt, covered pixels
  d<1.25      share of covered pixels with max(pred/gt, gt/pred) < 1.25
  good        share of ALL evaluated pixels within 5% of the truth (missing counts as not good)

example:
  rigkit eval --pred out/ --gt groundtruth/ --json metrics.json
"""


def add_arguments(p) -> None:
    p.add_argument("--pred", required=True, help="predicted depth file or folder")
    p.add_argument("--gt", required=True, help="ground-truth depth file or folder")
    p.add_argument(
        "--mask",
        help="mask image or folder (non-zero pixels are evaluated); one image serves every frame",
    )
    add_skip_missing(p)
    add_depth_scale(p, "for both pred and gt")
    p.add_argument(
        "--gt-depth-scale",
        type=float,
        metavar="M",
        help="a different scale for the ground truth's PNGs (default: --depth-scale)",
    )
    p.add_argument(
        "--good-threshold",
        type=float,
        default=0.05,
        metavar="REL",
        help="relative error counted as good (default 0.05 = 5%%)",
    )
    p.add_argument("--json", metavar="PATH", help="also write the metrics as JSON")


def run(args) -> int:
    import json

    from .. import io
    from ..errors import given_by
    from ..evaluate import evaluate_files, format_table
    from ._common import progress, report_skipped

    specs = {"pred": (args.pred, io.depth.DEPTH_EXTS), "gt": (args.gt, io.depth.DEPTH_EXTS)}
    if args.mask:
        specs["mask"] = (args.mask, io.images.IMAGE_EXTS)
    inputs = {}
    for role, (spec, exts) in specs.items():
        with given_by(f"--{role}"):
            inputs[role] = io.list_files(spec, exts)
    pairing = io.pair_frames(inputs, skip_missing=args.skip_missing, shared=("mask",))
    report_skipped(pairing.missing)
    frames = pairing.frames
    report = evaluate_files(
        progress(frames, desc="eval"),
        scale=args.depth_scale,
        gt_scale=args.gt_depth_scale or args.depth_scale,
        good_threshold=args.good_threshold,
    )
    print(format_table(report))
    if args.json:
        io.atomic_write_text(args.json, json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
