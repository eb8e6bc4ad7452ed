"""`rigkit demo` on the bundled pair: every output is written and its table equals `rigkit eval`."""

import json
from pathlib import Path

import numpy as np
import pytest

from rigkit.cli import main


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "rigkit-demo"
    assert main(["demo", "--out", str(out)]) == 0
    return out


def test_demo_writes_depth_previews_cloud_and_figure(demo_dir):
    for name in ("comparison.png", "cloud_reproject.ply", "metrics.json", "gt_depth.png"):
        assert (demo_dir / name).stat().st_size > 1000, name
    for label in ("reproject", "feature-paper", "feature-robust", "stereo"):
        assert (demo_dir / f"depth_{label}.png").is_file()
        assert (demo_dir / f"preview_{label}.png").is_file()
    assert not list(demo_dir.glob(".*"))  # no temporary files left behind


def test_demo_table_matches_rigkit_eval_on_the_same_files(demo_dir, tmp_path, capsys):
    metrics = json.loads((demo_dir / "metrics.json").read_text())
    for label in metrics:
        out = tmp_path / f"{label}.json"
        code = main(
            [
                "eval",
                "--pred",
                str(demo_dir / f"depth_{label}.png"),
                "--gt",
                str(demo_dir / "gt_depth.png"),
                "--mask",
                str(demo_dir / "mask.png"),
                "--json",
                str(out),
            ]
        )
        assert code == 0
        ev = json.loads(out.read_text())["overall"]
        for key in ("coverage", "abs_rel", "rmse", "good_rate"):
            assert ev[key] == pytest.approx(metrics[label][key], abs=1e-12), (label, key)


def test_demo_methods_reach_sane_accuracy(demo_dir):
    m = json.loads((demo_dir / "metrics.json").read_text())
    assert m["reproject"]["median_rel"] < 0.01 and m["reproject"]["coverage"] > 0.75
    assert m["stereo"]["good_rate"] > 0.8
    assert m["feature-robust"]["good_rate"] > m["feature-paper"]["good_rate"]
    assert all(np.isfinite(v["seconds"]) for v in m.values())


def test_calibration_sample_calibrates_to_its_true_rig(tmp_path):
    from rigkit.calib import load_board
    from rigkit.rig import Rig

    d = tmp_path / "captures"
    assert main(["demo", "--calibration-sample", str(d)]) == 0
    assert len(list((d / "mono").glob("*.png"))) == len(list((d / "color").glob("*.png"))) == 20
    # the guide calibrates the sample with the A4 preset: it must be the board rendered
    repo_board = load_board(Path(__file__).resolve().parents[1] / "calib/boards/charuco_a4.yaml")
    assert load_board(d / "board.yaml") == repo_board
    argv = ["calibrate", "--board", str(d / "board.yaml"), "--camera", f"mono={d / 'mono'}"]
    argv += ["--camera", f"realsense={d / 'color'}", "--out", str(tmp_path / "rig.yaml")]
    assert main([*argv, "--report", str(tmp_path / "report.json")]) == 0
    # report.png explains its marks under the 360-px panels: dots, cells, the edge band
    import cv2

    from rigkit import viz

    key = cv2.imread(str(tmp_path / "report.png"))[360:]
    for colour in (viz.CORNER_USED, viz.CORNER_REJECTED, viz.EDGE_BAND, viz.cell_colour(28)):
        assert (key == colour).all(axis=2).any(), colour
    truth, rig = Rig.load(d / "truth.yaml"), Rig.load(tmp_path / "rig.yaml")
    for n in ("mono", "realsense"):
        assert abs(rig[n].fx / truth[n].fx - 1) < 0.002
    assert abs(rig.baseline("mono", "realsense") - 0.05) < 0.0005
