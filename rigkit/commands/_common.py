"""Small helpers shared by the subcommands (output naming, progress bars, --set parsing)."""

from __future__ import annotations

from pathlib import Path

from ..errors import RigkitError


def add_depth_scale(parser, what: str = "") -> None:
    """The --depth-scale option every command that reads or writes depth PNGs shares."""
    extra = f", {what}" if what else ""
    parser.add_argument(
        "--depth-scale",
        type=float,
        default=0.001,
        metavar="M",
        help=f"metres per unit of 16-bit depth PNGs{extra} (default 0.001 = mm)",
    )


def progress(iterable, desc: str, total: int | None = None):
    """A tqdm progress bar on stderr; silent when stderr is not a terminal or for one item."""
    from tqdm import tqdm

    n = total if total is not None else (len(iterable) if hasattr(iterable, "__len__") else None)
    return tqdm(iterable, desc=desc, total=n, unit="frame", disable=None if (n or 0) > 1 else True)


def parse_sets(items: list[str] | None) -> dict:
    """``--set key=value`` pairs into a dict; values are parsed as YAML scalars (3, 0.5, true)."""
    import yaml

    out = {}
    for item in items or []:
        if "=" not in item:
            raise RigkitError(f"--set expects KEY=VALUE, got {item!r}")
        key, val = item.split("=", 1)
        try:
            out[key.strip()] = yaml.safe_load(val)
        except yaml.YAMLError:
            raise RigkitError(f"--set {key}: cannot parse the value {val!r}") from None
    return out


def output_path(out: str, stem: str, many: bool, default_ext: str) -> Path:
    """Where one frame's output goes: ``out`` itself, or ``out/stem.ext`` when ``out`` is a
    folder (an existing folder, a name without extension, or several frames)."""
    p = Path(out)
    if many or p.is_dir() or not p.suffix:
        return p / f"{stem}{default_ext}"
    return p
