"""`rigkit demo`: every method on the bundled Middlebury 2014 Motorcycle pair, with pictures.

The left view is the mono camera (741 x 497). The right view plays a RealSense mounted 193 mm
to its right: colour downsampled to half size and depth from its ground truth through the
RealSense-like degradation. Each method fits depth for the mono camera; stereo matches the
full-size pair. Everything is scored against the left view's ground truth on every pixel that
has one (occluded pixels included), from the files written, exactly as `rigkit eval` scores them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import io, viz
from .compare import METHODS, realsense_view, run_fitters, stereo_depth
from .datasets import bundled_scene
from .evaluate import evaluate_files, format_rows
from .rig import Rig


def run_demo(out: Path, degrade: bool = True, log=print) -> dict:
    """Write the demo's files to ``out`` and return {method: metrics (with "seconds")}."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scene = bundled_scene()
    frame = realsense_view(scene, scale=0.5, degrade=degrade, seed=0)
    log(
        f"scene: {scene.name}, mono {frame.mono.shape[1]}x{frame.mono.shape[0]}, RealSense "
        f"{frame.rs_color.shape[1]}x{frame.rs_color.shape[0]}, baseline "
        f"{frame.rig.baseline('mono', 'realsense') * 1000:.0f} mm"
    )

    results = run_fitters(frame, METHODS)
    depth, secs = stereo_depth(scene)
    results["stereo"] = {"depth": depth, "seconds": secs}

    frame.rig.save(out / "rig.yaml")  # so the guide's `rigkit fit` examples run on these files
    io.write_image(out / "mono.png", frame.mono)
    io.write_image(out / "realsense_color.png", frame.rs_color)
    # every depth map records the camera it lies on (docs/formats.md), which rigkit eval checks
    mono_cam = Rig({"mono": frame.rig["mono"]})
    io.write_depth(
        out / "realsense_depth.png",
        frame.rs_depth,
        camera=Rig({"realsense": frame.rig["realsense"]}),
    )
    io.write_depth(out / "gt_depth.png", frame.gt, camera=mono_cam)
    io.write_image(out / "mask.png", frame.mask.astype(np.uint8) * 255)
    known = frame.gt[np.isfinite(frame.gt)]
    near, far = float(np.percentile(known, 1)), float(np.percentile(known, 99))

    def depth_key(w):  # every depth picture of the demo shares this one scale
        return viz.depth_colorbar(near, far, w)

    metrics, depth_tiles, error_tiles = {}, [], []
    gt_written = io.read_depth(out / "gt_depth.png")  # the mm-rounded truth that eval scores
    for label, r in results.items():
        path = io.write_depth(out / f"depth_{label}.png", r["depth"], camera=mono_cam)
        pic = viz.with_key(viz.colorize_depth(r["depth"], near, far), [depth_key])
        io.write_image(out / f"preview_{label}.png", pic)
        rep = evaluate_files([{"pred": path, "gt": out / "gt_depth.png", "mask": out / "mask.png"}])
        metrics[label] = dict(rep["overall"], seconds=r["seconds"])
        read_back = io.read_depth(path)  # the file as written (mm), which eval also reads
        depth_tiles.append((label, viz.colorize_depth(read_back, near, far)))
        error_tiles.append((f"{label} error", viz.error_map(read_back, gt_written)))

    from .io.cloud import write_ply

    best = results["reproject"]["depth"]
    v, u = np.nonzero(np.isfinite(best))
    pts = frame.rig["mono"].backproject(np.column_stack([u, v]), best[v, u])
    write_ply(out / "cloud_reproject.ply", pts, frame.mono[v, u])

    inputs = [
        ("mono image (left view)", frame.mono),
        ("RealSense colour (right, 1/2)", frame.rs_color),
        ("RealSense depth", viz.colorize_depth(frame.rs_depth, near, far)),
        ("ground truth", viz.colorize_depth(frame.gt, near, far)),
    ]
    grid = viz.figure_grid([inputs, depth_tiles, error_tiles])
    io.write_image(out / "comparison.png", viz.with_key(grid, [depth_key, viz.error_colorbar]))
    io.atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    return metrics


def format_metrics(metrics: dict) -> str:
    """The demo's table: one row per method, with its run time."""
    return format_rows(list(metrics.items()), first="method", seconds=True)


# The sample board is calib/boards/charuco_a4.yaml, so the guide's commands use that preset.
SAMPLE_BOARD = {
    "type": "charuco",
    "squares": [7, 5],
    "square": 0.030,
    "marker": 0.022,
    "dictionary": "DICT_5X5_100",
    "legacy": False,
    "inverted": False,
}


def write_calibration_sample(out: Path, views: int = 20, seed: int = 7) -> Path:
    """A calibration capture to try ``rigkit calibrate`` on, with no camera: ``views`` rendered
    ChArUco views of a known rig, laid out as ``rigkit capture`` lays out its folders.

    Writes ``out/mono/NNN.png`` (1280 x 960, barrel distortion), ``out/color/NNN.png`` (the
    RealSense colour camera, 640 x 480, 50 mm to the right, turned 2 degrees), the same stem for
    the same moment; ``out/board.yaml`` (the A4 preset's board) and ``out/truth.yaml``, the rig
    the views were rendered from, to compare a calibration with. Returns ``out``.
    """
    import yaml

    from .calib import board_from_dict
    from .calib.views import random_board_poses, render_rig_views
    from .synthetic import example_rig

    if views < 4:
        raise ValueError(f"views must be at least 4 (calibrate needs 4 per camera), got {views}")
    out = Path(out)
    spec = board_from_dict(SAMPLE_BOARD)
    truth = example_rig(mono_size=(1280, 960), mono_dist=[-0.15, 0.03, 0, 0, 0])
    poses = random_board_poses(spec, truth["mono"], views, seed=seed, distance=(0.35, 0.7))
    images = render_rig_views(spec, truth, poses)
    for name, folder in (("mono", "mono"), ("realsense", "color")):
        for i, img in enumerate(images[name]):
            io.write_image(out / folder / f"{i:03d}.png", img)  # same stem = same moment
    io.atomic_write_text(out / "board.yaml", yaml.safe_dump(SAMPLE_BOARD, sort_keys=False))
    truth.save(out / "truth.yaml")
    return out
