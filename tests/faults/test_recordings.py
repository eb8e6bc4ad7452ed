"""Issue 14, case 11: a damaged recording is reported as damaged, never blamed on timestamps,
and ``rigkit realsense-info`` does not exit 0 on it. Three kinds of damage: the rosbag2 .db3's
SQLite structure (found before playing, ``io.bag_check``), frame data inside a whole structure
(found by the playback: the frames do not decode, so it plays fewer than the file holds), and a
ROS1 .bag or an .mcap that the readers cannot open."""

from __future__ import annotations

import functools
import json
import re
import shutil
import sqlite3

import numpy as np
import pytest

from rigkit.io import write_image


@functools.cache
def _clean_bag(folder):
    """A 10-frame librealsense .db3 of the small rig (frames 100 ms apart) and the mono folder
    whose images are named by their time (3 ms off each frame)."""
    from rigkit import synthetic as syn
    from rigkit.io.realsense_record import write_bag

    rig = syn.example_rig(mono_size=(160, 120), rs_size=(80, 60))
    scene = syn.default_scene()
    mono, _ = syn.render(scene, rig["mono"])
    R, t = rig.poses["realsense"]
    color, depth = syn.render(scene, rig["realsense"], R, t)
    frames = [{"color": color, "depth": depth, "timestamp": 1000.0 + 100 * i} for i in range(10)]
    bag = write_bag(folder / "clean.db3", frames, rig["realsense"], rig["realsense"], fps=10)
    rig.pair().save(folder / "rig.yaml")
    (folder / "m").mkdir()
    for i in range(10):
        write_image(folder / "m" / f"{1000 + 100 * i + 3}.png", mono)
    return bag


@pytest.fixture
def recording(tmp_path_factory, tmp_path):
    """(copy of the clean recording in tmp_path, rig file, mono folder)."""
    src = _clean_bag(tmp_path_factory.getbasetemp() / "faults_bag_src")
    bag = tmp_path / "rec.db3"
    shutil.copy(src, bag)
    return bag, src.parent / "rig.yaml", src.parent / "m"


def _damage_colour_frames(bag, which=range(10)):
    """Flip bytes inside the data of colour frames ``which`` (0-9), leaving SQLite's structure
    whole: what most of 200 random flipped bytes do to a recording of real size."""
    con = sqlite3.connect(bag)
    rows = con.execute(
        "SELECT m.id, m.data FROM messages m JOIN topics t ON t.id = m.topic_id "
        "WHERE t.name LIKE '%Color_0/image/data%'"
    ).fetchall()
    assert len(rows) == 10
    for k, (mid, data) in enumerate(sorted(rows)):
        if k not in which:
            continue
        b = bytearray(data)
        for off in range(len(b) // 3, len(b) // 3 + 64):
            b[off] ^= 0xFF
        con.execute("UPDATE messages SET data = ? WHERE id = ?", (bytes(b), mid))
    con.commit()
    con.close()


def _fit_bag(rig, mono, bag, out):
    return ["fit", "--method", "reproject", "--rig", rig, "--image", mono, "--bag", bag,
            "--out", out]  # fmt: skip


def test_case11_frame_data_damage_is_called_damage_not_a_timestamp_problem(
    recording, rigkit, snapshot
):
    bag, rig, mono = recording
    _damage_colour_frames(bag)
    before = snapshot(bag.parent)
    r = rigkit(*_fit_bag(rig, mono, bag, bag.parent / "o"))
    assert r.rc == 2
    # librealsense drops the colour frames that do not decompress (and, here, stops playing)
    assert re.search(
        re.escape(f"--bag {bag} played 0 of its 10 colour frames and ") + r"\d+ of its 10 depth "
        r"frames, so no mono frame could be paired: the recording may be damaged",
        r.sentence(),
    ), r.sentence()
    assert "within 50" not in r.err
    assert snapshot(bag.parent) == before


def test_case11_realsense_info_refuses_a_damaged_recording(recording, rigkit, snapshot):
    bag, _, _ = recording
    _damage_colour_frames(bag)
    before = snapshot(bag.parent)
    out = bag.parent / "d435.yaml"
    r = rigkit("realsense-info", "--bag", bag, "--out", out)
    assert r.rc == 2
    assert f"--bag {bag} played 0 of its 10 colour frames" in r.sentence()
    assert f"the recording is damaged, so its calibration is not trusted either; {out} was not" in (
        r.sentence()
    )
    assert snapshot(bag.parent) == before
    # --no-verify skips the playback (for long recordings): the headers alone give the rig
    r = rigkit("realsense-info", "--bag", bag, "--out", out, "--no-verify")
    assert r.rc == 0, r.err
    assert out.exists()


def test_case11_the_clean_recording_still_fits_and_describes(recording, rigkit):
    bag, rig, mono = recording
    r = rigkit(*_fit_bag(rig, mono, bag, bag.parent / "o"))
    assert r.rc == 0 and "wrote 10 depth map(s)" in r.out
    r = rigkit("realsense-info", "--bag", bag, "--out", bag.parent / "d435.yaml")
    assert r.rc == 0 and (bag.parent / "d435.yaml").is_file()


def test_case11_damaged_sqlite_structure_is_corrupt_before_playing(recording, rigkit, snapshot):
    bag, rig, mono = recording
    data = bytearray(bag.read_bytes())
    page = 4096
    for off in (2 * page, 3 * page):  # b-tree page headers
        data[off : off + 12] = b"\xff" * 12
    bag.write_bytes(bytes(data))
    before = snapshot(bag.parent)
    for argv in (
        _fit_bag(rig, mono, bag, bag.parent / "o"),
        ["realsense-info", "--bag", bag, "--out", bag.parent / "r.yaml"],
    ):
        r = rigkit(*argv)
        assert r.rc == 2 and f"--bag: recording {bag} is corrupt" in r.sentence()
    assert snapshot(bag.parent) == before


def test_case11_a_damaged_ros1_bag_is_refused_without_librealsense_lines(
    data_root, tmp_path, rigkit
):
    src = data_root / "realsense" / "single_depth_color_640x480.bag"
    raw = bytearray(src.read_bytes())
    rng = np.random.default_rng(2)  # this seed makes librealsense print its own lines too
    for off in rng.integers(0, len(raw), 200):
        raw[off] ^= 0xFF
    bag = tmp_path / "bad.bag"
    bag.write_bytes(bytes(raw))
    r = rigkit("realsense-info", "--bag", bag, "--out", tmp_path / "r.yaml")
    assert r.rc == 2
    assert f"pyrealsense2 cannot open recording {bag}, which may be damaged" in r.sentence()
    assert not (tmp_path / "r.yaml").exists()


def test_case11_an_mcap_that_rosbags_cannot_read_is_called_damaged(tmp_path, rigkit):
    bag = tmp_path / "rec.mcap"
    bag.write_bytes(b"\x89MCAP0\r\n" + bytes(200))
    r = rigkit("realsense-info", "--bag", bag, "--out", tmp_path / "r.yaml")
    assert r.rc == 2 and f"recording {bag} cannot be read, it may be damaged" in r.sentence()
    assert not (tmp_path / "r.yaml").exists()


def test_a_cut_mono_image_fails_its_frame_under_on_error_skip(recording, rigkit):
    """fit --bag reads the mono images ahead, in threads: a bad one is still its frame's
    failure (named, in the manifest, exit 3), not the end of the batch."""
    bag, rig, mono_src = recording
    mono = bag.parent / "m"
    shutil.copytree(mono_src, mono)
    bad = sorted(mono.glob("*.png"))[4]
    bad.write_bytes(bad.read_bytes()[:200])
    out = bag.parent / "o"
    r = rigkit(*_fit_bag(rig, mono, bag, out), "--on-error", "skip")
    assert r.rc == 3, r.err
    assert f"1 frame(s) failed and were skipped: {bad.stem}" in r.err
    rows = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    failed = [row for row in rows if row["status"] == "failed"]
    assert [row["frame"] for row in failed] == [bad.stem]
    assert failed[0]["reason"].startswith(f"--image: image {bad} is cut short")
    assert len(list(out.glob("*.png"))) == 9 and not (out / f"{bad.stem}.png").exists()


def test_case11_frames_lost_to_damage_fail_their_mono_frames(recording, rigkit):
    """Colour frame 5 does not decompress, and librealsense stops the playback there: frames
    0-4 are fitted, and the five mono frames left without a recorded frame are failures
    (exit 3 with --on-error skip, exit 2 by default), never a quiet exit 0."""
    bag, rig, mono = recording
    _damage_colour_frames(bag, which=(5,))
    out = bag.parent / "o"
    r = rigkit(*_fit_bag(rig, mono, bag, out), "--on-error", "skip")
    assert r.rc == 3, r.err
    stems = [f"{1000 + 100 * i + 3}" for i in range(10)]
    assert f"5 frame(s) failed and were skipped: {', '.join(stems[5:])}" in r.err
    assert sorted(p.stem for p in out.glob("*.png")) == stems[:5]
    rows = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    failed = [row for row in rows if row["status"] == "failed"]
    assert [row["frame"] for row in failed] == stems[5:]
    assert f"--bag {bag} played 5 of its 10 colour frames" in failed[0]["reason"]
    assert "the recording may be damaged" in failed[0]["reason"]
    r = rigkit(*_fit_bag(rig, mono, bag, bag.parent / "o2"))
    assert r.rc == 2 and f"--bag {bag} played 5 of its 10 colour frames" in r.sentence()
