"""The ``rigkit`` command line: it parses arguments and calls the library, nothing more.

Each subcommand lives in ``rigkit/commands/<name>.py`` with ``add_arguments(parser)`` and
``run(args) -> int``. Those modules import only the standard library at top level, so that
``rigkit --help`` answers fast; heavy imports happen inside ``run``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from . import __version__
from .errors import RigkitError

# (module name, one-line help) in the order --help lists them
COMMANDS = [
    ("calibrate", "calibrate a rig from ChArUco or chessboard views and write a rig file"),
    ("selfcal", "self-calibrate a mono + RealSense rig from ordinary frames (no board)"),
    ("fit", "depth for the mono camera from a RealSense frame (--method feature|reproject|auto)"),
    ("stereo", "rectify a pair, run SGBM with LR check and WLS, write disparity, depth, clouds"),
    ("eval", "compare depth maps with ground truth (coverage, AbsRel, RMSE, delta, good rate)"),
    ("board", "write a printable calibration board (PNG or PDF) at true scale"),
    ("demo", "run every method on bundled sample data and write a comparison to ./rigkit-demo"),
    ("capture", "record synchronised mono + RealSense colour + aligned depth frames to files"),
    ("realsense-info", "write a RealSense's factory calibration (recording or device) as a rig"),
    ("view", "write a Rerun recording of a rig and a frame's depth, to turn around in 3-D"),
]


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps each description's layout and states every option's default: help text that
    names its default itself is left alone, others get "(default: X)" appended. Options without
    a value (flags, None) have no default to state."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text.lower() or not action.option_strings:
            return text
        d = action.default  # identity: 0 and 0.0 are defaults worth stating, False is not
        if d is None or d is False or d is argparse.SUPPRESS or d == [] or action.nargs == 0:
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    common.add_argument("-v", "--verbose", action="store_true", help="log more detail")
    parser = argparse.ArgumentParser(
        prog="rigkit",
        description="Depth maps for a monocular camera mounted beside an Intel RealSense.",
        epilog="Run 'rigkit COMMAND --help' for the options of a command.",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"rigkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS:
        mod = importlib.import_module(f".commands.{name.replace('-', '_')}", __package__)
        p = sub.add_parser(
            name,
            help=help_text,
            description=getattr(mod, "DESCRIPTION", help_text),
            epilog=getattr(mod, "EPILOG", None),
            parents=[common],
            formatter_class=HelpFormatter,
        )
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s: %(message)s" if args.verbose else "%(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("rigkit: interrupted", file=sys.stderr)
        return 130
    except RigkitError as exc:
        if args.debug:
            raise
        print(f"rigkit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if args.debug:
            raise
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"rigkit {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: say so in one line, traceback only on request
        if args.debug:
            raise
        print(
            f"rigkit {args.command}: internal error: {type(exc).__name__}: {exc} "
            "(rerun with --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
