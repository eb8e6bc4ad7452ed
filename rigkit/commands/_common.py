"""Small helpers shared by the subcommands (progress bars, --set parsing, shared options)."""

from __future__ import annotations

import argparse
import contextlib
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


class Registry:
    """argparse ``choices`` read from a library registry the first time argparse needs them
    (to check a value, or for ``--help``), so that the CLI keeps no copy of the names and
    ``rigkit --help`` imports nothing heavy. ``load() -> iterable of names``; ``source`` says
    which registry it is (``"rigkit.fit.FITTERS"``), for the test that ties the two."""

    def __init__(self, load, source: str):
        self._load, self.source, self._names = load, source, None

    def names(self) -> list[str]:
        if self._names is None:
            self._names = list(self._load())
        return self._names

    def __iter__(self):
        return iter(self.names())

    def __contains__(self, value) -> bool:
        return value in self.names()

    def __len__(self) -> int:
        return len(self.names())


class ListOptions(argparse.Action):
    """``--list-options [METHOD]``: print the ``--set`` keys (their defaults, every preset's
    values, what each accepts and its help, from the declarations) and exit, like ``--help``.
    ``lister(name or None) -> str`` builds the text (it may import the library: it runs only
    when asked); without a name it gets the ``--method`` given before it, if any."""

    def __init__(self, option_strings, dest, lister=None, **kwargs):
        kwargs.setdefault(
            "help",
            "list the --set keys with their defaults, presets, allowed values and help, and exit",
        )
        kwargs.setdefault("nargs", "?")
        super().__init__(option_strings, dest, default=argparse.SUPPRESS, **kwargs)
        self.lister = lister

    def __call__(self, parser, namespace, values, option_string=None):
        if values is None or values == []:
            values = getattr(namespace, "method", None)
        try:
            text = self.lister(values)
        except RigkitError as exc:
            parser.exit(2, f"{parser.prog}: error: {exc}\n")
        print(text)  # on stdout, like --help
        parser.exit(0)


def add_skip_missing(p) -> None:
    """--skip-missing: leave out the frames one input lacks (named in the summary) instead of
    refusing the batch."""
    p.add_argument(
        "--skip-missing",
        action="store_true",
        help="leave out frames that one input lacks, naming each (default: refuse the batch)",
    )


def report_skipped(missing: dict) -> None:
    """Print, to stderr, the frames left out (``Pairing.missing``: role -> stems it lacks)."""
    for role, stems in missing.items():
        shown = ", ".join(stems[:10]) + (f" and {len(stems) - 10} more" if len(stems) > 10 else "")
        print(f"skipped {len(stems)} frame(s) that --{role} lacks: {shown}", file=sys.stderr)


def add_max_pixels(p) -> None:
    """--max-pixels MP: the largest image read, checked from its header before decoding."""
    p.add_argument(
        "--max-pixels",
        type=float,
        default=250.0,
        metavar="MP",
        help="refuse images larger than this many megapixels, read from the file's header "
        "before decoding (default 250)",
    )


def max_pixels(args) -> int | None:
    """--max-pixels in pixels (0 or less: no limit)."""
    return None if args.max_pixels <= 0 else int(args.max_pixels * 1e6)


BATCH_EPILOG = """\
batches (folders of frames):
  Every run writes manifest.jsonl beside its outputs (in an output folder; NAME.manifest.jsonl
  beside a single output file): one JSON line per frame with its inputs, outputs, status
  (ok | failed), reason, coverage, seconds and the configuration's hash (docs/formats.md).
  --on-error skip     a frame that fails (a corrupt or cut file, no valid depth, wrong sizes,
                      a blank or textureless pair) is named and the batch goes on.
  --resume            skip the frames the manifest shows complete under the same
                      configuration; redo the rest (after a kill, a full disk, --on-error skip).

exit codes:
  0  every frame was written
  2  bad input or configuration, or (--on-error stop) the first frame that failed; nothing
     is left half-written, and the manifest keeps the frames done before it
  3  --on-error skip and at least one frame failed: the others were written, and the failed
     ones are named on stderr and in the manifest
"""


def _on_error_modes() -> list[str]:
    from ..pipeline.batch import ON_ERROR as modes

    return list(modes)


ON_ERROR = Registry(_on_error_modes, "rigkit.pipeline.batch.ON_ERROR")


def add_batch_arguments(p) -> None:
    """--on-error stop|skip and --resume (rigkit.pipeline.batch)."""
    p.add_argument(
        "--on-error",
        choices=ON_ERROR,
        metavar="MODE",
        default="stop",
        help="on a frame that fails: stop the batch (exit 2), or skip it, name it and go on "
        "(exit 3 at the end when any failed) (default: stop)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="skip frames that manifest.jsonl shows complete under the same configuration "
        "and redo the rest",
    )


def report_batch(run, what: str = "frame") -> int:
    """Print the failed frames of a batch (stderr) and give its exit code: 0, or 3 when any
    frame failed (``--on-error skip``)."""
    if run.resumed:
        print(f"resumed: {run.resumed} {what}(s) were already complete", file=sys.stderr)
    if not run.failed:
        return 0
    shown = ", ".join(run.failed[:10]) + (
        f" and {len(run.failed) - 10} more" if len(run.failed) > 10 else ""
    )
    print(
        f"{len(run.failed)} {what}(s) failed and were skipped: {shown}; each reason is in "
        f"{run.manifest}",
        file=sys.stderr,
    )
    return 3


def add_scheduler_arguments(p) -> None:
    """--scheduler and --chunk-frames: the batch on a Dask cluster (rigkit.pipeline.cluster)."""
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the frames on a Dask cluster: tcp://HOST:PORT of a running 'dask scheduler', "
        "or local[:N] for N worker processes on this machine (default: one per core); inputs "
        "and outputs must lie on storage every worker sees (docs/scale.md). Needs "
        "rigkit[cluster]. Default: no cluster, the frames run here",
    )
    p.add_argument(
        "--chunk-frames",
        type=int,
        metavar="N",
        help="with --scheduler: frames per task (default: sized from the first tasks so each "
        "lasts about a second)",
    )


@contextlib.contextmanager
def executor(args, preload: tuple[str, ...] = ()):
    """The stages' executor for ``--scheduler`` (a Dask cluster, connected for the block), or
    None: the frames run in this process. The connection is made in a thread from here on
    (``cluster.Connecting``), while the stage plans its frames; the stage waits for it
    (``DaskExecutor.ready``) before its batch starts. preload: the stage's modules, which a
    local cluster's workers import as they start."""
    if not getattr(args, "scheduler", None):
        if getattr(args, "chunk_frames", None) is not None:
            raise RigkitError("--chunk-frames needs --scheduler")
        yield None
        return
    from ..pipeline import cluster

    sched = cluster.parse_scheduler(args.scheduler)  # a bad flag before any connection
    ex = cluster.DaskExecutor(None, chunk=args.chunk_frames)  # --chunk-frames 0: refused now
    cluster.available()  # "install rigkit[cluster]" before any work
    pending = cluster.Connecting(sched, lambda s: print(s, file=sys.stderr), preload=preload)
    ex._client = pending
    try:
        yield ex
    finally:
        pending.close()
