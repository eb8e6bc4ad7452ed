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

--calibration-sample DIR writes a calibration capture instead (and runs nothing else): 20
rendered views of a ChArUco board (calib/boards/charuco_a4.yaml) seen by a known rig, laid out
as 'rigkit capture' writes its folders:
  DIR/mono/NNN.png       the mono camera (1280x960, barrel distortion)
  DIR/color/NNN.png      the RealSense colour camera (640x480, 50 mm to the right)
  DIR/board.yaml         the board;  DIR/truth.yaml  the rig the views were rendered from
then calibrate it as you would your own captures:
  rigkit calibrate --board DIR/board.yaml --camera mono=DIR/mono --camera realsense=DIR/color \
      --out rig.yaml --report report.json
"""


def add_arguments(p) -> None:
    p.add_argument("--out", default="rigkit-demo", help="output folder (default ./rigkit-demo)")
    p.add_argument(
        "--clean",
        action="store_true",
        help="use the RealSense depth without the simulated noise and holes",
    )
    p.add_argument(
        "--calibration-sample",
        metavar="DIR",
        help="write a rendered calibration capture of a known rig to DIR instead (see above)",
    )


def run(args) -> int:
    import time
    from pathlib import Path

    from ..demo import format_metrics, run_demo, write_calibration_sample

    t0 = time.perf_counter()
    if args.calibration_sample:
        d = write_calibration_sample(Path(args.calibration_sample))
        print(
            f"wrote {d}/: mono/ and color/ (20 views of the board each), board.yaml, truth.yaml "
            f"in {time.perf_counter() - t0:.1f} s\ncalibrate it with: rigkit calibrate --board "
            f"{d}/board.yaml --camera mono={d}/mono --camera realsense={d}/color --out rig.yaml "
            "--report report.json"
        )
        return 0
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
