"""Pair inputs given as single files or folders, by file-name stem."""

from __future__ import annotations

import glob
from pathlib import Path

from ..errors import RigkitError


def list_files(spec, exts: tuple[str, ...]) -> list[Path]:
    """Files named by ``spec``: a file, a folder (its files with one of ``exts``) or a glob."""
    s = str(spec)
    p = Path(s)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in exts)
        if not files:
            raise RigkitError(f"folder {p} holds no files of type {', '.join(exts)}")
        return files
    if any(ch in s for ch in "*?["):
        files = sorted(Path(f) for f in glob.glob(s) if Path(f).is_file())
        if not files:
            raise RigkitError(f"no file matches {s}")
        return files
    if not p.exists():
        raise RigkitError(f"{p} does not exist")
    return [p]


def pair_by_stem(inputs: dict[str, list[Path]]) -> list[dict[str, Path]]:
    """Match files from several lists by stem. A list of one file pairs with everything.

    Returns one dict (role -> path) per frame, sorted by stem. Raises when nothing pairs.
    """
    multi = {k: v for k, v in inputs.items() if len(v) > 1}
    single = {k: v[0] for k, v in inputs.items() if len(v) == 1}
    if not multi:
        return [single]
    by_stem = {k: {f.stem: f for f in v} for k, v in multi.items()}
    stems = set.intersection(*(set(d) for d in by_stem.values()))
    if not stems:
        names = " and ".join(multi)
        raise RigkitError(f"no file names match between {names}; frames are paired by file stem")
    return [{**single, **{k: d[s] for k, d in by_stem.items()}} for s in sorted(stems)]
