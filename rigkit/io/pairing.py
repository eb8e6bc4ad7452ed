"""Pair inputs given as single files or folders, by file-name stem.

The rules (docs/reliability.md, "Pairing"):
- frames pair by file-name stem;
- per-frame inputs are either all single files (one frame, whatever their names) or all
  folders or globs; a single file is never spread over a folder's frames, except for the roles
  a command names as shared (``rigkit eval --mask``: one region for every frame);
- a stem missing from one side is an error that lists the missing stems, unless the caller asks
  to skip them (``skip_missing``); then each skip is returned, so it can be counted and named.
"""

from __future__ import annotations

import glob
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import RigkitError


class FileList(list):
    """A list of paths that remembers whether its spec named one file (``named_file``)."""

    named_file: bool = False


def list_files(spec, exts: tuple[str, ...]) -> FileList:
    """Files named by ``spec``: a file, a folder (its files with one of ``exts``) or a glob.

    Returns a ``FileList``; its ``named_file`` is True when ``spec`` is a single file."""
    s = str(spec)
    p = Path(s)
    out = FileList()
    if p.is_dir():
        out.extend(sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in exts))
        if not out:
            raise RigkitError(f"folder {p} holds no files of type {', '.join(exts)}")
        return out
    if any(ch in s for ch in "*?["):
        out.extend(sorted(Path(f) for f in glob.glob(s) if Path(f).is_file()))
        if not out:
            raise RigkitError(f"no file matches {s}")
        return out
    if not p.exists():
        raise RigkitError(f"{p} does not exist")
    out.append(p)
    out.named_file = True
    return out


@dataclass
class Pairing:
    """Frames paired by stem: ``frames`` (role -> path, sorted by stem) and, per role, the
    stems that role lacks while another role has them (``missing``; empty when all pair)."""

    frames: list[dict[str, Path]]
    missing: dict[str, list[str]] = field(default_factory=dict)

    @property
    def skipped(self) -> list[str]:
        """Every stem left out, sorted."""
        return sorted({s for stems in self.missing.values() for s in stems})


def pair_frames(
    inputs: dict[str, list[Path]], skip_missing: bool = False, shared: tuple[str, ...] = ()
) -> Pairing:
    """Pair the files of several roles (role -> files, from ``list_files``) by stem.

    shared: roles whose single named file applies to every frame. skip_missing: leave out the
    stems that a role lacks (listed in ``Pairing.missing``) instead of raising. Raises
    RigkitError, naming the roles and stems, for a single file against a folder, for missing
    stems (unless skipped), for two files of one role with the same stem, and when nothing
    pairs.
    """
    named = {k: bool(getattr(v, "named_file", len(v) == 1)) for k, v in inputs.items()}
    common = {k: v[0] for k, v in inputs.items() if k in shared and named[k]}
    per_frame = {k: v for k, v in inputs.items() if k not in common}
    if all(named[k] for k in per_frame):
        return Pairing([{**common, **{k: v[0] for k, v in per_frame.items()}}])
    singles = [k for k in per_frame if named[k]]
    if singles:
        folders = [k for k in per_frame if not named[k]]
        raise RigkitError(
            f"--{singles[0]} is one file but --{folders[0]} holds several frames; per-frame "
            "inputs pair by file name, so give a folder (or glob) for each, or one file each"
        )
    by_stem = {}
    for k, files in per_frame.items():
        d: dict[str, Path] = {}
        for f in files:
            if f.stem in d:
                raise RigkitError(
                    f"--{k} holds two files for the frame {f.stem!r} ({d[f.stem].name} and "
                    f"{f.name}); frames pair by file stem, so each must be unique"
                )
            d[f.stem] = f
        by_stem[k] = d
    every = set().union(*(set(d) for d in by_stem.values()))
    missing = {k: sorted(every - set(d)) for k, d in by_stem.items()}
    missing = {k: v for k, v in missing.items() if v}
    stems = set.intersection(*(set(d) for d in by_stem.values()))
    if not stems:
        names = " and ".join(f"--{k}" for k in by_stem)
        raise RigkitError(f"no file names match between {names}; frames are paired by file stem")
    if missing and not skip_missing:
        k, lack = next(iter(missing.items()))
        shown = ", ".join(lack[:5]) + (f" and {len(lack) - 5} more" if len(lack) > 5 else "")
        raise RigkitError(
            f"--{k} has no file for {len(lack)} frame(s) that the other inputs have ({shown}); "
            "add them, or pass --skip-missing to leave those frames out"
        )
    frames = [{**common, **{k: d[s] for k, d in by_stem.items()}} for s in sorted(stems)]
    return Pairing(frames, missing)


def pair_by_stem(
    inputs: dict[str, list[Path]], skip_missing: bool = False, shared: tuple[str, ...] = ()
) -> list[dict[str, Path]]:
    """``pair_frames(...).frames``: one dict (role -> path) per frame, sorted by stem."""
    return pair_frames(inputs, skip_missing, shared).frames
