"""Calibrate a mono + RealSense rig end to end, without any hardware.

1. write a printable board (what you would print),
2. render 20 "captures" of that board from a known rig (a 1280x960 mono camera with barrel
   distortion and a 640x480 RealSense colour camera 5 cm to its right) into mono/ and color/
   (``rigkit demo --calibration-sample OUT`` writes the same files),
3. run `rigkit calibrate` on those folders exactly as you would on real captures,
4. compare the rig file with the truth.

Run: .venv/bin/python examples/calibrate_rig.py [--out rigkit-calib-example]
Then look at OUT/report.png and OUT/report.json, and read docs/calibration.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rigkit.calib import board_from_dict, write_board
from rigkit.calib.extrinsics import rotation_angle_deg
from rigkit.cli import main as rigkit
from rigkit.demo import SAMPLE_BOARD, write_calibration_sample
from rigkit.rig import Rig


def run(out: Path) -> int:
    write_board(board_from_dict(SAMPLE_BOARD), out / "board.pdf", dpi=300)  # 1: print this
    write_calibration_sample(out)  # step 2: your captures, and the rig they came from
    truth = Rig.load(out / "truth.yaml")
    rc = rigkit(  # step 3: exactly the command you would type
        [
            "calibrate",
            "--board", str(out / "board.yaml"),
            "--camera", f"mono={out / 'mono'}",
            "--camera", f"realsense={out / 'color'}",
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
