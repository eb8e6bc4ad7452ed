"""Calibrate a mono + RealSense rig end to end, without any hardware.

1. write a printable board (what you would print),
2. render 20 "captures" of that board from a known rig (a 1280x960 mono camera with barrel
   distortion and a 640x480 RealSense colour camera 5 cm to its right) into mono/ and rs/,
3. run `rigkit calibrate` on those folders exactly as you would on real captures,
4. compare the rig file with the truth.

Run: python examples/calibrate_rig.py [--out rigkit-calib-example]
Then look at OUT/report.png and OUT/report.json, and read docs/calibration.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml

from rigkit.calib import board_from_dict, write_board
from rigkit.calib.extrinsics import rotation_angle_deg
from rigkit.calib.views import random_board_poses, render_rig_views
from rigkit.cli import main as rigkit
from rigkit.io import write_image
from rigkit.rig import Rig
from rigkit.synthetic import example_rig

BOARD = {
    "type": "charuco",
    "squares": [7, 5],
    "square": 0.030,
    "marker": 0.022,
    "dictionary": "DICT_5X5_100",
    "legacy": False,
    "inverted": False,
}


def run(out: Path) -> int:
    out.mkdir(parents=True, exist_ok=True)
    board_file = out / "board.yaml"
    board_file.write_text(yaml.safe_dump(BOARD, sort_keys=False))
    spec = board_from_dict(BOARD)
    write_board(spec, out / "board.pdf", dpi=300)  # step 1: print this at 100% scale

    truth = example_rig(mono_size=(1280, 960), mono_dist=[-0.15, 0.03, 0, 0, 0])
    poses = random_board_poses(spec, truth["mono"], 20, seed=7, distance=(0.35, 0.7))
    images = render_rig_views(spec, truth, poses)  # step 2: your captures
    for name, folder in (("mono", "mono"), ("realsense", "rs")):
        (out / folder).mkdir(exist_ok=True)
        for i, img in enumerate(images[name]):
            write_image(out / folder / f"{i:03d}.png", img)  # same stem = same moment

    rc = rigkit(  # step 3: exactly the command you would type
        [
            "calibrate",
            "--board", str(board_file),
            "--camera", f"mono={out / 'mono'}",
            "--camera", f"realsense={out / 'rs'}",
            "--out", str(out / "rig.yaml"),
            "--report", str(out / "report.json"),
        ]
    )  # fmt: skip
    if rc:
        return rc

    rig = Rig.load(out / "rig.yaml")  # step 4: how close is it?
    for n in ("mono", "realsense"):
        a, b = truth[n], rig[n]
        print(
            f"{n}: fx {100 * (b.fx / a.fx - 1):+.3f}%, cx {b.cx - a.cx:+.2f} px, "
            f"cy {b.cy - a.cy:+.2f} px against the truth"
        )
    R0, t0 = truth.poses["realsense"]
    R1, t1 = rig.poses["realsense"]
    print(
        f"baseline {np.linalg.norm(t1) * 1000:.2f} mm (true 50.00), rotation error "
        f"{rotation_angle_deg(R1 @ R0.T):.3f} deg"
    )
    print(f"see {out / 'report.png'} for the coverage of each camera")
    return 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("rigkit-calib-example"))
    sys.exit(run(ap.parse_args().out))
