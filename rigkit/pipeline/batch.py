"""The one batch core of ``fit_frames``, ``fit_recording`` and ``stereo_frames``.

(Some 450 lines: the job, the worker seam and the driver are one contract, read together; the
manifest's reader is ``manifest.py``, the stages' workers live beside their stages.)

A batch is a list of frame jobs run by a per-frame worker, whose manifest rows a driver
consumes (docs/reliability.md, "Keep-going, manifest, resume"; the manifest's format is in
docs/formats.md).

- :class:`FrameJob`: one frame as plain picklable data: its stem, its input paths by role
  (``image``, ``depth``, ``color``; ``left``, ``right``) and its output paths by role
  (``depth``, ``depth_camera``, ``support``, ``support_color``, ``preview``; ``disparity``,
  ``cloud``).
- :class:`BatchConfig`: what builds the worker, picklable: the stage (``"fit"`` or
  ``"stereo"``), its parameters (method name, options, the fitter's Rig, scales, max_depth,
  max_pixels, ...) and ``digest``, the configuration hash (:func:`config_hash`: sha256 of the
  canonical JSON of everything that changes the outputs, never the frame list).
- The worker (``build_worker(config)``: ``fit_worker.FitWorker`` or ``stereo.StereoWorker``) reads,
  checks, fits and writes the outputs of one frame together (``atomic_paths``), and returns
  its manifest row: ``worker.process(job) -> row``. A ``RigkitError`` of the frame (a corrupt
  or cut file, all-zero depth, wrong sizes, a blank pair) becomes a failed row with its
  sentence; a full disk (``DiskFullError``) and any other exception propagate.
- :class:`Batch`: the driver. It alone writes ``manifest.jsonl``: one JSON line per frame,
  appended and flushed as each row arrives, so a SIGKILL loses at most the rows in flight. It
  applies ``--resume`` (frames whose row is ok under the same digest and whose outputs all
  exist with their recorded sizes are not redone), removes rigkit's own stray temporary files
  of dead runs, and applies ``--on-error``: ``stop`` raises the first failure's sentence,
  ``skip`` counts it, names it and goes on.

Executor seam (for a distributed engine such as Dask, issue 16)::

    config, jobs, batch = plan                      # built by a stage on the client
    todo = batch.todo(jobs)                         # resume applied; temporaries removed
    for chunk in chunks(todo):                      # ~1 s of work each
        future = client.submit(run_chunk, config, chunk)
    rows = (row for f in as_completed(futures) for row in f.result())
    summary = batch.consume(rows, total=len(todo))  # manifest, on_error, counts

:func:`run_chunk` ``(config, jobs) -> list[row]`` is module-level and takes picklable
arguments only; its worker is built once per process and cached by ``config.digest``
(:func:`worker_for`), so numba compilation, rectification maps and the fitter's caches are
paid once per process, not per task. Rows may arrive in any order: the manifest is keyed by
``frame``, and ``consume`` neither needs nor keeps them in order. Locally, :func:`local_rows`
runs the jobs in this process, in order, lazily (so ``--on-error stop`` stops at once).

Memory stays flat: nothing keeps a row after it is written; the summary keeps counts and the
failed frames' stems.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .._atomic import atomic_paths, remove_stray_temporaries
from ..errors import DiskFullError, RigkitError
from .manifest import MANIFEST, DoneFrames, complete_frames, read_manifest  # noqa: F401

log = logging.getLogger("rigkit.batch")

ON_ERROR = ("stop", "skip")
MAX_REASONS = 20  # failures whose sentence the summary keeps (the manifest has them all)
EXIT_FAILED_FRAMES = 3  # the CLI's exit code when --on-error skip left frames failed


@dataclass(frozen=True)
class FrameJob:
    """One frame of a batch: ``stem``, ``inputs`` {role: path} and ``outputs`` {role: path},
    all plain strings, so a job pickles small and reads the same on every machine.

    source: where a worker finds a frame that is not a file of its own, or None: a
    recording's frame is ``{"recording": absolute path, "frame": its number, "t": its time
    (ms), "seek_ms": where to seek}``, decided on the client (``inputs["recording"]`` then
    names it, "NAME frame N", for the manifest and the messages)."""

    stem: str
    inputs: dict[str, str]
    outputs: dict[str, str]
    source: dict | None = None

    def files(self) -> list[str]:
        """The files this job reads (a recording's frame: the recording)."""
        paths = [p for role, p in self.inputs.items() if role != "recording"]
        return paths + ([self.source["recording"]] if self.source else [])


class JobList(Sequence):
    """``n`` frame jobs, each built by ``make(i)`` when asked: a batch of 100,000 frames holds
    its pairing (``io.pairing.Frames``, a few bytes a frame), never 100,000 FrameJobs."""

    def __init__(self, n: int, make: Callable[[int], FrameJob]):
        self._n, self._make = n, make

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self._make(k) for k in range(*i.indices(self._n))]
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(i)
        return self._make(i)

    def __iter__(self):
        return (self._make(i) for i in range(self._n))


class Pending:
    """The jobs of a batch that ``--resume`` did not find complete: iterable (lazily, again
    each time) with a known length, for the executor and the progress bar."""

    def __init__(self, jobs: Iterable[FrameJob], done, n: int):
        self._jobs, self._done, self._n = jobs, done, n

    def __len__(self) -> int:
        return self._n

    def __iter__(self):
        return (j for j in self._jobs if j.stem not in self._done)


@dataclass(frozen=True)
class BatchConfig:
    """What a worker is built from: ``stage`` ("fit" | "stereo"), ``params`` (picklable: see
    ``fit.FitWorker`` / ``stereo.StereoWorker``) and ``digest``, the configuration hash."""

    stage: str
    params: dict
    digest: str


def canonical_json(value) -> str:
    """``value`` as JSON with sorted keys and no spaces (numpy values made plain)."""
    from .record import to_plain

    return json.dumps(to_plain(value), sort_keys=True, separators=(",", ":"), default=str)


def config_hash(fields: dict) -> str:
    """sha256 (hex) of the canonical JSON of ``fields``: everything that changes a batch's
    outputs (method, resolved options, rig, scales, max_depth, which outputs), never the frame
    list, so a resumed run with more frames keeps its hash."""
    return hashlib.sha256(canonical_json(fields).encode()).hexdigest()


def file_digest(path) -> str | None:
    """sha256 of a file's bytes (a rig file's contents for the hash), None for None."""
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def rig_fields(rig) -> dict | None:
    """A Rig as plain data for the hash: its file form plus which camera plays which role."""
    if rig is None:
        return None
    return {"rig": rig.to_dict(), "roles": dict(getattr(rig, "roles", {}) or {})}


def manifest_path(out, many: bool) -> Path:
    """Where a batch's manifest goes: ``OUT/manifest.jsonl`` in an output folder, and
    ``NAME.manifest.jsonl`` beside a single output file ``NAME.EXT`` (docs/formats.md)."""
    p = Path(out)
    if many or p.is_dir() or not p.suffix:
        return p / MANIFEST
    return p.with_name(p.stem + "." + MANIFEST)


# -- the worker side ------------------------------------------------------------------------


def build_worker(config: BatchConfig, **prebuilt):
    """The per-frame worker of ``config.stage``; ``prebuilt`` hands objects already built on
    this process to it (the fitter) instead of building them again."""
    if config.stage == "fit" and config.params.get("play"):
        from .bag_worker import BagWorker

        return BagWorker(config, **prebuilt)
    if config.stage == "fit":
        from .fit_worker import FitWorker

        return FitWorker(config, **prebuilt)
    if config.stage == "stereo":
        from .stereo import StereoWorker

        return StereoWorker(config, **prebuilt)
    raise ValueError(f"config.stage must be 'fit' or 'stereo', got {config.stage!r}")


_WORKERS: dict[str, object] = {}


def worker_for(config: BatchConfig):
    """This process's worker for ``config``, built on first use and kept (one per digest)."""
    w = _WORKERS.get(config.digest)
    if w is None:
        if len(_WORKERS) >= 4:  # a long-lived process that saw many configurations
            _WORKERS.clear()
        w = _WORKERS[config.digest] = build_worker(config)
    return w


def run_chunk(config: BatchConfig, jobs: Sequence[FrameJob]) -> list[dict]:
    """Run ``jobs`` with this process's worker for ``config``; their manifest rows, in the
    jobs' order. The task of a distributed executor: picklable in, small rows out. A worker
    that reads its frames from one source for the whole chunk (a recording: one open and
    seek a chunk) has its own ``run_chunk(jobs)``."""
    worker = worker_for(config)
    chunk = getattr(worker, "run_chunk", None)
    if chunk is not None:
        return chunk(jobs)
    return [worker.process(job) for job in jobs]


def local_rows(worker, jobs: Iterable[FrameJob]) -> Iterator[dict]:
    """The local executor: each job run in this process, in order, as the driver asks."""
    for job in jobs:
        yield worker.process(job)


@dataclass
class Prepared:
    """A frame fitted and checked, its outputs not yet written: ``writes`` [(path, fn)],
    ``fn(tmp_path)`` writing one file; ``stale``: files to remove once committed (a depth
    map's old camera record when the new one has none)."""

    job: FrameJob
    writes: list[tuple[str, Callable]]
    metrics: dict
    t0: float
    stale: list[str] = field(default_factory=list)


def row(job: FrameJob, digest: str, status: str, reason=None, sizes=None, metrics=None) -> dict:
    """One manifest row (docs/formats.md, "manifest.jsonl")."""
    outputs = {
        role: {"path": path, "bytes": (sizes or {}).get(path)} for role, path in job.outputs.items()
    }
    return {
        "frame": job.stem,
        "status": status,
        "reason": reason,
        "inputs": dict(job.inputs),
        "outputs": outputs,
        **(metrics or {}),
        "config": digest,
    }


def commit(prep: Prepared, digest: str, flags: dict[str, str] | None = None) -> dict:
    """Write every output of a prepared frame together (``atomic_paths``): its ok row, or a
    failed row when a write fails (the old files are then left as they were). A full disk
    raises (DiskFullError): no later frame could be written, so the batch stops.

    flags: {output role: the flag that named it} (``--out``, ``--preview``, ...): a failed
    write's sentence starts with it, as every input's does (``given_by``)."""
    paths = [p for p, _ in prep.writes]
    flag_of = {p: (flags or {}).get(r) for r, p in prep.job.outputs.items()}
    writing = None  # the output being written, for the flag (atomic_paths names its path)
    try:
        with atomic_paths(paths) as tmps:
            for (path, fn), tmp in zip(prep.writes, tmps, strict=True):
                writing = path
                if fn(tmp) is False:
                    raise RigkitError(f"could not write {path}")
            writing = None
    except RigkitError as exc:
        flag, msg = flag_of.get(writing), str(exc)
        if flag and not msg.startswith("--"):
            exc = type(exc)(f"{flag}: {msg}")
        if isinstance(exc, DiskFullError):
            raise exc from None
        return failed_row(prep.job, digest, exc, prep.t0)
    for p in prep.stale:
        if os.path.isfile(p):
            os.unlink(p)
    sizes = {p: os.path.getsize(p) for p in paths}
    metrics = {**prep.metrics, "seconds": round(time.perf_counter() - prep.t0, 4)}
    return row(prep.job, digest, "ok", None, sizes, metrics)


def failed_row(job: FrameJob, digest: str, exc: Exception, t0: float) -> dict:
    seconds = round(time.perf_counter() - t0, 4)
    return row(job, digest, "failed", str(exc), None, {"coverage": None, "seconds": seconds})


# -- the driver -----------------------------------------------------------------------------


@dataclass
class BatchSummary:
    """What a batch did: frames ``ok`` (written now), ``resumed`` (left as a manifest said
    they were complete), ``failed`` (stems, in the order they failed) and the manifest."""

    manifest: Path
    ok: int = 0
    resumed: int = 0
    failed: list[str] = field(default_factory=list)
    removed: list[Path] = field(default_factory=list)  # stray temporaries of killed runs
    reasons: dict[str, str] = field(default_factory=dict)  # stem -> sentence, first failures

    @property
    def done(self) -> int:
        return self.ok + self.resumed


class Batch:
    """The driver of one batch: the manifest, ``--resume``, ``--on-error`` and the counts.

    config: the batch's BatchConfig (its digest goes into every row). manifest: the path of
    ``manifest.jsonl``. on_error: "stop" (the first failed frame raises its RigkitError; the
    manifest keeps what was done) or "skip" (it is counted, named in the summary and the
    batch goes on). resume: keep the manifest and skip the frames it shows complete.
    folders: the output folders, where rigkit's own stray temporaries of dead runs are
    removed at start. ``start()`` opens it; then ``todo(jobs)`` / ``is_done(job)`` and
    ``consume(rows)`` or ``add(row)``; ``close()`` ends it (``with Batch(...) as b``)."""

    def __init__(self, config: BatchConfig, manifest, on_error: str = "stop",
                 resume: bool = False, folders: Iterable = ()):  # fmt: skip
        if on_error not in ON_ERROR:
            raise ValueError(f"on_error must be 'stop' or 'skip', got {on_error!r}")
        self.config = config
        self.on_error = on_error
        self.resume = resume
        self.folders = sorted({Path(f) for f in folders} | {Path(manifest).parent}, key=str)
        self.summary = BatchSummary(Path(manifest))
        self._done: DoneFrames = DoneFrames(())
        self._file = None

    def __enter__(self) -> Batch:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        path = self.summary.manifest
        for folder in self.folders:
            self.summary.removed += remove_stray_temporaries(folder)
        if self.resume and path.is_file():
            self._done = complete_frames(path, self.config.digest)
        path.parent.mkdir(parents=True, exist_ok=True)
        # a new run starts a new manifest; a resumed one appends to the one it read
        self._file = open(path, "a" if self.resume else "w", encoding="utf-8")  # noqa: SIM115

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def is_done(self, job: FrameJob) -> bool:
        """True when ``--resume`` found this frame complete (counted as resumed)."""
        if job.stem in self._done:
            self.summary.resumed += 1
            return True
        return False

    def todo(self, jobs: Sequence[FrameJob]):
        """The jobs not already complete: ``jobs`` itself when nothing is, else a lazy
        :class:`Pending` view (counted once here, for the summary and the progress bar)."""
        if not len(self._done):
            return jobs
        n_done = sum(1 for j in jobs if j.stem in self._done)
        self.summary.resumed += n_done
        return Pending(jobs, self._done, len(jobs) - n_done)

    def add(self, r: dict) -> None:
        """Write one row to the manifest (flushed), count it, apply ``on_error``."""
        self._file.write(json.dumps(r, separators=(",", ":")) + "\n")
        self._file.flush()
        if r["status"] == "ok":
            self.summary.ok += 1
            return
        self.summary.failed.append(r["frame"])
        if len(self.summary.reasons) < MAX_REASONS:
            self.summary.reasons[r["frame"]] = r["reason"]
        if self.on_error == "stop":
            raise RigkitError(r["reason"])
        log.warning("frame %s failed: %s", r["frame"], r["reason"])

    def consume(self, rows: Iterable[dict], progress=None, desc: str = "", total=None):
        """``add`` every row of ``rows`` (an executor's), through ``progress`` (a bar)."""
        it = progress(rows, desc=desc, total=total) if progress else rows
        try:
            for r in it:
                self.add(r)
        finally:
            close = getattr(rows, "close", None)
            if close:  # a lazy executor stops with the driver
                close()
        return self.summary


def ready(executor) -> None:
    """Let an executor finish connecting (``executor.ready()``, a cluster's client), and raise
    why it cannot, before a batch opens its manifest."""
    wait = getattr(executor, "ready", None)
    if wait is not None:
        wait()


def run_batch(config: BatchConfig, jobs: Sequence[FrameJob], manifest, on_error="stop",
              resume=False, progress=None, executor=None, **prebuilt) -> BatchSummary:  # fmt: skip
    """Run ``jobs`` through a :class:`Batch` writing ``manifest``; its summary.

    executor: ``executor(config, jobs) -> iterable of rows`` (any order), e.g. chunks of
    :func:`run_chunk` on a cluster; None runs them here, in order (:func:`local_rows`), with a
    worker given ``prebuilt`` (the stage's fitter or stereo pipeline, already built)."""
    folders = {Path(p).parent for j in list(jobs[:1]) for p in j.outputs.values()}
    ready(executor)
    with Batch(config, manifest, on_error, resume, folders) as batch:
        todo = batch.todo(jobs)
        what = config.params.get("method") or config.params.get("preset") or ""
        if executor is None:
            rows = local_rows(build_worker(config, **prebuilt), todo)
        else:
            rows = executor(config, todo)
        return batch.consume(rows, progress, f"{config.stage} {what}", len(todo))


class Outputs(Sequence):
    """The files a batch holds for its frames (``FitRun.written``): computed from the jobs
    and the failed stems, so the summary keeps no per-frame list of its own."""

    def __init__(self, jobs: Sequence[FrameJob], roles: Sequence[str], failed: Iterable[str]):
        self._jobs, self._roles, self._failed = jobs, tuple(roles), set(failed)

    def __iter__(self):
        for j in self._jobs:
            if j.stem not in self._failed:
                for role in self._roles:
                    if role in j.outputs:
                        yield Path(j.outputs[role])

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def __getitem__(self, i):
        items = list(self)
        return items[i]

    def __eq__(self, other) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return f"Outputs({list(self)!r})"
