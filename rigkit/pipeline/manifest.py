"""Reading ``manifest.jsonl`` back (docs/formats.md): its rows, and for ``--resume`` the
frames it shows complete, kept compactly (issue 16: 8 bytes a frame, not a row dict)."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path

from ..errors import RigkitError

MANIFEST = "manifest.jsonl"


def read_manifest(path) -> Iterator[dict]:
    """The rows of a manifest. A last line cut by a kill (no newline) is dropped; any other
    line that does not parse is an error naming the file and the line."""
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.endswith("\n"):
                return  # the row in flight when the run was killed
            try:
                yield json.loads(line)
            except json.JSONDecodeError:
                raise RigkitError(
                    f"{path} line {n} is not a JSON row; it is not a manifest rigkit wrote, so "
                    "move it away or run without --resume"
                ) from None


class DoneFrames:
    """The stems a manifest shows complete, compact: a sorted numpy array of their 64-bit
    hashes (8 bytes a frame, not a row dict), with ``in`` and ``len``."""

    def __init__(self, hashes: Iterable[int]):
        import numpy as np

        self._h = np.unique(np.fromiter(hashes, np.int64))

    def __len__(self) -> int:
        return len(self._h)

    def __contains__(self, stem) -> bool:
        import numpy as np

        h = _stem_hash(stem)
        i = int(np.searchsorted(self._h, h))
        return i < len(self._h) and int(self._h[i]) == h


def _stem_hash(stem: str) -> int:
    """A stem's 64-bit hash, the same in every process (never Python's salted ``hash``)."""
    digest = hashlib.blake2b(stem.encode("utf-8", "surrogateescape"), digest_size=8).digest()
    return int.from_bytes(digest, "little", signed=True)


def complete_frames(path: Path, digest: str) -> DoneFrames:
    """The stems a manifest shows complete under ``digest``: the frame's last row is ok and
    every output it lists exists with its recorded size. A manifest of another configuration
    is refused. A cut last line is removed from the file, so rows appended after it parse.
    Read row by row: only each row's hash and verdict are kept (:class:`DoneFrames`)."""
    from array import array

    import numpy as np

    _drop_cut_line(path)
    hashes, verdicts = array("q"), array("b")
    for r in read_manifest(path):
        if r.get("config") != digest:
            out = path.parent if path.name == MANIFEST else path
            raise RigkitError(
                f"{path} was written under another configuration (method, options, rig, scales "
                f"or outputs differ), so --resume cannot reuse its frames; give another --out "
                f"than {out}, or run without --resume to redo every frame"
            )
        outs = r.get("outputs") or {}
        hashes.append(_stem_hash(r["frame"]))
        verdicts.append(r.get("status") == "ok" and all(_same_size(o) for o in outs.values()))
    h = np.frombuffer(hashes, np.int64)[::-1]  # the last row of a frame decides
    _, first = np.unique(h, return_index=True)
    ok = np.frombuffer(verdicts, np.int8)[::-1][first].astype(bool)
    return DoneFrames(h[first][ok])


def _same_size(o: dict) -> bool:
    try:
        return os.path.getsize(o["path"]) == o["bytes"]
    except (OSError, KeyError, TypeError):
        return False


def _drop_cut_line(path: Path) -> None:
    """Truncate a last line without its newline (a kill mid-row), reading only the tail."""
    with open(path, "rb+") as f:
        end = f.seek(0, os.SEEK_END)
        if not end:
            return
        f.seek(end - 1)
        if f.read(1) == b"\n":
            return
        pos = end
        while pos > 0:
            step = min(65536, pos)
            f.seek(pos - step)
            block = f.read(step)
            nl = block.rfind(b"\n")
            if nl >= 0:
                f.truncate(pos - step + nl + 1)
                return
            pos -= step
        f.truncate(0)
