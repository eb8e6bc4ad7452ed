"""`rigkit demo`: run every method on the bundled sample pair and write a comparison."""

from __future__ import annotations

DESCRIPTION = """\
Run rigkit on real data that ships with it, with no camera and no download: the Middlebury 2014
Motorcycle pair. The left view plays your mono camera; the right view plays a RealSense beside it
(colour at half size, depth from its ground truth with RealSense-like noise and holes).

It runs both fitting methods (reproject, feature paper/robust) and stereo, then writes to --out:
  depth_<method>.png     16-bit depth in mm for the mono camera (0 = unknown)
  preview_<method>.png   the same, coloured (near red, far blue, one scale for all)
  comparison.png         inputs, every method and its error map, side by side
  cloud_reproject.ply    a coloured point cloud of the reprojected depth
  gt_depth.png, mask.png the ground truth and the pixels scored; metrics.json
  mono.png, realsense_color.png, realsense_depth.png, rig.yaml
                         the inputs, to try 'rigkit fit' on yourself (docs/guide.md)
and prints a table of the metrics; 'rigkit eval' on the same files gives the same numbers.
"""


def add_arguments(p) -> None:
    p.add_argument("--out", default="rigkit-demo", help="output folder (default ./rigkit-demo)")
    p.add_argument(
        "--clean",
        action="store_true",
        help="use the RealSense depth without the simulated noise and holes",
    )


def run(args) -> int:
    import time
    from pathlib import Path

    from ..demo import format_metrics, run_demo

    t0 = time.perf_counter()
    metrics = run_demo(Path(args.out), degrade=not args.clean)
    print(format_metrics(metrics))
    out = Path(args.out)
    print(
        f"\nwrote {out}/ in {time.perf_counter() - t0:.1f} s: comparison.png, depth_*.png, "
        "preview_*.png, cloud_reproject.ply, metrics.json"
    )
    print(
        f"check a row with: rigkit eval --pred {out}/depth_reproject.png "
        f"--gt {out}/gt_depth.png --mask {out}/mask.png"
    )
    return 0
