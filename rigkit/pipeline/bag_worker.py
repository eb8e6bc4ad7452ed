"""A recording's frames on a cluster (``rigkit fit --bag ... --scheduler``, issue 16).

The client plays the recording once, reading only the frames' times and numbers
(``Recording.frames(decode=False)``), to pair each mono frame with a recorded frame
(``fit_recording``: the same ``assign_nearest`` as a plain run), and sends each frame's
number, time and seek position with its job (``FrameJob.source``). A task is a chunk of
consecutive frames: :meth:`BagWorker.run_chunk` seeks the recording (opened once a worker) to a
little before the chunk's first frame (``Recording.frames(start_ms=)``), plays on, aligning
as a plain run does, and fits each frame it was sent when it comes by, recognised by its
number and time. A seek that lands past the first frame (the recording's clock and its
positions differ) plays again from the start; a frame that never comes is a failed frame.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from ..errors import RigkitError, given_by
from .batch import FrameJob, commit, failed_row
from .fit_worker import FitWorker

SKIPPED = "skipped"  # a row's status for a frame whose depth holds nothing: no manifest row


def seek_ms(t: float, t_first: float, period_ms: float) -> float:
    """Where to seek for a frame at time ``t`` of a recording whose first frame played at
    ``t_first`` (ms): that far in, less a margin of three frame periods and 0.1 s, so the
    colour frame and the depth frames around it are played again as the whole pass saw them."""
    return max(0.0, float(t - t_first) - 3 * period_ms - 100.0)


def play_params(bag, topics, align: str, rig, direct: bool, depth_skew: float) -> dict:
    """What a worker needs to play the recording as the client did (``params["play"]``)."""
    from pathlib import Path

    return {"path": str(Path(bag).resolve()), "topics": topics, "align": align, "rig": rig,
            "direct": bool(direct), "depth_skew": float(depth_skew)}  # fmt: skip


def check_seekable(rec) -> None:
    """Refuse, in one sentence, a recording the workers cannot seek in (a ROS bag)."""
    from ..io.realsense import Recording

    if not isinstance(rec, Recording):
        raise RigkitError(
            f"--scheduler takes a librealsense recording (.bag or .db3), which its workers seek "
            f"in; {rec.path.name} is a ROS bag, played on one machine: run without --scheduler"
        )


class Planned:
    """A recording's jobs as the client pairs them, handed to the executor while the pairing
    still plays (the pass reads the whole recording: about 14 ms a frame, which the workers
    would otherwise wait for). ``len``: the mono frames, a bound (as the plain run's progress
    bar has); ``folders``: (input folders, output folders) for the executor's path check,
    known before the pass. Keeps every (job, skew) it yields, and those ``--resume`` skips.
    ``task_s``: the seconds of work a task should hold, so that its seek (0.2 to 0.4 s) and
    the frames it plays before its own cost a few percent (docs/scale.md, "Recordings")."""

    task_s = 10.0

    def __init__(self, planned, n: int, folders, is_done):
        self._planned, self._n, self.folders, self._is_done = planned, n, folders, is_done
        self.seen: list = []

    def __len__(self) -> int:
        return self._n

    def __iter__(self):
        for job, skew in self._planned:
            self.seen.append((job, skew))
            if not self._is_done(job):
                yield job


def on_cluster(executor, batch, config, planned: Planned, jobs: list, skews: list, progress):
    """Run a recording's ``planned`` jobs (paired on the client, as they are paired) through
    ``executor`` into ``batch``; the frames a worker found without depth are dropped as a
    plain run drops them (a warning, no row). Fills ``jobs`` and ``skews`` with those kept, as
    the plain run's are; returns the batch's summary."""
    import logging

    log = logging.getLogger("rigkit.fit")
    planned._is_done = batch.is_done
    empty: set = set()

    def kept(rows):
        for r in rows:
            if r["status"] == SKIPPED:
                empty.add(r["frame"])
                log.warning("%s", r["reason"])
                continue
            yield r

    what = config.params.get("method") or ""
    rows = kept(executor(config, planned))
    summary = batch.consume(rows, progress, f"fit {what} --bag", len(planned))
    for job, skew in planned.seen:
        if job.stem not in empty:
            jobs.append(job)
            skews.append(skew)
    return summary


def skipped_row(job: FrameJob, where: str) -> dict:
    """The row a worker returns for a frame that holds no valid depth: the plain run skips it
    (a warning, no manifest row), so the client drops this row the same way."""
    reason = f"{where} holds no valid depth; skipped"
    return {"frame": job.stem, "status": SKIPPED, "reason": reason, "inputs": {}, "outputs": {}}


class BagWorker(FitWorker):
    """The fit worker of a recording's chunks: ``run_chunk(jobs)`` plays the recording's
    range of those jobs once (see the module docstring)."""

    def run_chunk(self, jobs) -> list[dict]:
        todo = deque(jobs)
        rows: list[dict] = []
        seek = todo[0].source["seek_ms"] if todo else 0.0
        while todo:
            overshot = self._play(todo, seek, rows)
            if todo and overshot and seek > 0:
                seek = 0.0  # the seek landed past the frame: play from the start
                continue
            digest = self.config.digest
            for job in todo:
                why = RigkitError(
                    f"--bag {self.config.params['play']['path']}: frame {job.source['frame']} "
                    "was not played again by a worker (the recording may be damaged)"
                )
                rows.append(failed_row(job, digest, why, time.perf_counter()))
            todo.clear()
        return rows

    def _play(self, todo: deque, seek: float, rows: list) -> bool:
        """Play from ``seek`` ms, fitting the jobs of ``todo`` in order as their frames come;
        True when a frame later than the next wanted one came first (the seek overshot)."""
        from ..fit.align import depth_aligner
        from ..io.realsense import open_recording

        play, p = self.config.params["play"], self.config.params
        if getattr(self, "_rec", None) is None:  # opened once a worker: its streams, calibration
            with given_by("--bag"):
                self._rec = open_recording(play["path"], topics=play["topics"])
        frames = self._rec.frames(
            align=play["align"], rig=play["rig"], color=not play["direct"],
            max_skew_ms=play["depth_skew"], max_depth=p["max_depth"], aligner=depth_aligner(),
            start_ms=seek,
        )  # fmt: skip
        try:
            for fr in frames:
                if fr.timestamp > todo[0].source["t"]:
                    return True  # past the next frame wanted without playing it
                while todo and (fr.frame_number, fr.timestamp) == (
                    todo[0].source["frame"], todo[0].source["t"]
                ):  # fmt: skip
                    rows.append(self._one(todo.popleft(), fr, play["direct"]))
                if not todo:
                    return False
        finally:
            frames.close()
        return False

    def _one(self, job: FrameJob, fr, direct: bool) -> dict:
        """One recorded frame fitted and written, as ``fit_recording`` does it locally."""
        if not fr.aligned and not direct:
            raise RigkitError("--bag-align none leaves depth unaligned; fitting needs it aligned")
        if not np.isfinite(fr.depth).any():  # a RealSense's first frames can be empty
            return skipped_row(job, job.inputs["recording"])
        color = None if direct else fr.color
        prep = self.prepare(job, lambda: (_mono(job.inputs["image"]), color, fr.depth))
        return prep if isinstance(prep, dict) else commit(prep, self.config.digest)


def _mono(path: str):
    from .. import io

    with given_by("--image"):
        return io.read_image(path)
