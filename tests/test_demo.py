"""`rigkit demo` on the bundled pair: every output is written and its table equals `rigkit eval`."""

import json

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
