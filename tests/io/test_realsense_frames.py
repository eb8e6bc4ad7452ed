"""rigkit.io.realsense_frames and the recording's clean-up: per-frame depth units through the
depth-frame view, which names are times, and errors that are not hidden while closing."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from rigkit.errors import RigkitError
from rigkit.io import realsense as rsrec
from rigkit.io import realsense_frames as rsf


def test_depth_units_come_from_the_depth_frame_view_of_a_plain_frame():
    # an rs.frame from a callback has no get_units; only its as_depth_frame() view does
    view = SimpleNamespace(get_units=lambda: 0.0001)
    plain = SimpleNamespace(as_depth_frame=lambda: view)
    assert not hasattr(plain, "get_units")
    assert rsf.frame_depth_units(plain, 0.001) == 0.0001
    assert rsf.frame_depth_units(view, 0.001) == 0.0001  # already a depth_frame
    unset = SimpleNamespace(as_depth_frame=lambda: SimpleNamespace(get_units=lambda: 0.0))
    assert rsf.frame_depth_units(unset, 0.001) == 0.001  # 0 means unknown: the device's


def test_only_names_that_look_like_times_are_times(tmp_path):
    for stem, t in [("1702563456123.5", 1702563456123.5), ("45231.112", 45231.112),
                    ("1000", 1000.0), ("000001", None), ("0042", None), ("7", None),
                    ("12.5", None), ("frame_1000", None), ("1e5", None)]:  # fmt: skip
        assert rsf.stem_time_ms(stem) == t, stem
    counters = [tmp_path / f"{i:06d}.png" for i in range(3)]
    assert rsf.read_timestamps(counters) is None  # frame numbers, not 0, 1 and 2 ms
    times = [tmp_path / f"{t}.png" for t in ("1702563456100", "1702563456133.3")]
    assert rsf.read_timestamps(times) == [1702563456100.0, 1702563456133.3]


def test_a_sensor_whose_stop_fails_is_still_closed():
    calls = []

    def sensor(name, stop_fails):
        def stop():
            calls.append(f"stop {name}")
            if stop_fails:
                raise RuntimeError("already stopped")

        return SimpleNamespace(stop=stop, close=lambda: calls.append(f"close {name}"))

    rsrec.release_sensors([sensor("depth", True), sensor("color", False)])
    assert calls == ["stop depth", "close depth", "stop color", "close color"]


def test_recording_reports_the_real_error_not_the_clean_up(tmp_path, monkeypatch):
    path = tmp_path / "rec.db3"
    path.write_bytes(b"")

    def unload(_):
        raise RuntimeError("unload failed")

    ctx = SimpleNamespace(load_device=lambda p: SimpleNamespace(), unload_device=unload)
    monkeypatch.setattr(rsrec, "_rs", lambda why="": SimpleNamespace(context=lambda: ctx))

    def broken(rs, device):
        raise RuntimeError("no device info in the file")

    monkeypatch.setattr(rsrec, "_device_info", broken)
    with pytest.raises(RigkitError, match="cannot read .*rec.db3: no device info in the file"):
        rsrec.Recording(path)


def test_recordings_keep_one_librealsense_context_per_thread():
    # destroying a process's last context costs about 110 ms, which every open and every
    # playback paid: the context is kept, one per thread
    import threading

    made = []

    def context():
        made.append(object())
        return made[-1]

    fake = SimpleNamespace(context=context)
    first = rsrec._context(fake)
    assert rsrec._context(fake) is first and len(made) == 1
    other = []
    t = threading.Thread(target=lambda: other.append(rsrec._context(fake)))
    t.start()
    t.join()
    assert other[0] is not first and len(made) == 2
    stand_in = SimpleNamespace(context=context)  # another module object gets its own
    assert rsrec._context(stand_in) is not first and len(made) == 3
