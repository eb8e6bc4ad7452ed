"""A batch's chunks of frames on a Dask distributed cluster (``--scheduler``, rigkit[cluster]).

(Some 500 lines: the connection, a local cluster's start, the path check, the executor and its
sweep are one contract with Dask, read together; the batch core is ``batch.py``.)

The batch core (``batch.py``) owns the work: ``run_chunk(config, jobs) -> rows`` fits a chunk of
frames and writes their outputs atomically, and its driver writes the manifest, the summary and
the progress from the rows it is handed. This module only moves chunks to Dask workers and rows
back (docs/scale.md):

- :func:`parse_scheduler` / :func:`connect`: ``tcp://HOST:PORT`` (a running ``dask scheduler``)
  or ``local[:N]`` (a ``LocalCluster`` of N single-threaded worker processes); the dashboard
  link is printed at start.
- :func:`check_paths`: every worker must see the inputs and the output folders (storage all
  workers share); one sentence naming the worker and the path, before any work.
- :class:`DaskExecutor`: submits chunks sized so a task lasts about ``target_s`` (measured from
  the first chunks), keeps a bounded number in flight (client memory stays flat however many
  frames), and yields each chunk's rows as it completes (``as_completed``).

Faults. A worker that dies loses only its in-flight chunks: the scheduler reruns them elsewhere
(up to ``distributed.scheduler.allowed-failures`` deaths per chunk, then ``KilledWorker``).
Dask's ``retries=`` covers a task that *raises*, not a lost worker, and a raising chunk here is
deterministic bad input, so it is not retried. A chunk may run twice (its worker was presumed
dead but finished): its outputs are the same bytes renamed atomically onto the same names, and
only one of the two results reaches the client, so the manifest gets each row once. A killed
worker leaves its temporary files (named with its host and pid, ``rigkit._atomic``); at the end
every worker host removes the dead processes' ones in the output folders (:func:`sweep`).
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import os
import re
import statistics
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import RigkitError

log = logging.getLogger("rigkit.cluster")
INSTALL = "pip install 'rigkit[cluster]'"
_LOCAL_RE = re.compile(r"^local(?::(\d+))?$")
_ADDR_RE = re.compile(r"^(tcp|tls)://([^\s:/]+|\[[0-9a-fA-F:]+\]):(\d{1,5})$")


def distributed():
    """The ``distributed`` module, or RigkitError saying to install rigkit[cluster]."""
    try:
        import distributed as dd
    except ImportError:
        raise RigkitError(
            f"--scheduler needs Dask distributed, which is not installed; install it with: "
            f"{INSTALL}"
        ) from None
    return dd


@dataclass(frozen=True)
class Scheduler:
    """A parsed ``--scheduler``: ``address`` of a running scheduler, or ``workers`` local
    worker processes (address None)."""

    address: str | None
    workers: int = 0

    def __str__(self) -> str:
        return self.address or f"local:{self.workers}"


def parse_scheduler(spec: str) -> Scheduler:
    """``tcp://HOST:PORT`` (or ``tls://``), ``local`` (one worker per core) or ``local:N``.
    Raises RigkitError in one sentence for anything else."""
    spec = str(spec).strip()
    m = _LOCAL_RE.match(spec)
    if m:
        n = int(m[1]) if m[1] else (os.cpu_count() or 1)
        if n < 1:
            raise RigkitError("--scheduler local:N needs N >= 1 worker processes")
        return Scheduler(None, n)
    m = _ADDR_RE.match(spec)
    if m and 0 < int(m[3]) < 65536:
        return Scheduler(spec)
    raise RigkitError(
        f"--scheduler {spec!r} is neither tcp://HOST:PORT (a running 'dask scheduler', port "
        "8786 by default) nor local[:N] (N worker processes on this machine)"
    )


def available() -> None:
    """Raise :func:`distributed`'s sentence when Dask distributed is not installed, without
    importing it (a second, in :class:`Connecting`'s thread)."""
    import importlib.util
    import sys

    if sys.modules.get("distributed", False) is None or not importlib.util.find_spec("distributed"):
        distributed()


@contextlib.contextmanager
def connect(spec: str | Scheduler, say: Callable[[str], None] = print, timeout: float = 30.0,
            preload: Sequence[str] = ()):  # fmt: skip
    """A ``distributed.Client`` for ``spec`` (:func:`parse_scheduler`), closed (and a local
    cluster shut down) when the block ends. ``say`` gets the dashboard line. Refuses in one
    sentence a scheduler it cannot reach or one with no worker after ``timeout`` seconds.
    preload: modules a local cluster's workers import as they start (rigkit's stage and
    OpenCV, numba, scipy with it), so the first task does not wait for them."""
    import dask

    dd = distributed()
    sched = spec if isinstance(spec, Scheduler) else parse_scheduler(spec)
    with contextlib.ExitStack() as stack:
        # Dask's batched comms keep their last 1,000 messages for debugging
        # (distributed.admin.low-level-log-length), and a chunk of jobs is a message: that
        # kept the jobs of a whole run in the client (and in a local cluster's scheduler, in
        # this process): +42 MiB at 100,000 tiny frames (docs/scale.md). Keep 16.
        stack.enter_context(dask.config.set({"distributed.admin.low-level-log-length": 16}))
        # A local cluster's workers run the frames as a plain run does (docs/scale.md,
        # "Start-up"): a nanny starts its worker with MALLOC_TRIM_THRESHOLD_=65536, which
        # turns off glibc's dynamic mmap threshold, so that every large numpy/OpenCV
        # temporary was mmapped and faulted in afresh (feature at 1080p 35-40 % slower), and
        # with OMP/MKL/OPENBLAS_NUM_THREADS=1, which a plain run on the same cores does not
        # have (a local:N run on N cores is N plain processes side by side). So no
        # pre-spawn environment at all, and no sampling profiler (every 10 ms it walks the
        # stacks of the thread that fits, under the GIL) unless the environment asks for it.
        stack.enter_context(dask.config.set({"distributed.nanny.pre-spawn-environ": {}}))
        if "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED" not in os.environ:
            stack.enter_context(dask.config.set({"distributed.worker.profile.enabled": False}))
        if sched.address is None:
            import importlib.util

            # the dashboard's bokeh app is attached once the workers are up (serve_dashboard):
            # importing it held up the workers' start by 0.7-1.5 s; without bokeh the
            # scheduler serves Dask's own "install bokeh" page, as it always did
            later = importlib.util.find_spec("bokeh") is not None
            cluster = stack.enter_context(
                dd.LocalCluster(
                    n_workers=sched.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # a free port: several runs may share a machine
                    scheduler_kwargs={"dashboard": False} if later else {},
                    silence_logs=logging.ERROR,
                    **({"preload": list(preload)} if preload else {}),
                )
            )
            client = stack.enter_context(dd.Client(cluster))
            if later:
                stack.callback(serve_dashboard(client).join, 5.0)
        else:
            try:
                client = stack.enter_context(dd.Client(sched.address, timeout=f"{timeout}s"))
            except (OSError, TimeoutError) as exc:
                raise RigkitError(
                    f"cannot reach the Dask scheduler at {sched.address} ({exc}); start one "
                    "with 'dask scheduler' and its workers with 'dask worker ADDRESS'"
                ) from None
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (TimeoutError, dd.TimeoutError):
            raise RigkitError(
                f"the Dask scheduler at {sched} has no worker after {timeout:g} s; start them "
                f"with 'dask worker {sched}'"
            ) from None
        say(f"Dask: {len(workers(client))} worker(s) at {sched}; dashboard {dashboard(client)}")
        yield client


class Connecting:
    """:func:`connect` in a thread, begun as the command starts, so that the client's own
    start (importing the stage, listing and pairing the frames, building the fitter, checking
    the outputs) overlaps the cluster's (a LocalCluster spawns its worker processes, which
    import Dask and the preloaded stage: seconds). ``result()`` waits for the client and
    raises what connecting raised; ``close()`` ends the connection (after waiting for it)."""

    def __init__(self, sched: Scheduler, say=print, timeout: float = 30.0, preload=()):
        import threading

        self._client, self._error = None, None
        self._up, self._done = threading.Event(), threading.Event()
        args = (sched, say, timeout, preload)
        self._thread = threading.Thread(target=self._run, args=args, daemon=True,
                                        name="rigkit-dask-connect")  # fmt: skip
        self._thread.start()

    def _run(self, *args) -> None:
        # the client is closed in the thread that opened it (Dask keeps it in a context var)
        try:
            with connect(*args) as client:
                self._client = client
                self._up.set()
                self._done.wait()
        except BaseException as exc:  # handed to the caller by result()
            self._error = exc
        finally:
            self._up.set()

    def result(self):
        self._up.wait()
        if self._error is not None:
            raise self._error
        return self._client

    def close(self) -> None:
        self._done.set()
        self._thread.join()


def serve_dashboard(client):
    """Attach Dask's dashboard (its bokeh app) to a local cluster's scheduler, which was
    started without it, in a thread: the scheduler lives in this process, and importing
    bokeh's dashboard takes 0.7 s of CPU on a quiet 2-core machine (1.5 s loaded), which held
    up the spawn of every worker while it came first (docs/scale.md, "Start-up"). The link
    printed at start is live once this is done, a second or so into the run. Returns the
    thread."""
    import threading

    def attach():
        try:
            from distributed.dashboard import scheduler as dash  # bokeh: the slow import
        except ImportError:
            return
        try:
            client.run_on_scheduler(_attach_dashboard, dash.connect)
        except Exception as exc:  # a closing run, or another Dask: the run goes on
            log.debug("the Dask dashboard could not be started: %s", exc)

    thread = threading.Thread(target=attach, daemon=True, name="rigkit-dask-dashboard")
    thread.start()
    return thread


def _attach_dashboard(connect, dask_scheduler=None) -> None:
    """On the scheduler's event loop: what ``Scheduler(dashboard=True)`` does at its start."""
    s = dask_scheduler
    connect(s.http_application, s.http_server, s, prefix="/")


def dashboard(client) -> str:
    """The dashboard's link, or why there is none (a scheduler started with --no-dashboard,
    or without bokeh, which rigkit[cluster] includes, serves none)."""
    if "dashboard" not in client.scheduler_info(n_workers=0).get("services", {}):
        return "none (the scheduler serves no dashboard: it needs bokeh, rigkit[cluster] has it)"
    return client.dashboard_link


def workers(client) -> dict:
    """{address: info} of the workers connected now."""
    return client.scheduler_info(n_workers=-1)["workers"]


def _probe(inputs: list[str], outputs: list[str]) -> list[str]:
    """On a worker: one sentence per input it cannot read or output folder it cannot write."""
    import socket

    host = socket.gethostname()
    bad = []
    for p in inputs:
        if not os.access(p, os.R_OK):
            what = "folder" if p.endswith(os.sep) else "input"
            bad.append(f"cannot see the {what} {p.rstrip(os.sep)} (on host {host})")
    for p in outputs:
        d = Path(p)
        while not d.exists() and d != d.parent:
            d = d.parent  # the stage creates missing folders: the nearest existing must be ours
        if not (d.is_dir() and os.access(d, os.W_OK | os.X_OK)):
            bad.append(f"cannot write the output folder {p} (on host {host})")
    return bad


def check_paths(client, inputs: Iterable, outputs: Iterable) -> None:
    """Refuse, before any work, a run whose inputs or output folders some worker cannot see.

    inputs: files or folders the workers read; outputs: folders they write. Paths must be
    absolute (a worker's working folder is not the client's). Raises RigkitError naming the
    first worker and path."""
    ins = sorted({_absolute(p) for p in inputs})
    outs = sorted({_absolute(p) for p in outputs})
    ins = [p + os.sep if Path(p).is_dir() else p for p in ins]
    for address, bad in sorted(client.run(_probe, ins, outs).items()):
        if bad:
            raise RigkitError(
                f"Dask worker {address} {bad[0]}: every worker must see the inputs and outputs "
                "on storage they share, at the same path (docs/scale.md)"
            )


def _absolute(p) -> str:
    p = Path(p)
    if not p.is_absolute():
        raise RigkitError(f"{p} is relative; a Dask worker needs absolute paths")
    return str(p)


def sweep(client, folders: Iterable) -> int:
    """Remove rigkit's temporary files of dead processes (a killed worker's) from ``folders``
    on every worker host and here; returns how many went. Live runs' files are never touched
    (``rigkit._atomic.stray_temporaries``)."""
    from .._atomic import remove_stray_temporaries

    def one(paths):
        return sum(len(remove_stray_temporaries(f)) for f in paths)

    folders = sorted({str(f) for f in folders})
    return one(folders) + sum(client.run(one, folders).values())


def _resolved(job):
    """``job`` with absolute paths (FrameJob holds them as the user gave them; a recording's
    frame is named, not a path, and stays as it is)."""
    from dataclasses import replace

    def absolute(paths: dict) -> dict:
        return {r: p if r == "recording" else os.path.abspath(p) for r, p in paths.items()}

    return replace(job, inputs=absolute(job.inputs), outputs=absolute(job.outputs))


def _timed(fn, config, jobs):
    """The task: ``fn(config, jobs)`` and its wall time, so the client can size the chunks."""
    t0 = time.perf_counter()
    rows = fn(config, jobs)
    return rows, time.perf_counter() - t0


class DaskExecutor:
    """Runs ``fn(config, chunk) -> rows`` over chunks of ``jobs`` on a Dask client and yields
    the rows as chunks complete (completion order, not job order).

    chunk: frames per task, or None to size them so a task lasts about ``target_s`` seconds,
    from the median time per frame of the last chunks (starting at ``first`` frames, never
    more than a worker's fair share: at least ``spread`` chunks per worker, nor more than
    ``max_frames``). in_flight: chunks submitted per worker at a time; with ``max_frames``
    it bounds the client's memory. ``stats`` after the
    run: chunks, and the last 256 chunks' sizes and seconds."""

    def __init__(
        self,
        client,
        chunk: int | None = None,
        target_s: float = 1.0,
        first: int = 2,
        spread: int = 4,
        in_flight: int = 3,
        max_frames: int = 64,
    ):
        if chunk is not None and chunk < 1:
            raise RigkitError("--chunk-frames N needs N >= 1")
        self._client, self.chunk, self.target_s = client, chunk, target_s
        self.first, self.spread, self.in_flight = first, spread, in_flight
        # a chunk's jobs and rows travel whole: at most this many frames a task keeps the
        # client's messages in flight, and its memory, the same size from 1,000 frames to
        # 100,000; 256 let the chunks of tiny frames grow past what 1,000 frames give them
        # (a quarter of a worker's share), +3.3 MiB at 30,000 frames against +2.1 with 64
        # (docs/scale.md, "The client's memory"). 64 frames of 1 ms are still 10x a task's
        # few ms of overhead; real frames (0.3 s) make 1-s tasks of a few frames anyway.
        self.max_frames = max_frames
        # the last chunks' sizes and seconds (a run of 100,000 tiny frames makes thousands)
        self.stats: dict = {"chunks": 0, "sizes": deque(maxlen=256), "seconds": deque(maxlen=256)}
        self.task_s = target_s  # this run's: a stage's jobs may ask for longer tasks

    @property
    def client(self):
        """The Dask client (waited for, when it is still :class:`Connecting`)."""
        if isinstance(self._client, Connecting):
            self._client = self._client.result()
        return self._client

    def ready(self) -> None:
        """Wait for the connection, and raise its error, before a stage opens its batch (so
        an unreachable scheduler leaves no manifest behind)."""
        self.client  # noqa: B018

    def chunk_size(self, remaining: int, n_workers: int, per_frame_s: float | None) -> int:
        """Frames for the next task: ``target_s`` worth at the measured ``per_frame_s``, capped
        so the ``remaining`` frames still make ``spread`` chunks per worker."""
        if self.chunk is not None:
            return self.chunk
        if per_frame_s is None:
            size = self.first
        else:
            size = math.ceil(self.task_s / max(per_frame_s, 1e-6))
        fair = math.ceil(remaining / max(1, n_workers * self.spread))
        return max(1, min(size, fair, self.max_frames))

    def __call__(self, config, jobs: Sequence) -> Iterator[dict]:
        """The stages' executor (``fit_frames(..., executor=)``): ``batch.run_chunk`` over
        ``jobs`` on the workers, after :func:`check_paths`. The tasks get absolute paths (a
        worker's working folder is not the client's); the rows come back with the paths as
        the client gave them, and the killed workers' temporaries are swept at the end."""
        from .batch import run_chunk

        folders = getattr(jobs, "folders", None)  # (inputs, outputs), known to the stage
        if folders is None:  # one pass over the jobs for their folders (a set of a few)
            if next(iter(jobs), None) is None:
                return
            folders = (
                {os.path.dirname(os.path.abspath(p)) for j in jobs for p in j.files()},
                {os.path.dirname(os.path.abspath(p)) for j in jobs for p in j.outputs.values()},
            )
        check_paths(self.client, *folders)
        # a recording's task seeks first (~0.3 s): its jobs ask for longer tasks (task_s)
        self.task_s = max(self.target_s, getattr(jobs, "task_s", 0.0))
        given: dict = {}  # stem -> the job as given, for the chunks in flight

        def prepare(part):
            given.update((j.stem, j) for j in part)
            return [_resolved(j) for j in part]

        rows = self.map(run_chunk, config, jobs, prepare)
        try:
            for row in rows:
                job = given.pop(row["frame"])
                row["inputs"] = dict(job.inputs)
                for role, o in row["outputs"].items():
                    o["path"] = job.outputs[role]
                yield row
        finally:
            rows.close()  # the driver stopped (--on-error stop): cancel the chunks in flight
            outs = folders[1]
            try:
                sweep(self.client, outs)
            except Exception as exc:  # best effort: must not hide why the run ended
                where = ", ".join(sorted(outs))
                log.warning("could not sweep the workers' temporary files (%s); a later run "
                            "into %s removes them", exc, where)  # fmt: skip

    def map(self, fn: Callable, config, jobs, prepare: Callable | None = None):
        """``fn(config, chunk)`` over chunks of ``jobs`` (any iterable with a length, read
        once, in order: never held whole); yields their rows as chunks complete. prepare:
        ``prepare(chunk) -> chunk`` just before it is submitted."""
        dd = distributed()
        n_workers = max(1, len(workers(self.client)))
        bound = n_workers * self.in_flight
        futures = dd.as_completed()
        pending: set = set()
        spans: dict = {}  # key -> (start, stop) of jobs, for the message of a lost chunk
        # seconds a frame of the last chunks: their median, so a worker's first chunk (numba's
        # load, the fitter's build: seconds) does not hold the chunks small for long
        recent: deque = deque(maxlen=8)
        total, source = len(jobs), iter(jobs)
        start = 0

        def submit():
            nonlocal start, total
            est = statistics.median(recent) if recent else None
            size = self.chunk_size(total - start, n_workers, est)
            part = list(itertools.islice(source, size))
            if not part:  # fewer jobs than their length said
                total = start
                return
            part = prepare(part) if prepare else part
            fut = self.client.submit(_timed, fn, config, part, pure=False, retries=0)
            spans[fut.key] = (start, start + len(part))
            start += len(part)
            pending.add(fut)
            futures.add(fut)

        try:
            while start < total and len(pending) < bound:
                submit()
            for fut in futures:
                pending.discard(fut)
                span = spans.pop(fut.key)
                rows, seconds = _result(dd, fut, span, total)
                fut.release()
                recent.append(seconds / max(1, span[1] - span[0]))
                self.stats["chunks"] += 1
                self.stats["sizes"].append(span[1] - span[0])
                self.stats["seconds"].append(seconds)
                while start < total and len(pending) < bound:
                    submit()
                yield from rows
        finally:
            for fut in pending:  # an error or an interrupted driver: stop the rest
                fut.cancel()


def _result(dd, fut, span, total: int):
    try:
        return fut.result()
    except dd.KilledWorker as exc:
        raise RigkitError(
            f"the Dask workers running frames {span[0] + 1}-{span[1]} of {total} died more "
            f"than {_allowed()} times ({exc}); look at the workers' logs (out of memory?)"
        ) from None


def _allowed() -> int:
    import dask

    return int(dask.config.get("distributed.scheduler.allowed-failures"))
