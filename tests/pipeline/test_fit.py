"""The fit stages called from Python: the same files as the CLI, one record, the two units of
depth PNGs (--depth-scale read, --out-depth-scale written), and recordings through an aligner."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import yaml

from rigkit import cli
from rigkit import synthetic as syn
from rigkit.errors import RigkitError
from rigkit.io import read_depth, write_depth, write_image
from rigkit.pipeline import fit_frames, fit_recording, to_plain, write_record


@functools.cache
def _scene():
    """A small rig (mono 160x120, RealSense 80x60), the RealSense frame and the mono truth."""
    rig = syn.example_rig(mono_size=(160, 120), rs_size=(80, 60))
    scene = syn.default_scene()
    mono, truth = syn.render(scene, rig["mono"])
    R, t = rig.poses["realsense"]
    color, depth = syn.render(scene, rig["realsense"], R, t)
    return rig, mono, color, depth, truth


def _files(tmp_path, n=1, scale=0.001):
    rig, mono, color, depth, _ = _scene()
    rig.save(tmp_path / "rig.yaml")
    for folder in ("m", "c", "d"):
        (tmp_path / folder).mkdir(exist_ok=True)
    for i in range(n):
        write_image(tmp_path / "m" / f"{i:03d}.png", mono)
        write_image(tmp_path / "c" / f"{i:03d}.png", color)
        write_depth(tmp_path / "d" / f"{i:03d}.png", depth, scale)
    return tmp_path


def test_fit_frames_writes_what_the_cli_writes_byte_for_byte(tmp_path):
    d = _files(tmp_path, n=2)
    argv = ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image", str(d / "m")]
    argv += ["--depth", str(d / "d"), "--out", str(d / "cli"), "--preview", str(d / "cli_p")]
    assert cli.main(argv) == 0
    run = fit_frames(
        "reproject", d / "m", d / "d", d / "lib", rig=str(d / "rig.yaml"), preview=d / "lib_p"
    )
    assert [p.name for p in run.written] == ["000.png", "001.png"]
    for name in ("000.png", "001.png", "000.rig.yaml", "rigkit-fit.conf.yaml"):
        assert (d / "lib" / name).read_bytes() == (d / "cli" / name).read_bytes(), name
    assert (d / "lib_p" / "001.png").read_bytes() == (d / "cli_p" / "001.png").read_bytes()
    assert run.record_path == d / "lib" / "rigkit-fit.conf.yaml"
    rec = yaml.safe_load(run.record_path.read_text())
    assert rec["method"] == "reproject" and rec["frames"] == 2 and rec["conf"] == run.record["conf"]


def test_depth_scale_is_the_input_and_out_depth_scale_the_output_and_the_record_says_both(
    tmp_path,
):
    """Depth PNGs in 0.1 mm units read with --depth-scale 0.0001; the output is written in the
    --out-depth-scale units (default mm) and the record names both, matching the file."""
    d = _files(tmp_path, scale=0.0001)
    *_, truth = _scene()
    base = ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml")]
    base += ["--image", str(d / "m" / "000.png"), "--depth", str(d / "d" / "000.png")]
    base += ["--depth-scale", "0.0001"]
    assert cli.main([*base, "--out", str(d / "mm.png")]) == 0
    rec = yaml.safe_load((d / "mm.conf.yaml").read_text())
    assert rec["depth_scale"] == 0.0001 and rec["out_depth_scale"] == 0.001
    mm = read_depth(d / "mm.png", scale=rec["out_depth_scale"])
    ok = np.isfinite(mm) & np.isfinite(truth)
    assert ok.mean() > 0.8 and np.median(np.abs(mm[ok] - truth[ok])) < 0.001
    assert cli.main([*base, "--out", str(d / "tenth.png"), "--out-depth-scale", "0.0001"]) == 0
    rec = yaml.safe_load((d / "tenth.conf.yaml").read_text())
    assert rec["out_depth_scale"] == 0.0001
    tenth = read_depth(d / "tenth.png", scale=rec["out_depth_scale"])
    np.testing.assert_allclose(tenth[ok], mm[ok], atol=0.00051)  # 0.1 mm and 1 mm rounding
    raw = read_depth(d / "tenth.png", scale=0.001)  # read as mm it is 10x too far: not mm
    assert np.nanmedian(raw[ok] / tenth[ok]) == pytest.approx(10.0, rel=1e-3)


def test_a_record_is_plain_yaml_whatever_numpy_it_holds(tmp_path):
    rec = {"a": np.float32(0.5), "b": [np.int64(3), (np.arange(2),)], "c": {"d": np.bool_(1)}}
    assert to_plain(rec) == {"a": 0.5, "b": [3, [[0, 1]]], "c": {"d": True}}
    path = write_record(tmp_path / "r.conf.yaml", rec)
    assert yaml.safe_load(path.read_text()) == to_plain(rec)
    assert list(tmp_path.iterdir()) == [path]  # written atomically: no temporary left


def test_fit_frames_refuses_a_method_without_what_it_needs_before_writing(tmp_path):
    d = _files(tmp_path)
    with pytest.raises(RigkitError, match="needs --rig"):
        fit_frames("reproject", d / "m", d / "d", d / "o.png")
    with pytest.raises(RigkitError, match="needs --color"):
        fit_frames("feature", d / "m", d / "d", d / "o.png")
    with pytest.raises(RigkitError, match="unknown method"):
        fit_frames("magic", d / "m", d / "d", d / "o.png")
    assert not (d / "o.png").exists()


def test_fit_recording_from_python_fits_every_mono_frame_and_records_the_pairing(tmp_path):
    from rigkit.io.realsense_record import write_bag

    rig, mono, color, depth, truth = _scene()
    frames = [{"color": color, "depth": depth, "timestamp": 1000.0 + 100 * i} for i in range(2)]
    bag = write_bag(tmp_path / "r.db3", frames, rig["realsense"], rig["realsense"], fps=10)
    (tmp_path / "m").mkdir()
    for i in range(2):
        write_image(tmp_path / "m" / f"{1000 + 100 * i + 3}.png", mono)  # 3 ms off each
    run = fit_recording("reproject", tmp_path / "m", bag, tmp_path / "o", rig=rig.pair())
    assert len(run.written) == 2 and run.inputs == 2
    assert run.record["pairing_skew_ms"]["max"] == pytest.approx(3.0, abs=0.01)
    got = read_depth(run.written[0])
    ok = np.isfinite(got) & np.isfinite(truth)
    assert ok.mean() > 0.8 and np.median(np.abs(got[ok] - truth[ok])) < 0.002


def test_a_recording_refuses_rigkit_alignment_without_an_aligner(tmp_path):
    from rigkit.io.realsense import Recording
    from rigkit.io.realsense_record import write_bag

    rig, _, color, depth, _ = _scene()
    bag = write_bag(tmp_path / "r.db3", [{"color": color, "depth": depth}], rig["realsense"])
    with Recording(bag) as rec, pytest.raises(RigkitError, match="needs an aligner"):
        next(rec.frames(align="rigkit"))


def test_a_missing_depth_file_refuses_the_batch_unless_skip_missing_names_it(tmp_path, capsys):
    """'wrote 9 depth map(s)' with no word about the tenth was the old behaviour."""
    d = _files(tmp_path, n=3)
    (d / "d" / "001.png").unlink()
    argv = ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image", str(d / "m")]
    argv += ["--depth", str(d / "d"), "--out", str(d / "o")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "--depth has no file for 1 frame(s) that the other inputs have (001)" in err
    assert not (d / "o").exists()
    assert cli.main([*argv, "--skip-missing"]) == 0
    out = capsys.readouterr()
    assert "skipped 1 frame(s) that --depth lacks: 001" in out.err
    assert sorted(p.name for p in (d / "o").glob("*.png")) == ["000.png", "002.png"]
    rec = yaml.safe_load((d / "o" / "rigkit-fit.conf.yaml").read_text())
    assert rec["frames"] == 2 and rec["skipped"] == {"depth": ["001"]}
    run = fit_frames(
        "reproject", d / "m", d / "d", d / "lib", rig=d / "rig.yaml", skip_missing=True
    )
    assert run.skipped == {"depth": ["001"]} and len(run.written) == 2


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--out", "{d}/same.png", "--preview", "{d}/same.png"], "--out and --preview would both"),
        (["--out", "{d}/d/000.png"], "which is the input given by --depth"),
        (["--out", "{d}/o.png", "--out-support", "{d}/m/000.png"], "input given by --image"),
        (["--out", "{d}/o.png", "--preview", "{d}/p.txt"], "no image format has the extension"),
        (["--out", "{d}/o.jpg"], "must end in .png or .npy or .pfm"),
    ],
)
def test_outputs_that_collide_are_refused_before_any_work(tmp_path, capsys, extra, message):
    """--out same.png --preview same.png once wrote the depth, then the preview over it, exit 0."""
    d = _files(tmp_path, n=1)
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    argv = ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image", str(d / "m")]
    argv += ["--depth", str(d / "d")] + [a.format(d=d) for a in extra]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before


def test_two_output_folders_that_are_one_folder_are_refused(tmp_path, capsys):
    d = _files(tmp_path, n=2)
    argv = ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image", str(d / "m")]
    argv += ["--depth", str(d / "d"), "--out", str(d / "o"), "--preview", str(d / "o" / ".." / "o")]
    assert cli.main(argv) == 2
    assert "--out and --preview would both write" in capsys.readouterr().err
    assert not (d / "o").exists()


def test_max_pixels_refuses_a_large_image_before_decoding_it(tmp_path, capsys):
    d = _files(tmp_path, n=1)
    argv = ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image", str(d / "m")]
    argv += ["--depth", str(d / "d"), "--out", str(d / "o.png")]
    assert cli.main([*argv, "--max-pixels", "0.01"]) == 2  # the mono image is 160x120
    err = capsys.readouterr().err
    assert "000.png is 160x120 (0 MP), over the limit of 0.01 MP; raise --max-pixels" in err
    assert not (d / "o.png").exists()
    assert cli.main([*argv, "--max-pixels", "0"]) == 0 and (d / "o.png").exists()
