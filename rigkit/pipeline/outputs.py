"""Every output path of a batch, checked before the work (docs/reliability.md, "Outputs").

``--out same.png --preview same.png`` used to write the depth, overwrite it with the preview and
report success; ``--out`` equal to an input overwrote the input. So the stages resolve every
file they will write, for every frame, before the first frame is read, and refuse in one
sentence naming the flags when two outputs are one file, when an output is an input, when an
extension has no writer, or when the folder cannot be written.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from ..errors import RigkitError

DEPTH_EXTS = (".png", ".npy", ".pfm")  # what write_depth writes
CLOUD_EXTS = (".ply", ".pcd", ".xyz", ".xyzrgb", ".xyzn", ".pts")  # what open3d writes


def output_path(out, stem: str, many: bool, default_ext: str) -> Path:
    """Where one frame's output goes: ``out`` itself, or ``out/stem.ext`` when ``out`` is a
    folder (an existing folder, a name without extension, or several frames)."""
    p = Path(out)
    if many or p.is_dir() or not p.suffix:
        return p / f"{stem}{default_ext}"
    return p


def check_outputs(
    flags: dict[str, tuple], stems: Sequence[str], many: bool, inputs: dict[str, Iterable]
) -> None:
    """Refuse a batch whose outputs collide, before any work.

    flags: {"--out": (spec, default_ext, kinds), ...} for each output given (spec None: not
    given); kinds: the extensions that flag may write, or None for any image format.
    stems: the frames' stems (``io.pairing.Stems``, or any sequence of str). many: several
    frames (folders). inputs: {"--depth": the files (a ``Listing`` or paths)}. Raises
    RigkitError naming the flags and the path.

    Nothing here is kept per frame (issue 16: the client's memory stays flat): each output
    folder is resolved once, an output is an input when an input folder resolving to the
    same folder holds its name (or a linked input resolves to it), and two flags collide when
    a name one writes is ``stem + ext`` of the other for a stem of the batch."""
    from ..io.images import has_writer
    from ..io.pairing import Stems

    index = _InputIndex(inputs)
    known = stems if isinstance(stems, Stems) else set(stems)  # a fast ``in``
    writers: list[tuple[str, Path, tuple[str, ...], set]] = []  # (flag, folder, exts, files)
    resolved: dict[str, Path] = {}

    def resolve(folder: Path) -> Path:
        key = str(folder)
        if key not in resolved:
            resolved[key] = folder.resolve()
        return resolved[key]

    for flag, (spec, ext, kinds) in flags.items():
        if spec is None:
            continue
        first = output_path(spec, stems[0], many, ext)
        suffix = first.suffix.lower()
        if kinds is not None and suffix not in kinds:
            raise RigkitError(f"{flag} {first} must end in {' or '.join(kinds)}")
        if kinds is None and not has_writer(first):
            raise RigkitError(
                f"{flag} {first}: no image format has the extension {suffix or '(none)'!r}; "
                "use .png"
            )
        _check_writable(flag, first.parent)
        extra = (".color.png",) if flag == "--out-support" else ()
        folder_mode = many or Path(spec).is_dir() or not Path(spec).suffix
        mine: set = set()
        for stem in stems:
            path = output_path(spec, stem, many, ext)
            for p in [path] + [path.with_suffix(e) for e in extra]:
                key = resolve(p.parent) / p.name
                by = index.given_by(key)
                if by:
                    raise RigkitError(
                        f"{flag} would write {p}, which is the input given by {by}; "
                        "rigkit never overwrites its input, so choose another output"
                    )
                for other, where, exts, files in writers:
                    if other != flag and _writes(key, where, exts, files, known):
                        raise RigkitError(
                            f"{other} and {flag} would both write {p}; give each output its "
                            "own file or folder"
                        )
                if not folder_mode:
                    mine.add(key)
        writers.append((flag, resolve(first.parent), (ext, *extra) if folder_mode else (), mine))


def _writes(key: Path, folder: Path, exts: tuple[str, ...], files: set, stems) -> bool:
    """Whether an output flag writing ``stem + ext`` for each ext of ``exts`` and each stem of
    ``stems`` into ``folder`` (or the files ``files``) writes ``key``."""
    if key in files:
        return True
    if key.parent != folder:
        return False
    name = key.name
    return any(name.endswith(e) and name[: -len(e)] in stems for e in exts if len(name) > len(e))


class _InputIndex:
    """Which flag gave an input file, by its resolved path, from the inputs' folders (each
    resolved once) instead of a set of every input file."""

    def __init__(self, inputs: dict[str, Iterable]):
        from ..io.pairing import Listing

        self.folders: dict[Path, list] = {}  # resolved folder -> [(flag, listing, index)]
        self.links: dict[str, str] = {}  # resolved target of a linked input -> flag
        for flag, files in inputs.items():
            ls = files if isinstance(files, Listing) else getattr(files, "listing", None)
            if ls is None or len(ls) != len(files):
                ls = Listing.of_paths(files)
                ls.links = {str(Path(p).resolve()): p for p in files if Path(p).is_symlink()}
            for i, folder in enumerate(ls.folders):
                self.folders.setdefault(Path(folder).resolve(), []).append((flag, ls, i))
            self.links.update(dict.fromkeys(ls.links, flag))

    def given_by(self, key: Path) -> str | None:
        """The flag that gave the input at resolved path ``key`` (the last one), or None."""
        found = self.links.get(str(key)) if self.links else None
        stem, ext = os.path.splitext(key.name)
        for flag, ls, i in self.folders.get(key.parent, ()):
            if ls.find(stem, ext, i):
                found = flag
        return found


def check_single_outputs(flags: dict, inputs: dict[str, list]) -> None:
    """The one-file outputs of a command that is not a batch (``rigkit calibrate``, ``rigkit
    selfcal``: --out, --report, ...), checked before the work as ``check_outputs`` checks a
    batch's: flags {flag: path or None}; inputs {flag: [paths]}. Each output must differ from
    the others and from every input, must not be a folder, and its folder must be writable.
    Raises RigkitError naming the flag and the path."""
    given = {str(Path(p).resolve()): flag for flag, files in inputs.items() for p in files if p}
    seen: dict[str, str] = {}
    for flag, spec in flags.items():
        if spec is None:
            continue
        p = Path(spec)
        key = str(p.resolve())
        if p.is_dir():
            raise RigkitError(f"{flag} {p} is a folder; give the file to write")
        if key in given:
            raise RigkitError(
                f"{flag} would write {p}, which is the input given by {given[key]}; rigkit "
                "never overwrites its input, so choose another output"
            )
        if key in seen:
            raise RigkitError(
                f"{seen[key]} and {flag} would both write {p}; give each its own file"
            )
        seen[key] = flag
        _check_writable(flag, p.parent)


def _check_writable(flag: str, folder: Path) -> None:
    """The folder, or the nearest folder above it that exists, must be writable."""
    d = folder if str(folder) else Path(".")
    while not d.exists() and d != d.parent:
        d = d.parent
    if not d.is_dir():
        raise RigkitError(f"{flag}: {d} is a file, so the folder {folder} cannot be made")
    if not os.access(d, os.W_OK | os.X_OK):
        raise RigkitError(f"{flag}: cannot write into {d} (permission denied)")
