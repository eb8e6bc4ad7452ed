"""Issue 14, cases 1, 2 and 9: outputs that collide with each other or with an input, outputs
that cannot be written, and a disk that fills up. Each is refused in one sentence naming the
flag and the path, before the work where it can be known before, and leaves the old files as
they were, with no temporary file behind."""

from __future__ import annotations

import errno
import os
import pathlib

import pytest

from rigkit._atomic import TEMP_MARK


def _no_fit(monkeypatch):
    """Make any fit fail loudly: a refusal 'before the work' must never reach it."""

    def boom(*_a, **_k):
        raise AssertionError("the fit ran although the outputs were refused")

    monkeypatch.setattr("rigkit.pipeline.fit_worker.FitWorker._prepare", boom)


def test_case1_out_and_preview_one_file(frames, rigkit, snapshot, monkeypatch):
    f = frames(1)
    before = snapshot(f.root)
    _no_fit(monkeypatch)
    same = f.root / "same.png"
    r = rigkit(*f.fit(out=same, preview=same))
    assert r.rc == 2
    assert r.sentence() == (
        f"rigkit fit: error: --out and --preview would both write {same}; give each output "
        "its own file or folder"
    )
    assert snapshot(f.root) == before


def test_case1_two_output_folders_that_are_one_folder(frames, rigkit, snapshot):
    f = frames(2)
    before = snapshot(f.root)
    r = rigkit(*f.fit(out=f.root / "o", out_support=f.root / "o" / ".." / "o"))
    assert r.rc == 2 and "--out and --out-support would both write" in r.sentence()
    assert str(f.root / "o") in r.sentence()
    assert snapshot(f.root) == before and not (f.root / "o").exists()


@pytest.mark.parametrize("flag", ["out", "preview", "out_support"])
def test_case2_an_output_that_is_an_input_is_refused_and_the_input_kept(
    frames, rigkit, snapshot, flag
):
    f = frames(1)
    before = snapshot(f.root)
    target = f.depth / "000.png"
    outs = {"out": f.root / "o.png", flag: target}
    r = rigkit(*f.fit(**outs))
    assert r.rc == 2
    want = f"--{flag.replace('_', '-')} would write {target}, which is the input given by --depth"
    assert want in r.sentence()
    assert snapshot(f.root) == before


def test_case2_stereo_out_equal_to_its_left_image(frames, rigkit, snapshot):
    f = frames(1)
    before = snapshot(f.root)
    left = f.mono / "000.png"
    r = rigkit("stereo", "--rig", f.rig, "--left-camera", "mono", "--right-camera", "realsense",
               "--left", left, "--right", f.color / "000.png", "--out-depth", left)  # fmt: skip
    assert r.rc == 2 and f"--out-depth would write {left}, which is the input given by --left" in (
        r.sentence()
    )
    assert snapshot(f.root) == before


def test_case9_a_preview_without_a_writer_is_refused_before_the_work(
    frames, rigkit, snapshot, monkeypatch
):
    f = frames(1)
    before = snapshot(f.root)
    _no_fit(monkeypatch)
    r = rigkit(*f.fit(out=f.root / "o.png", preview=f.root / "p.txt"))
    assert r.rc == 2 and "internal error" not in r.err
    assert r.sentence().endswith(
        f"--preview {f.root / 'p.txt'}: no image format has the extension '.txt'; use .png"
    )
    assert snapshot(f.root) == before


def test_case9_an_output_folder_under_a_file_is_refused_before_the_work(
    frames, rigkit, snapshot, monkeypatch
):
    f = frames(1)
    (f.root / "afile").write_text("x")
    before = snapshot(f.root)
    _no_fit(monkeypatch)
    r = rigkit(*f.fit(out=f.root / "afile" / "o.png"))
    assert r.rc == 2
    assert f"--out: {f.root / 'afile'} is a file, so the folder" in r.sentence()
    assert snapshot(f.root) == before


def test_case9_an_unwritable_out_folder_is_refused_before_the_work(
    frames, rigkit, snapshot, monkeypatch
):
    f = frames(1)
    locked = f.root / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if os.geteuid() == 0:  # root may write anywhere: deny as the kernel would a user
        real = os.access
        monkeypatch.setattr(
            "rigkit.pipeline.outputs.os.access",
            lambda p, mode: False if pathlib.Path(p) == locked else real(p, mode),
        )
    before = snapshot(f.root)
    _no_fit(monkeypatch)
    try:
        r = rigkit(*f.fit(out=locked / "o.png"))
    finally:
        locked.chmod(0o700)
    assert r.rc == 2
    assert r.sentence().endswith(f"--out: cannot write into {locked} (permission denied)")
    assert snapshot(f.root) == before


def _fail_writes(monkeypatch, prefix: str):
    """A disk that fills up while rigkit writes a temporary file whose name starts ``prefix``."""
    real = pathlib.Path.write_bytes

    def write_bytes(self, data):
        if self.name.startswith(prefix) and TEMP_MARK in self.name:
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, data)

    monkeypatch.setattr("pathlib.Path.write_bytes", write_bytes)


def test_case9_a_full_disk_is_reported_as_such_and_the_old_output_kept(
    frames, rigkit, snapshot, monkeypatch, unchanged_but_manifest
):
    f = frames(1)
    out = f.root / "o.png"
    out.write_bytes(b"the old depth")
    before = snapshot(f.root)
    _fail_writes(monkeypatch, ".o")
    r = rigkit(*f.fit(out=out))
    assert r.rc == 2 and "unsupported extension" not in r.err
    assert r.sentence() == f"rigkit fit: error: --out: cannot write {out}: the disk is full"
    assert TEMP_MARK not in r.err
    unchanged_but_manifest(f.root, before)


def test_case9_when_the_second_output_fails_the_first_keeps_its_old_file(
    frames, rigkit, snapshot, monkeypatch, unchanged_but_manifest
):
    f = frames(1)
    out, preview = f.root / "o.png", f.root / "p.png"
    out.write_bytes(b"the old depth")
    preview.write_bytes(b"the old preview")
    before = snapshot(f.root)
    _fail_writes(monkeypatch, ".p")
    r = rigkit(*f.fit(out=out, preview=preview))
    assert r.rc == 2 and r.sentence().endswith(
        f"--preview: cannot write {preview}: the disk is full"
    )
    unchanged_but_manifest(f.root, before)


def test_calibrate_and_selfcal_outputs_are_checked_before_the_work(
    frames, rigkit, snapshot, monkeypatch
):
    """Their --out / --report were found unwritable only after the calibration had run."""

    def boom(*_a, **_k):
        raise AssertionError("the calibration ran although its output was refused")

    monkeypatch.setattr("rigkit.calib.pipeline.calibrate_sources", boom)
    monkeypatch.setattr("rigkit.calib.selfcal.self_calibrate", boom)
    f = frames(1)
    (f.root / "afile").write_text("x")
    before = snapshot(f.root)
    board = pathlib.Path(__file__).resolve().parents[2] / "calib" / "boards" / "charuco_a4.yaml"
    r = rigkit("calibrate", "--board", board, "--camera", f"mono={f.mono}",
               "--out", f.root / "afile" / "rig.yaml")  # fmt: skip
    assert r.rc == 2 and f"--out: {f.root / 'afile'} is a file, so the folder" in r.sentence()
    r = rigkit("calibrate", "--board", board, "--camera", f"mono={f.mono}",
               "--out", f.root / "r.yaml", "--report", f.root / "r.yaml")  # fmt: skip
    assert r.rc == 2 and "--out and --report would both write" in r.sentence()
    r = rigkit("selfcal", "--image", f.mono, "--color", f.color, "--depth", f.depth,
               "--rig", f.rig, "--out", f.rig)  # fmt: skip
    assert r.rc == 2
    assert f"--out would write {f.rig}, which is the input given by --rig" in r.sentence()
    assert snapshot(f.root) == before
