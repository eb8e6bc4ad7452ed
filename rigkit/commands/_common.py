"""Small helpers shared by the subcommands (progress bars, --set parsing, shared options)."""

from __future__ import annotations

import argparse
import sys

from ..errors import RigkitError

MAX_DEPTH_M = 20.0  # = rigkit.io.realsense_frames.MAX_DEPTH_M, copied to keep --help fast


def add_depth_scale(parser, what: str = "") -> None:
    """The --depth-scale option of every command that reads depth PNGs: the scale of its input
    (written PNGs have their own, --out-depth-scale)."""
    extra = f", {what}" if what else ""
    parser.add_argument(
        "--depth-scale",
        type=float,
        default=0.001,
        metavar="M",
        help=f"metres per unit of 16-bit depth PNGs{extra} (default 0.001 = mm)",
    )


def add_out_depth_scale(parser) -> None:
    """The --out-depth-scale option of every command that writes depth PNGs."""
    parser.add_argument(
        "--out-depth-scale",
        type=float,
        default=0.001,
        metavar="M",
        help="metres per unit of the 16-bit depth PNGs written (default 0.001 = mm; recorded "
        "in the .conf.yaml)",
    )


def add_max_depth(parser) -> None:
    """The --max-depth option of every command that reads RealSense depth."""
    parser.add_argument(
        "--max-depth",
        type=float,
        default=MAX_DEPTH_M,
        metavar="M",
        help="depth farther than this is unknown, as is the z16 maximum 65535 in recordings: "
        f"beyond any RealSense's range (default {MAX_DEPTH_M:g} m; recorded with the output)",
    )


def progress(iterable, desc: str, total: int | None = None):
    """A tqdm progress bar on stderr; silent when stderr is not a terminal or for one item."""
    n = total if total is not None else (len(iterable) if hasattr(iterable, "__len__") else None)
    if n is not None and n <= 1:
        return iterable  # no bar for one item, so a single frame does not import tqdm
    from tqdm import tqdm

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


class ListOptions(argparse.Action):
    """``--list-options [METHOD]``: print the ``--set`` keys (with their defaults and every
    preset's values) and exit, like ``--help``. ``lister(name or None) -> str`` builds the text
    (it may import the library: it runs only when asked)."""

    def __init__(self, option_strings, dest, lister=None, **kwargs):
        kwargs.setdefault("help", "list the --set keys with their defaults per preset, and exit")
        kwargs.setdefault("nargs", "?")
        super().__init__(option_strings, dest, default=argparse.SUPPRESS, **kwargs)
        self.lister = lister

    def __call__(self, parser, namespace, values, option_string=None):
        try:
            text = self.lister(values)
        except RigkitError as exc:
            parser.exit(2, f"{parser.prog}: error: {exc}\n")
        print(text)  # on stdout, like --help
        parser.exit(0)


def options_table(title: str, default: dict, presets: dict[str, dict], default_preset=None) -> str:
    """The ``--set`` keys of one method as text: each key, the value it takes without
    ``--preset`` and the value under each preset (the presets' differences marked with *)."""

    def show(v):
        return "-" if v is None else str(v)

    names = list(presets)
    keys = [k for k in default if k != "preset"]
    head = f"{title}  (--set KEY=VALUE"
    head += f"; --preset {' | '.join(names)}, default {default_preset}" if names else ""
    head += ")"
    cols = ["key", "default", *names]
    rows = []
    for k in keys:
        vals = [show(default[k])] + [show({**default, **presets[n]}[k]) for n in names]
        mark = "*" if len(set(vals[1:])) > 1 else ""
        rows.append([k + mark, *vals])
    widths = [max(len(r[i]) for r in [cols, *rows]) for i in range(len(cols))]
    lines = [head, "  " + "  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True))]
    lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    if names:
        lines.append("  (* the presets differ here)")
    return "\n".join(lines)


def add_skip_missing(p) -> None:
    """--skip-missing: leave out the frames one input lacks (named in the summary) instead of
    refusing the batch."""
    p.add_argument(
        "--skip-missing",
        action="store_true",
        help="leave out frames that one input lacks, naming each (default: refuse the batch)",
    )


def report_skipped(pairing) -> None:
    """Print, to stderr, the frames a ``Pairing`` left out and which input lacked each."""
    for role, stems in pairing.missing.items():
        shown = ", ".join(stems[:10]) + (f" and {len(stems) - 10} more" if len(stems) > 10 else "")
        print(f"skipped {len(stems)} frame(s) that --{role} lacks: {shown}", file=sys.stderr)
