"""Every output path of a batch, checked before the work (docs/reliability.md, "Outputs").

``--out same.png --preview same.png`` used to write the depth, overwrite it with the preview and
report success; ``--out`` equal to an input overwrote the input. So the stages resolve every
file they will write, for every frame, before the first frame is read, and refuse in one
sentence naming the flags when two outputs are one file, when an output is an input, when an
extension has no writer, or when the folder cannot be written.
"""

from __future__ import annotations

import os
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
    flags: dict[str, tuple], stems: list[str], many: bool, inputs: dict[str, list[Path]]
) -> None:
    """Refuse a batch whose outputs collide, before any work.

    flags: {"--out": (spec, default_ext, kinds), ...} for each output given (spec None: not
    given); kinds: the extensions that flag may write, or None for any image format.
    stems: the frames' stems. many: several frames (folders). inputs: {"--depth": [paths]}.
    Raises RigkitError naming the flags and the path."""
    from ..io.images import has_writer

    seen: dict[Path, str] = {}
    given = {str(p.resolve()): flag for flag, files in inputs.items() for p in files}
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
        for stem in stems:
            path = output_path(spec, stem, many, ext)
            paths = [path] + ([path.with_suffix(".color.png")] if flag == "--out-support" else [])
            for p in paths:
                key = p.resolve()
                if str(key) in given:
                    raise RigkitError(
                        f"{flag} would write {p}, which is the input given by {given[str(key)]}; "
                        "rigkit never overwrites its input, so choose another output"
                    )
                if key in seen and seen[key] != flag:
                    raise RigkitError(
                        f"{seen[key]} and {flag} would both write {p}; give each output its own "
                        "file or folder"
                    )
                seen[key] = flag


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
