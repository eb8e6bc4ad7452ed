"""rigkit.evaluate metrics on hand-computed cases, and `rigkit eval` on files."""

import json

import numpy as np
import pytest

from rigkit.cli import main
from rigkit.evaluate import bad_pixel_rate, depth_metrics
from rigkit.io import write_depth


def test_depth_metrics_on_a_hand_computed_case():
    gt = np.array([[1.0, 2.0, 4.0, np.nan, 2.0]], np.float32)
    pred = np.array([[1.02, 2.5, np.nan, 3.0, 2.0]], np.float32)
    m = depth_metrics(pred, gt)
    assert m["n"] == 4 and m["coverage"] == pytest.approx(0.75)
    assert m["abs_rel"] == pytest.approx((0.02 + 0.25 + 0) / 3, rel=1e-5)
    assert m["rmse"] == pytest.approx(np.sqrt((0.02**2 + 0.5**2) / 3), rel=1e-5)
    assert m["median_rel"] == pytest.approx(0.02, rel=1e-4)
    assert m["delta1"] == pytest.approx(2 / 3)  # 2.5/2 = 1.25 is not < 1.25
    assert m["good_rate"] == pytest.approx(2 / 4)  # the missing pixel counts as not good


def test_depth_metrics_with_mask_and_with_nothing_predicted():
    gt = np.full((2, 2), 2.0, np.float32)
    pred = np.full((2, 2), np.nan, np.float32)
    m = depth_metrics(pred, gt, mask=np.array([[1, 0], [0, 0]], bool))
    assert m["n"] == 1 and m["coverage"] == 0 and m["good_rate"] == 0 and np.isnan(m["abs_rel"])


def test_bad_pixel_rate_counts_invalid_as_bad():
    gt = np.array([10, 10, 10, 10, np.nan], np.float32)
    pred = np.array([10.5, 13, np.nan, 8.0, 1], np.float32)
    r = bad_pixel_rate(pred, gt, threshold=2.0)
    assert r["bad"] == pytest.approx(2 / 4) and r["invalid"] == pytest.approx(1 / 4)


def test_shape_mismatch_is_refused():
    with pytest.raises(ValueError, match="shape"):
        depth_metrics(np.zeros((2, 2), np.float32), np.zeros((2, 3), np.float32))


def test_eval_cli_pairs_folders_and_writes_json(tmp_path, capsys):
    (tmp_path / "pred").mkdir()
    (tmp_path / "gt").mkdir()
    gt = np.full((10, 10), 2.0, np.float32)
    for i, err in enumerate([0.0, 0.2]):
        write_depth(tmp_path / "gt" / f"f{i}.png", gt)
        write_depth(tmp_path / "pred" / f"f{i}.npy", gt + err)
    code = main(
        [
            "eval",
            "--pred",
            str(tmp_path / "pred"),
            "--gt",
            str(tmp_path / "gt"),
            "--json",
            str(tmp_path / "m.json"),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0 and "f0" in out and "f1" in out and "overall" in out
    rep = json.loads((tmp_path / "m.json").read_text())
    assert rep["frames"]["f0"]["good_rate"] == 1.0 and rep["frames"]["f1"]["good_rate"] == 0.0
    assert rep["overall"]["good_rate"] == pytest.approx(0.5)
    assert rep["overall"]["abs_rel"] == pytest.approx(0.05, rel=1e-4)


def test_eval_cli_refuses_mismatched_sizes(tmp_path, capsys):
    write_depth(tmp_path / "a.npy", np.ones((4, 4), np.float32))
    write_depth(tmp_path / "b.npy", np.ones((4, 5), np.float32))
    code = main(["eval", "--pred", str(tmp_path / "a.npy"), "--gt", str(tmp_path / "b.npy")])
    assert code == 2 and "ground truth" in capsys.readouterr().err
