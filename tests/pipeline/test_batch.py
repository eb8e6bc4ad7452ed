"""The batch core (``rigkit.pipeline.batch``): manifest rows, resume under one configuration
hash, the executor seam (``run_chunk`` on picklable jobs) and the outputs it writes."""

from __future__ import annotations

import functools
import json
import pickle

import numpy as np
import pytest

from rigkit import synthetic as syn
from rigkit.errors import RigkitError
from rigkit.io import write_depth, write_image
from rigkit.pipeline import batch, fit_frames, stereo_frames


@functools.cache
def _scene():
    return syn.example_frame()[:4]  # rig (mono 160x120, RealSense 80x60), mono, colour, depth


def _files(d, n):
    rig, mono, color, depth = _scene()
    rig.save(d / "rig.yaml")
    for f in ("m", "c", "d"):
        (d / f).mkdir(exist_ok=True)
    for i in range(n):
        # each frame differs (a shifted depth), so a mix-up of frames shows in the bytes
        write_image(d / "m" / f"{i:03d}.png", mono)
        write_image(d / "c" / f"{i:03d}.png", color)
        write_depth(d / "d" / f"{i:03d}.png", depth + 0.01 * i)
    return d


def _rows(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def _fit(d, out, **kw):
    kw = {"rig": str(d / "rig.yaml"), "preview": out / "p", **kw}
    return fit_frames("reproject", d / "m", d / "d", out, **kw)


def test_manifest_rows_are_complete_and_name_every_output_with_its_size(tmp_path):
    d = _files(tmp_path, 3)
    run = _fit(d, d / "o", support=d / "o" / "s")
    rows = _rows(d / "o" / "manifest.jsonl")
    assert run.manifest == d / "o" / "manifest.jsonl" and not run.failed
    assert [r["frame"] for r in rows] == ["000", "001", "002"]
    for r in rows:
        assert set(r) == {"frame", "status", "reason", "inputs", "outputs", "coverage",
                          "seconds", "config"}  # fmt: skip
        assert r["status"] == "ok" and r["reason"] is None and r["config"] == rows[0]["config"]
        assert r["inputs"] == {"image": str(d / "m" / f"{r['frame']}.png"),
                               "depth": str(d / "d" / f"{r['frame']}.png")}  # fmt: skip
        assert set(r["outputs"]) == {"depth", "depth_camera", "support", "support_color", "preview"}
        for o in r["outputs"].values():
            assert (d / o["path"]).stat().st_size == o["bytes"]
        assert 0.9 < r["coverage"] <= 1 and r["seconds"] > 0
    assert list(run.written) == [d / "o" / f"00{i}.png" for i in range(3)]


def test_a_single_output_file_gets_its_manifest_beside_it(tmp_path):
    d = _files(tmp_path, 1)
    run = fit_frames("reproject", d / "m" / "000.png", d / "d" / "000.png", d / "x.npy",
                     rig=str(d / "rig.yaml"))  # fmt: skip
    assert run.manifest == d / "x.manifest.jsonl"
    (row,) = _rows(run.manifest)
    assert row["outputs"]["depth"] == {
        "path": str(d / "x.npy"),
        "bytes": (d / "x.npy").stat().st_size,
    }


def test_resume_redoes_only_failed_or_incomplete_frames_byte_identical_to_a_clean_run(tmp_path):
    d = _files(tmp_path, 5)
    clean = _fit(d, d / "clean")
    good = (d / "d" / "002.png").read_bytes()
    (d / "d" / "002.png").write_bytes(good[:100])
    run = _fit(d, d / "o", on_error="skip")
    assert run.failed == ["002"] and "cut short" in run.reasons["002"]
    assert len(run.written) == 4 and d / "o" / "002.png" not in list(run.written)
    (d / "d" / "002.png").write_bytes(good)
    (d / "o" / "p" / "004.png").write_bytes(b"cut")  # an output changed since: its size differs
    again = _fit(d, d / "o", resume=True)
    assert again.resumed == 3 and not again.failed and len(again.written) == 5
    rows = _rows(d / "o" / "manifest.jsonl")
    assert [r["frame"] for r in rows[5:]] == ["002", "004"]  # appended: only the two redone
    for sub in ("", "p"):
        for i in range(5):
            name = f"{sub}/00{i}.png".lstrip("/")
            assert (d / "o" / name).read_bytes() == (d / "clean" / name).read_bytes(), name
    assert clean.record == again.record


def test_resume_refuses_a_manifest_of_another_configuration_naming_out_and_resume(tmp_path):
    d = _files(tmp_path, 2)
    _fit(d, d / "o")
    with pytest.raises(RigkitError, match=r"another configuration.*--out.*--resume"):
        _fit(d, d / "o", resume=True, out_depth_scale=0.0001)
    # the frame list is not part of the configuration: more frames resume the same batch
    _files(tmp_path, 3)
    assert _fit(d, d / "o", resume=True).resumed == 2


def test_a_cut_last_row_is_dropped_and_the_frame_redone(tmp_path):
    d = _files(tmp_path, 3)
    _fit(d, d / "o")
    m = d / "o" / "manifest.jsonl"
    text = m.read_text()
    m.write_text(text[: len(text) - 40])  # killed while the last row was written
    again = _fit(d, d / "o", resume=True)
    assert again.resumed == 2
    assert [r["frame"] for r in _rows(m)] == ["000", "001", "002"]


def test_run_chunk_on_picklable_jobs_writes_what_the_local_run_writes(tmp_path):
    """The executor seam: config and jobs pickle, a fresh worker (built from the config, as in
    another process) writes the same bytes, and its rows carry the config's hash."""
    d = _files(tmp_path, 3)
    local = _fit(d, d / "a")
    seen = []

    def remote(config, jobs):  # a stand-in for a cluster: pickled there and back, 2 per task
        config, jobs = pickle.loads(pickle.dumps((config, list(jobs))))
        batch._WORKERS.clear()
        for k in range(0, len(jobs), 2):
            rows = pickle.loads(pickle.dumps(batch.run_chunk(config, jobs[k : k + 2])))
            seen.append((config.digest, len(batch._WORKERS)))
            yield from reversed(rows)  # rows may come back in any order

    run = _fit(d, d / "b", executor=remote)
    assert not run.failed and len(run.written) == 3 and seen[-1][1] == 1  # one worker, reused
    rows = _rows(run.manifest)
    assert [r["frame"] for r in rows] == ["001", "000", "002"]
    assert {r["config"] for r in rows} == {seen[0][0], _rows(local.manifest)[0]["config"]}
    for name in ("000.png", "001.png", "002.png", "p/001.png", "000.rig.yaml"):
        assert (d / "b" / name).read_bytes() == (d / "a" / name).read_bytes(), name


def test_stereo_frames_skips_a_corrupt_pair_and_resumes(tmp_path):
    rig = syn.example_rig(mono_size=(160, 120), rs_size=(160, 120), angle_deg=0.0)
    rig.save(tmp_path / "rig.yaml")
    scene = syn.default_scene()
    left, _ = syn.render(scene, rig["mono"])
    right, _ = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    for side, img in (("l", left), ("r", right)):
        (tmp_path / side).mkdir()
        for i in range(3):
            write_image(tmp_path / side / f"{i}.png", img)
    (tmp_path / "r" / "1.png").write_bytes(b"not a png")
    kw = dict(left_camera="mono", right_camera="realsense", preset="fast",
              out_depth=tmp_path / "z", out_disparity=tmp_path / "z")  # fmt: skip
    run = stereo_frames(
        tmp_path / "rig.yaml", tmp_path / "l", tmp_path / "r", on_error="skip", **kw
    )
    assert run.failed == ["1"] and len(run.written) == 4
    write_image(tmp_path / "r" / "1.png", right)
    again = stereo_frames(tmp_path / "rig.yaml", tmp_path / "l", tmp_path / "r", resume=True, **kw)
    assert again.resumed == 2 and not again.failed
    rows = _rows(tmp_path / "z" / "manifest.jsonl")
    assert [r["frame"] for r in rows] == ["0", "1", "2", "1"]
    assert set(rows[-1]["outputs"]) == {"disparity", "depth", "depth_camera"}
    np.testing.assert_array_equal(
        np.load(tmp_path / "z" / "1.npy"), np.load(tmp_path / "z" / "0.npy")
    )


def test_on_error_is_checked(tmp_path):
    with pytest.raises(ValueError, match="on_error"):
        batch.Batch(batch.BatchConfig("fit", {}, "x"), tmp_path / "m.jsonl", on_error="ignore")


def test_a_full_disk_stops_the_batch_even_under_skip(tmp_path, monkeypatch):
    """Every later frame would fail the same way: the batch stops with the disk's sentence
    instead of naming each frame as failed; the old outputs are left as they were."""
    import errno
    from pathlib import Path

    d = _files(tmp_path, 3)
    _fit(d, d / "o")
    before = (d / "o" / "000.png").read_bytes()
    real = Path.write_bytes

    def full(self, data):
        if ".rigkit-" in self.name:
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(RigkitError, match=r"cannot write .*000\.png: the disk is full"):
        _fit(d, d / "o", on_error="skip", out_depth_scale=0.0001)
    monkeypatch.undo()
    assert (d / "o" / "000.png").read_bytes() == before
    assert not [p for p in (d / "o").iterdir() if ".rigkit-" in p.name]


def test_fit_recording_skips_a_bad_mono_frame_and_resumes_it(tmp_path):
    """--bag goes through the same driver: a corrupt mono image is a failed row, the others are
    written through the write queue, and --resume redoes only that frame."""
    from rigkit.io.realsense_record import write_bag
    from rigkit.pipeline import fit_recording

    rig, mono, color, depth = _scene()
    frames = [{"color": color, "depth": depth + 0.01 * i, "timestamp": 1000.0 + 100 * i}
              for i in range(4)]  # fmt: skip
    bag = write_bag(tmp_path / "r.db3", frames, rig["realsense"], rig["realsense"], fps=10)
    (tmp_path / "m").mkdir()
    for i in range(4):
        write_image(tmp_path / "m" / f"{1000 + 100 * i}.png", mono)
    kw = {"rig": rig.pair(), "preview": tmp_path / "p"}
    clean = fit_recording("reproject", tmp_path / "m", bag, tmp_path / "clean", **kw)
    bad = tmp_path / "m" / "1100.png"
    bad.write_text("not an image")
    run = fit_recording("reproject", tmp_path / "m", bag, tmp_path / "o", on_error="skip", **kw)
    assert run.failed == ["1100"] and len(run.written) == 3
    rows = _rows(tmp_path / "o" / "manifest.jsonl")
    assert [r["frame"] for r in rows] == ["1000", "1100", "1200", "1300"]
    assert rows[1]["inputs"]["image"] == str(bad) and "cannot read image" in rows[1]["reason"]
    assert rows[1]["inputs"]["recording"].startswith("r.db3 frame ")
    write_image(bad, mono)
    again = fit_recording("reproject", tmp_path / "m", bag, tmp_path / "o", resume=True, **kw)
    assert again.resumed == 3 and not again.failed
    assert [r["frame"] for r in _rows(tmp_path / "o" / "manifest.jsonl")][4:] == ["1100"]
    for p in clean.written:
        assert (tmp_path / "o" / p.name).read_bytes() == p.read_bytes()


def _held_per_frame(tmp_path, monkeypatch, name) -> float:
    """Bytes a frame the batch driver holds as its last row arrives, 1,000 against 10,000
    frames named ``name(i)``, after a first run that warms up. What is held is measured then
    (the job list built up front and the rows kept were all alive then), in blocks under
    256 kB: the one big block that comes and goes is the interpreter's table of interned
    strings, which pathlib's churn resizes at times, whatever the frame count. A stub worker
    (no reading, no fitting, empty files)."""
    import tracemalloc

    from rigkit.pipeline import fit_worker

    def stub(self, job, frame=None):
        return batch.row(job, self.config.digest, "ok", None, {}, {"coverage": 1.0})

    held = {}

    def progress(rows, desc="", total=None):
        for k, r in enumerate(rows, 1):
            if k == total:
                snap = tracemalloc.take_snapshot()
                held[total] = sum(t.size for t in snap.traces if t.size < 256 * 1024)
            yield r

    monkeypatch.setattr(fit_worker.FitWorker, "process", stub)
    syn.example_rig(mono_size=(8, 6), rs_size=(8, 6)).save(tmp_path / "rig.yaml")
    for run_no, n in enumerate((1000, 1000, 10000)):  # the first run warms up: it is the
        # one that imports the stage's lazy modules and fills its caches, under the trace
        d = tmp_path / f"n{n}-{run_no}"
        for k in "md":
            (d / k).mkdir(parents=True)
            for i in range(n):
                (d / k / f"{name(i)}.png").touch()
        tracemalloc.start()
        try:
            run = fit_frames("reproject", d / "m", d / "d", d / "o", rig=tmp_path / "rig.yaml",
                             progress=progress)  # fmt: skip
        finally:
            tracemalloc.stop()
        assert len(run.written) == n and n in held
        assert len((d / "o" / "manifest.jsonl").read_text().splitlines()) == n
    return (held[10000] - held[1000]) / 9000


def test_the_drivers_memory_does_not_grow_with_the_frame_count(tmp_path, monkeypatch):
    """Issue 16: the client's memory stays flat from 1,000 to 100,000 frames. The batch holds
    its pairing compactly and builds each job when it runs it: numbered frames (the usual
    ``000123.png``) are a name template and a run of numbers (``io.compact``), a few integers
    however many frames, so 10x the frames costs next to nothing: never a FrameJob, a Path or
    a row a frame (about 1.8 kB a frame once), nor the stems' arrays (51 bytes a frame before
    the templates)."""
    per_frame = _held_per_frame(tmp_path, monkeypatch, lambda i: f"{i:06d}")
    assert per_frame < 5, f"{per_frame:.1f} bytes a frame"


def test_names_that_fit_no_template_still_cost_only_a_few_bytes_a_frame(tmp_path, monkeypatch):
    # the fallback: names with no number (hashes) are kept as one numpy array of their stems
    import hashlib

    def name(i):
        return "x" + hashlib.sha1(str(i).encode()).hexdigest()[:12]

    per_frame = _held_per_frame(tmp_path, monkeypatch, name)
    assert per_frame < 100, f"{per_frame:.1f} bytes a frame"
