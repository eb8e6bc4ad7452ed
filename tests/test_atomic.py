"""Atomic writes: one sentence naming the real path (a full disk said as such), outputs of a
frame committed together, and only rigkit's own leftovers of dead runs cleaned up."""

import errno
import os
import subprocess
import sys

import numpy as np
import pytest

from rigkit import RigkitError
from rigkit._atomic import (
    TEMP_MARK,
    atomic_path,
    atomic_paths,
    remove_stray_temporaries,
    stray_temporaries,
)
from rigkit.io import write_depth, write_image


def _full_disk(*_a, **_k):
    raise OSError(errno.ENOSPC, "No space left on device", "/x/.f.rigkit-h-1-abc.png")


def test_a_full_disk_is_reported_as_a_full_disk_naming_the_output(tmp_path, monkeypatch):
    out = tmp_path / "depth.png"
    monkeypatch.setattr("pathlib.Path.write_bytes", _full_disk)
    with pytest.raises(RigkitError) as err:
        write_depth(out, np.full((4, 4), 1.0, np.float32))
    msg = str(err.value)
    assert msg == f"cannot write {out}: the disk is full"
    assert TEMP_MARK not in msg
    assert list(tmp_path.iterdir()) == []


def test_an_unknown_image_extension_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(RigkitError, match=r"no image format has the extension '\.txt'"):
        write_image(tmp_path / "p.txt", np.zeros((4, 4, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_folder_names_the_output_and_the_folder(tmp_path, monkeypatch):
    def denied(*_a, **_k):  # as for a non-root user in a folder of mode 0500
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr("tempfile.mkstemp", denied)
    out = tmp_path / "a.png"
    with pytest.raises(RigkitError) as err:
        write_image(out, np.zeros((4, 4, 3), np.uint8))
    assert str(err.value) == f"cannot write {out}: permission denied in {tmp_path}"


def test_outputs_of_one_frame_are_committed_together(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    b.write_text("old b")
    with pytest.raises(RigkitError, match="disk is full"):
        with atomic_paths([a, b]) as (ta, tb):
            ta.write_text("new a")
            raise OSError(errno.ENOSPC, "No space left on device", str(tb))
    assert (a.read_text(), b.read_text()) == ("old a", "old b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]
    with atomic_paths([a, b]) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
    assert (a.read_text(), b.read_text()) == ("new a", "new b")


def test_only_rigkits_own_temporaries_of_dead_runs_are_stray(tmp_path):
    # a run that is killed while its temporary file exists
    code = (
        "import os, sys; from rigkit._atomic import atomic_path\n"
        f"with atomic_path({str(tmp_path / 'f10.png')!r}) as t:\n"
        "    t.write_bytes(b'half'); print(t, flush=True); os._exit(9)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    left = tmp_path / os.path.basename(r.stdout.strip())
    assert left.exists() and TEMP_MARK in left.name
    mine_alive = tmp_path / f".g{TEMP_MARK}x-{os.getpid()}-abc.png"
    mine_alive.write_bytes(b"live")
    theirs = [tmp_path / ".f10.gbdihe9g.png", tmp_path / "notes.txt", tmp_path / ".hidden"]
    for p in theirs:
        p.write_text("not rigkit's")
    assert stray_temporaries(tmp_path) == [left]
    assert remove_stray_temporaries(tmp_path) == [left]
    assert not left.exists() and mine_alive.exists() and all(p.exists() for p in theirs)


def test_an_atomic_path_that_fails_leaves_the_old_file(tmp_path):
    out = tmp_path / "x.bin"
    out.write_bytes(b"old")
    with pytest.raises(KeyError):
        with atomic_path(out) as t:
            t.write_bytes(b"new")
            raise KeyError("a bug in the middle of a write")
    assert out.read_bytes() == b"old" and len(list(tmp_path.iterdir())) == 1
