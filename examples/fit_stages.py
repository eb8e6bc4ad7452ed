"""Fit depth for a folder of frames from Python, through the same stages the CLI runs.

``rigkit fit`` and ``rigkit stereo`` are argument parsing plus one call into
``rigkit.pipeline``; a script calls those functions directly and gets the same files (depth maps,
the camera beside each, one .conf.yaml record). This example lays the bundled Middlebury pair
out as a capture (the left view plays the mono camera, the right one a RealSense), then

1. ``fit_frames("reproject", ...)`` and ``fit_frames("feature", ...)`` over the folders,
2. ``stereo_frames(...)`` on the full-size pair,
3. scores every depth map against the ground truth with ``rigkit.evaluate.evaluate_files``.

Run: .venv/bin/python examples/fit_stages.py [--out rigkit-stages-example]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rigkit import io
from rigkit.compare import realsense_view
from rigkit.datasets import bundled_scene
from rigkit.evaluate import evaluate_files, format_rows
from rigkit.pipeline import fit_frames, stereo_frames
from rigkit.rig import Rig


def write_capture(out: Path) -> None:
    """The bundled pair as capture folders: mono/, color/, depth/ (mm PNGs), left/right views,
    the mono + RealSense rig, the stereo rig and the mono camera's ground truth."""
    scene = bundled_scene()
    frame = realsense_view(scene, scale=0.5, degrade=True, seed=0)
    io.write_image(out / "mono" / "000.png", frame.mono)
    io.write_image(out / "color" / "000.png", frame.rs_color)
    io.write_depth(out / "depth" / "000.png", frame.rs_depth)
    io.write_depth(out / "gt.png", frame.gt, camera=Rig({"mono": frame.rig["mono"]}))
    frame.rig.save(out / "rig.yaml")
    io.write_image(out / "left" / "000.png", scene.left)
    io.write_image(out / "right" / "000.png", scene.right)
    scene.rig.save(out / "stereo_rig.yaml")


def run(out: Path) -> int:
    write_capture(out)
    rows = []
    for method in ("reproject", "feature"):
        got = fit_frames(method, out / "mono", out / "depth", out / method,
                         color=out / "color", rig=out / "rig.yaml")  # fmt: skip
        print(f"{method}: wrote {got.written[0]}, record {got.record_path}")
        rows.append((method, got.written[0]))
    st = stereo_frames(out / "stereo_rig.yaml", out / "left", out / "right",
                       rectified=True, out_depth=out / "stereo")  # fmt: skip
    print(f"stereo: wrote {st.written[0]}, record {st.record_path}")
    rows.append(("stereo", st.written[0]))
    scored = [(m, evaluate_files([{"pred": p, "gt": out / "gt.png"}])["overall"]) for m, p in rows]
    print(format_rows(scored, first="method"))
    return 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("rigkit-stages-example"))
    sys.exit(run(ap.parse_args().out))
