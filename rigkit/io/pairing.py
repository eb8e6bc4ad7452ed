"""Pair inputs given as single files or folders, by file-name stem.

The rules (docs/reliability.md, "Pairing"):
- frames pair by file-name stem;
- per-frame inputs are either all single files (one frame, whatever their names) or all
  folders or globs; a single file is never spread over a folder's frames, except for the roles
  a command names as shared (``rigkit eval --mask``: one region for every frame);
- a stem missing from one side is an error that lists the missing stems, unless the caller asks
  to skip them (``skip_missing``); then each skip is returned, so it can be counted and named.

The batch stages pair hundreds of thousands of frames, so the pairing is held compactly
(issue 16, docs/scale.md "The client's memory"): a :class:`Listing` keeps a role's stems as one
numpy byte-string array with a small folder and extension index (a few bytes a file, not a
``Path`` of a few hundred), and :class:`Frames` gives each frame's ``{role: Path}`` only when
asked. ``list_files`` / ``pair_frames`` return the same lists as always, built from them.
"""

from __future__ import annotations

import glob
import os
from array import array
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import reduce
from pathlib import Path

import numpy as np

from ..errors import RigkitError
from .compact import Arith, Numbered, StemColumn, Template, bounds, ints, stems_array


class FileList(list):
    """A list of paths that remembers whether its spec named one file (``named_file``)."""

    named_file: bool = False
    listing: Listing | None = None


class Listing:
    """The files of one role, compact, in path order: ``folders`` (distinct parents), and per
    file its folder's index, its stem (``stems``: a column of ``os.fsencode``d stems,
    ``io.compact``: a name template and a number a file, or a numpy ``S`` array) and its
    extension's index into ``exts`` (integer columns, ``compact.ints``: three integers when
    every file has the same). ``links``: {resolved path: path} of the entries that are
    symbolic links (an output check must follow them). ``named_file``: the spec named one."""

    def __init__(self, folders, folder_idx, stems, exts, ext_idx, named_file=False, links=None):
        self.folders, self.exts = list(folders), list(exts)
        self.folder_idx, self.ext_idx = ints(folder_idx), ints(ext_idx)
        self.stems = stems
        self.named_file = named_file
        self.links: dict[str, Path] = dict(links or {})
        self._by_stem = self._sorted = None

    @classmethod
    def of_paths(cls, paths: Iterable, named_file: bool | None = None) -> Listing:
        """A listing of ``paths`` (kept in their order)."""
        folders: dict[str, int] = {}
        exts: dict[str, int] = {}
        fi, ei, col = array("q"), array("q"), StemColumn()
        for p in paths:
            p = Path(p)
            fi.append(folders.setdefault(str(p.parent), len(folders)))
            col.add(os.fsencode(p.stem))
            ei.append(exts.setdefault(p.suffix, len(exts)))
        named = col.n == 1 if named_file is None else named_file
        return cls(folders, _q(fi), col.column(), exts, _q(ei), named)

    def __len__(self) -> int:
        return len(self.stems)

    def stem(self, i: int) -> str:
        return os.fsdecode(self.stems[i])

    def path(self, i: int) -> Path:
        name = os.fsdecode(self.stems[i]) + self.exts[self.ext_idx[i]]
        return Path(self.folders[self.folder_idx[i]]) / name

    def __iter__(self):
        return (self.path(i) for i in range(len(self)))

    def keys(self):
        """(the files' indices in stem order, their sort keys in that order): the numbers of
        a numbered listing whose numbers give the stems' byte order (integers: 8 bytes a
        file while pairing, nothing kept), else the stems (a numpy ``S`` array)."""
        col = self.stems
        if isinstance(col, Numbered) and col.sorted_keys():
            nums = np.asarray(col.nums)
            if _ascending(nums):
                return Arith(0, 1, len(nums)), nums
            order = np.argsort(nums, kind="stable")
            return ints(order), nums[order]
        return self.by_stem(), self._sorted

    def by_stem(self):
        """The files' indices in stem order (stable: path order within one stem)."""
        if self._by_stem is None:
            names = stems_array(self.stems)
            self._by_stem = _argsort(names)
            self._sorted = names[np.asarray(self._by_stem)]
        return self._by_stem

    def forget_order(self) -> None:
        """Drop the stem order (rebuilt when next asked), to keep only what a batch needs."""
        self._by_stem = self._sorted = None

    def find(self, stem: str, ext: str, folder: int) -> bool:
        """Whether folder ``folder`` holds this role's file ``stem + ext``."""
        key = os.fsencode(stem)
        order = self.by_stem()
        lo = int(np.searchsorted(self._sorted, key))
        while lo < len(order) and self._sorted[lo] == key:
            i = order[lo]
            if self.folder_idx[i] == folder and self.exts[self.ext_idx[i]] == ext:
                return True
            lo += 1
        return False


def _q(a: array) -> np.ndarray:
    return np.frombuffer(a, np.int64) if len(a) else np.zeros(0, np.int64)


def _ascending(a: np.ndarray) -> bool:
    return len(a) < 2 or bool((a[1:] > a[:-1]).all())


def _argsort(a) -> np.ndarray | Arith:
    """A stable argsort, as an ``Arith`` when ``a`` is already in order (a folder's numbers)."""
    return ints(np.argsort(a, kind="stable"))


def scan_files(spec, exts: tuple[str, ...]) -> Listing:
    """The files named by ``spec`` (a file, a folder: its files with one of ``exts``, or a
    glob), as a compact :class:`Listing` in path order; the rules of :func:`list_files`."""
    s = str(spec)
    p = Path(s)
    if p.is_dir():
        listing = _scan_folder(p, exts)
        if not len(listing):
            raise RigkitError(f"folder {p} holds no files of type {', '.join(exts)}")
        return listing
    if any(ch in s for ch in "*?["):
        files = sorted(Path(f) for f in glob.glob(s) if Path(f).is_file())
        if not files:
            raise RigkitError(f"no file matches {s}")
        listing = Listing.of_paths(files, named_file=False)
        listing.links = {str(f.resolve()): f for f in files if f.is_symlink()}
        return listing
    if not p.exists():
        raise RigkitError(f"{p} does not exist")
    listing = Listing.of_paths([p], named_file=True)
    if p.is_symlink():
        listing.links = {str(p.resolve()): p}
    return listing


def _scan_folder(p: Path, exts: tuple[str, ...]) -> Listing:
    """A folder's files with one of ``exts`` (any case), each stem added to a compact column
    as it is read (no per-file Python object outlives its entry), in name order: by number
    when the numbers give it (one template, one extension, one length), else sorted by the
    names, built for the sort and freed after it."""
    col, ext_idx, links = StemColumn(), array("B"), {}  # a folder has a few extensions
    found: dict[str, int] = {}
    with os.scandir(p) as it:
        for e in it:
            stem, ext = os.path.splitext(e.name)
            if ext.lower() not in exts or not e.is_file():
                continue
            col.add(os.fsencode(stem))
            ext_idx.append(found.setdefault(ext, len(found)))
            if e.is_symlink():
                links[str(Path(e.path).resolve())] = p / e.name
    if not col.n:
        return Listing([str(p)], np.zeros(0, np.int32), np.zeros(0, "S1"), [], np.zeros(0))
    if len(found) == 1 and col.ascending():  # path order: the numbers' (one template, length)
        one = Arith(0, 0, col.n)
        return Listing([str(p)], one, col.sorted_column(), found, one, links=links)
    ei = np.frombuffer(ext_idx, np.uint8)
    ext_names = np.array([os.fsencode(x) for x in found], "S")
    names = np.char.add(col.names(), ext_names[ei])
    order = np.argsort(names, kind="stable")  # path order: by name
    del names
    return Listing([str(p)], np.zeros(col.n, np.int8), col.column(order), found, ei[order],
                   links=links)  # fmt: skip


def list_files(spec, exts: tuple[str, ...]) -> FileList:
    """Files named by ``spec``: a file, a folder (its files with one of ``exts``) or a glob.

    Returns a ``FileList``; its ``named_file`` is True when ``spec`` is a single file."""
    listing = scan_files(spec, exts)
    out = FileList(listing)
    out.named_file, out.listing = listing.named_file, listing
    return out


class Stems(Sequence):
    """The stems of paired frames, sorted: a sequence of str with a fast ``in``. ``arr``: a
    sorted numpy ``S`` array, or a ``compact.Numbered`` column whose numbers ascend in the
    stems' byte order (``pair_listings``: three integers when the frames are a numbered run)."""

    def __init__(self, arr):
        self.arr = arr

    def __len__(self) -> int:
        return len(self.arr)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [os.fsdecode(self.arr[k]) for k in range(*i.indices(len(self)))]
        return os.fsdecode(self.arr[i])

    def __iter__(self):
        return (os.fsdecode(self.arr[k]) for k in range(len(self)))

    def __contains__(self, stem) -> bool:
        key = os.fsencode(stem)
        if isinstance(self.arr, Numbered):
            return self.arr.index(key) >= 0
        i = np.searchsorted(self.arr, key)
        return bool(i < len(self.arr) and self.arr[i] == key)


class Frames(Sequence):
    """Paired frames, each ``{role: Path}`` built when asked (sorted by stem); ``stems``."""

    def __init__(self, roles: dict[str, tuple[Listing, np.ndarray | None]], common: dict,
                 stems: Stems):  # fmt: skip
        self.roles, self.common, self.stems = roles, common, stems

    def __len__(self) -> int:
        return len(self.stems)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        per = {k: ls.path(0 if idx is None else idx[i]) for k, (ls, idx) in self.roles.items()}
        return {**self.common, **per}

    def __iter__(self):
        return (self[i] for i in range(len(self)))


@dataclass
class Pairing:
    """Frames paired by stem: ``frames`` (role -> path, sorted by stem) and, per role, the
    stems that role lacks while another role has them (``missing``; empty when all pair)."""

    frames: Sequence[dict[str, Path]]
    missing: dict[str, list[str]] = field(default_factory=dict)

    @property
    def skipped(self) -> list[str]:
        """Every stem left out, sorted."""
        return sorted({s for stems in self.missing.values() for s in stems})


def _listing(files) -> Listing:
    listing = getattr(files, "listing", None)
    if isinstance(files, Listing):
        return files
    if listing is not None and len(listing) == len(files):
        return listing
    return Listing.of_paths(files, getattr(files, "named_file", len(files) == 1))


def pair_listings(
    inputs: dict[str, Listing], skip_missing: bool = False, shared: tuple[str, ...] = ()
) -> Pairing:
    """:func:`pair_frames` on compact listings (``scan_files``): ``frames`` is a
    :class:`Frames`, whose ``stems`` are the frames' stems."""
    inputs = {k: _listing(v) for k, v in inputs.items()}
    named = {k: v.named_file for k, v in inputs.items()}
    common = {k: v.path(0) for k, v in inputs.items() if k in shared and named[k]}
    per_frame = {k: v for k, v in inputs.items() if k not in common}
    if all(named[k] for k in per_frame):
        first = next(iter(per_frame.values()))
        stems = Stems(first.stems[:1])
        return Pairing(Frames({k: (v, None) for k, v in per_frame.items()}, common, stems))
    singles = [k for k in per_frame if named[k]]
    if singles:
        folders = [k for k in per_frame if not named[k]]
        raise RigkitError(
            f"--{singles[0]} is one file but --{folders[0]} holds several frames; per-frame "
            "inputs pair by file name, so give a folder (or glob) for each, or one file each"
        )
    template = _one_template(per_frame.values())  # pair the numbers, not the names
    run = _one_run(per_frame.values()) if template else None
    if run is not None:  # every input holds the same numbered run: nothing to compute
        roles = {k: (ls, Arith(0, 1, len(ls))) for k, ls in per_frame.items()}
        return Pairing(Frames(roles, common, Stems(Numbered(template, run))))
    sorted_stems, orders = {}, {}
    for k, ls in per_frame.items():
        order, st = ls.keys() if template else (ls.by_stem(), ls._sorted)
        if len(st) > 1 and (st[1:] == st[:-1]).any():
            _refuse_duplicate(k, ls)
        sorted_stems[k], orders[k] = st, order

    def as_str(keys) -> list[str]:
        return [os.fsdecode(template.format(n) if template else n) for n in keys]

    every = reduce(np.union1d, sorted_stems.values())
    missing = {}
    for k, st in sorted_stems.items():
        lack = np.setdiff1d(every, st, assume_unique=True)
        if len(lack):
            missing[k] = as_str(lack)
    del every
    stems = reduce(lambda a, b: np.intersect1d(a, b, assume_unique=True), sorted_stems.values())
    if not len(stems):
        names = " and ".join(f"--{k}" for k in per_frame)
        raise RigkitError(f"no file names match between {names}; frames are paired by file stem")
    if missing and not skip_missing:
        k, lack = next(iter(missing.items()))
        shown = ", ".join(lack[:5]) + (f" and {len(lack) - 5} more" if len(lack) > 5 else "")
        raise RigkitError(
            f"--{k} has no file for {len(lack)} frame(s) that the other inputs have ({shown}); "
            "add them, or pass --skip-missing to leave those frames out"
        )
    roles = {}
    for k, ls in per_frame.items():
        pos = np.searchsorted(sorted_stems[k], stems)
        roles[k] = (ls, ints(orders[k][pos]))  # an Arith when every input has every frame
        ls.forget_order()  # only the frames' indices are kept
    del sorted_stems, orders
    column = Numbered(template, stems) if template else stems
    return Pairing(Frames(roles, common, Stems(column)), missing)


def _one_run(listings) -> Arith | None:
    """The numbers of every listing, when they are one and the same ascending run."""
    runs = [ls.stems.nums for ls in listings]
    first = runs[0]
    if not isinstance(first, Arith) or first.step <= 0:
        return None
    same = (isinstance(r, Arith) and (r.start, r.step, r.n) == (first.start, first.step, first.n)
            for r in runs)  # fmt: skip
    return first if all(same) else None


def _one_template(listings) -> Template | None:
    """The name template every listing's stems share, when their numbers alone give the
    stems' byte order across all of them (one template, no other names, one length)."""
    cols = [ls.stems for ls in listings]
    if not cols or not all(isinstance(c, Numbered) and c.sorted_keys() for c in cols):
        return None
    t = cols[0].template
    if any(c.template != t for c in cols):
        return None
    lo = min(bounds(c.nums)[0] for c in cols)
    hi = max(bounds(c.nums)[1] for c in cols)
    return t if t.same_length(lo, hi) else None


def _refuse_duplicate(role: str, ls: Listing) -> None:
    seen: dict[bytes, int] = {}
    for i, s in enumerate(ls.stems):
        if s in seen:
            raise RigkitError(
                f"--{role} holds two files for the frame {os.fsdecode(s)!r} "
                f"({ls.path(seen[s]).name} and {ls.path(i).name}); frames pair by file stem, "
                "so each must be unique"
            )
        seen[s] = i


def pair_frames(
    inputs: dict[str, list[Path]], skip_missing: bool = False, shared: tuple[str, ...] = ()
) -> Pairing:
    """Pair the files of several roles (role -> files, from ``list_files``) by stem.

    shared: roles whose single named file applies to every frame. skip_missing: leave out the
    stems that a role lacks (listed in ``Pairing.missing``) instead of raising. Raises
    RigkitError, naming the roles and stems, for a single file against a folder, for missing
    stems (unless skipped), for two files of one role with the same stem, and when nothing
    pairs. ``frames`` is a list; the batch stages use :func:`pair_listings`, which builds
    each frame only when asked.
    """
    pairing = pair_listings(inputs, skip_missing, shared)
    return Pairing(list(pairing.frames), pairing.missing)


def pair_by_stem(
    inputs: dict[str, list[Path]], skip_missing: bool = False, shared: tuple[str, ...] = ()
) -> list[dict[str, Path]]:
    """``pair_frames(...).frames``: one dict (role -> path, sorted by stem) per frame."""
    return pair_frames(inputs, skip_missing, shared).frames
