"""Atomic file writes: write to a temporary file beside the target, then rename.

A crash or an error midway never leaves a half-written output under the final name.
The temporary name keeps the target's extension, because cv2.imwrite and open3d pick the
format from it. It also carries a mark, the host and the process id
(``.NAME.rigkit-HOST-PID-XXXX.EXT``), so a later run can tell rigkit's own leftovers of a
killed run (``stray_temporaries``) from anyone else's files, and never removes the
temporary file of a run that is still alive.

Every failure becomes one sentence that names the final path, never the temporary one, and
says what the system said: a full disk is reported as a full disk (``ENOSPC``).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import socket
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from .errors import DiskFullError, RigkitError

TEMP_MARK = ".rigkit-"
_HOST = re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:32] or "host"
_TEMP_RE = re.compile(r"^\..+\.rigkit-(?P<host>[A-Za-z0-9]+)-(?P<pid>\d+)-[^.]+(\.[^.]+)?$")


def _error(message: str, exc: OSError) -> RigkitError:
    """The error of a failed write: a DiskFullError when the disk is full."""
    full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
    return (DiskFullError if full else RigkitError)(message)


def _why(exc: OSError) -> str:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return "the disk is full"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if exc.errno == errno.EROFS:
        return "the file system is read-only"
    return exc.strerror or str(exc)


def _temp_in(parent: Path, path: Path) -> Path:
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.stem}{TEMP_MARK}{_HOST}-{os.getpid()}-", suffix=path.suffix, dir=parent
        )
    except OSError as exc:
        raise _error(f"cannot write {path}: {_why(exc)} in {parent}", exc) from None
    os.close(fd)
    return Path(tmp)


def _parent(path: Path) -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _error(f"cannot create the folder {parent}: {_why(exc)}", exc) from None
    return parent


@contextlib.contextmanager
def atomic_paths(paths: Sequence) -> Iterator[list[Path]]:
    """Yield one temporary path beside each of ``paths``; when the block ends without an
    error, rename every one onto its target, so the outputs of one frame are committed
    together: a failure while any of them is written leaves every old file as it was.
    Raises RigkitError (one sentence naming the final path) for an OSError of the writes."""
    paths = [Path(p) for p in paths]
    tmps: list[Path] = []
    try:
        for p in paths:
            tmps.append(_temp_in(_parent(p), p))
        try:
            yield tmps
        except OSError as exc:
            which = next((p for p, t in zip(paths, tmps, strict=True) if _names(exc, t)), None)
            where = which or (paths[0] if len(paths) == 1 else ", ".join(map(str, paths)))
            raise _error(f"cannot write {where}: {_why(exc)}", exc) from None
        mode = 0o666 & ~_umask()  # mkstemp makes 0600; outputs get the usual mode
        for p, t in zip(paths, tmps, strict=True):
            if not t.exists() or t.stat().st_size == 0:
                raise RigkitError(f"writing {p} produced no data")
            os.chmod(t, mode)
        for p, t in zip(paths, tmps, strict=True):
            os.replace(t, p)
    finally:
        for t in tmps:
            if t.exists():
                t.unlink()


def _names(exc: OSError, tmp: Path) -> bool:
    return bool(exc.filename) and Path(exc.filename).name == tmp.name


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``."""
    with atomic_paths([path]) as (tmp,):
        yield tmp


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path, writer: Callable[[Path], object]) -> Path:
    """Call ``writer(tmp_path)`` and move the result onto ``path``. Returns ``path``."""
    with atomic_path(path) as tmp:
        ok = writer(tmp)
        if ok is False:
            raise RigkitError(f"could not write {path} (unsupported extension or format?)")
    return Path(path)


def atomic_write_text(path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def atomic_write_bytes(path, data: bytes) -> Path:
    return atomic_write(path, lambda p: p.write_bytes(data))


def stray_temporaries(folder) -> list[Path]:
    """rigkit's own temporary files in ``folder`` left by runs on this host that are no longer
    alive (a killed run): the ones safe to remove. Others' files, and the temporary files of
    live runs or of other hosts (a shared file system), are never listed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    out = []
    # os.scandir streams the entries: Path.iterdir lists the whole folder first, which for
    # an output folder of 100,000 frames (200,000 files) was the client's peak memory
    with os.scandir(folder) as entries:
        for e in entries:
            m = _TEMP_RE.match(e.name)
            if m and m["host"] == _HOST and not _alive(int(m["pid"])) and e.is_file():
                out.append(folder / e.name)
    return sorted(out)


def remove_stray_temporaries(folder) -> list[Path]:
    """Remove ``stray_temporaries(folder)``; returns what was removed."""
    gone = []
    for p in stray_temporaries(folder):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
            gone.append(p)
    return gone


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True
