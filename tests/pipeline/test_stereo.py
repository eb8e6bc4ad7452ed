"""``stereo_frames`` from Python writes what ``rigkit stereo`` writes; its depth PNGs are in
--out-depth-scale units, and --depth-scale (the scale of depth read) is refused by stereo."""

from __future__ import annotations

import functools

import numpy as np
import yaml

from rigkit import cli
from rigkit.datasets import bundled_scene
from rigkit.evaluate import depth_metrics
from rigkit.io import read_depth, write_image
from rigkit.pipeline import stereo_frames


@functools.cache
def _scene():
    return bundled_scene()  # Middlebury 2014 motorcycle, rectified, with ground truth


def _files(tmp_path):
    s = _scene()
    s.rig.save(tmp_path / "rig.yaml")
    write_image(tmp_path / "l.png", s.left)
    write_image(tmp_path / "r.png", s.right)
    return ["stereo", "--rig", str(tmp_path / "rig.yaml"), "--left", str(tmp_path / "l.png"),
            "--right", str(tmp_path / "r.png"), "--rectified", "--preset", "fast"]  # fmt: skip


def test_stereo_frames_writes_what_the_cli_writes_and_depth_follows_out_depth_scale(tmp_path):
    argv = _files(tmp_path)
    assert cli.main([*argv, "--out-depth", str(tmp_path / "cli.png")]) == 0
    run = stereo_frames(
        str(tmp_path / "rig.yaml"),
        tmp_path / "l.png",
        tmp_path / "r.png",
        rectified=True,
        preset="fast",
        out_depth=tmp_path / "lib.png",
    )
    assert run.written == [tmp_path / "lib.png"] and run.pairs == 1
    assert (tmp_path / "lib.png").read_bytes() == (tmp_path / "cli.png").read_bytes()
    for suffix in (".rig.yaml", ".conf.yaml"):
        a, b = (tmp_path / f"{n}{suffix}" for n in ("lib", "cli"))
        assert a.read_text() == b.read_text()
    rec = yaml.safe_load(run.record_path.read_text())
    assert rec["out_depth_scale"] == 0.001 and "depth_scale" not in rec
    mm = read_depth(tmp_path / "lib.png")
    s = _scene()
    assert depth_metrics(mm, s.depth_left, s.nocc_left)["median_rel"] < 0.02
    # the same depth in units of 0.1 mm: a different file, the same metres once read back
    assert (
        cli.main([*argv, "--out-depth", str(tmp_path / "t.png"), "--out-depth-scale", "1e-4"]) == 0
    )
    assert yaml.safe_load((tmp_path / "t.conf.yaml").read_text())["out_depth_scale"] == 1e-4
    tenth = read_depth(tmp_path / "t.png", scale=1e-4)
    ok = np.isfinite(mm) & np.isfinite(tenth)
    assert ok.mean() > 0.5 and np.abs(tenth[ok] - mm[ok]).max() <= 0.00051


def test_stereo_refuses_depth_scale_which_is_the_scale_of_depth_read(tmp_path, capsys):
    argv = _files(tmp_path)
    out = tmp_path / "z.png"
    assert cli.main([*argv, "--out-depth", str(out), "--depth-scale", "0.0001"]) == 2
    err = capsys.readouterr().err
    assert "--out-depth-scale" in err and "Traceback" not in err
    assert not out.exists()
