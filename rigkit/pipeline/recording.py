"""``fit_recording``: a depth-fitting method over mono images paired with a RealSense recording.

The stage behind ``rigkit fit --bag``. Two time windows govern the pairing, each with its own
argument and a message that names the nearest miss:
  max_skew    mono frame <-> the recorded frame it gets (its colour frame; default 50 ms).
  depth_skew  recorded colour frame <-> the depth frame paired with it (default: one frame
              period of the recording, so 166.7 ms at 6 fps).
The straight route (reproject from the depth camera, no colour played) pairs a mono frame with
a depth frame directly, within the sum of the two: the same budget as through a colour frame.
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..errors import RigkitError, given_by
from ..io.realsense_frames import MAX_DEPTH_M
from ..rig import Rig
from .bag_worker import Planned, check_seekable, on_cluster, play_params
from .batch import (
    Batch,
    FrameJob,
    Outputs,
    build_worker,
    commit,
    failed_row,
    manifest_path,
    ready,
)
from .fit import (
    FitRun,
    _no_bar,
    calibration_frames,
    check_needs,
    fit_config,
    fit_outputs,
    load_rig,
    log,
    make_fitter,
    manifest_routes,
    rig_source,
    self_calibrate,
)
from .outputs import DEPTH_EXTS, check_outputs
from .record import record_path, to_plain, write_record


def mono_times(image) -> tuple[list[Path], list[float] | None]:
    """The mono images of ``image`` (a file, folder or glob) and their capture times in ms
    (timestamps.csv or numeric names; None for a single image without one)."""
    from .. import io
    from ..io.realsense_frames import read_timestamps

    with given_by("--image"):
        monos = io.list_files(image, io.images.IMAGE_EXTS)
        times = read_timestamps(monos, image)
    if times is None and len(monos) > 1:
        raise RigkitError(
            f"the mono images in {image} carry no timestamps: add timestamps.csv "
            "(columns file,timestamp_ms, as 'rigkit capture' writes) or name them by their "
            "time in milliseconds (at least 4 digits, no leading zero)"
        )
    return monos, times


def recording_frames(image, bag, max_frames: int, max_skew: float, max_depth=MAX_DEPTH_M):
    """(frames [(mono, colour, depth)], the recording's factory RealSense colour camera or
    None) from mono images paired with a recording: the first ``max_frames`` pairs that hold
    depth, within ``max_skew`` ms. For self-calibration (``rigkit selfcal --bag``, ``auto``)."""
    from .. import io
    from ..fit.align import depth_aligner
    from ..io.realsense import open_recording
    from ..io.realsense_frames import assign_nearest

    monos, times = mono_times(image)
    frames = []
    with given_by("--bag"):
        opened = open_recording(bag)
    with opened as rec:
        try:
            factory = rec.rig()["realsense"]
        except RigkitError:  # no colour stream, or its calibration is missing
            factory = None
        it = rec.frames(align="auto", max_depth=max_depth, aligner=depth_aligner())
        try:
            if times is None:
                first = next(it, None)
                pairs = [] if first is None else [(0, first, 0.0)]
                order = [0]
            else:
                order = sorted(range(len(monos)), key=lambda i: times[i])
                pairs = assign_nearest(
                    [times[i] for i in order], it, lambda f: f.timestamp, max_skew
                )
            for k, fr, _ in pairs:
                if not np.isfinite(fr.depth).any():
                    continue  # a RealSense's first frames can be empty
                with given_by("--image"):
                    frames.append((io.read_image(monos[order[k]]), fr.color, fr.depth))
                if len(frames) >= max_frames:
                    break
        finally:
            it.close()
    if not frames:
        raise RigkitError(
            f"no mono frame of {image} paired with a frame of {bag} that has depth (within "
            f"{max_skew:g} ms)"
        )
    return frames, factory


def fit_recording(
    method,
    image,
    bag,
    out,
    *,
    rig=None,
    mono: str = "mono",
    realsense: str = "realsense",
    options: dict | None = None,
    intrinsics: dict | None = None,
    align: str = "auto",
    topics: dict | None = None,
    max_skew: float = 50.0,
    depth_skew: float | None = None,
    time_offset: float = 0.0,
    max_depth: float | None = MAX_DEPTH_M,
    out_depth_scale: float = 0.001,
    support=None,
    preview=None,
    on_error: str = "stop",
    resume: bool = False,
    executor=None,
    progress=_no_bar,
) -> FitRun:
    """Fit depth for each mono image from the recorded frame nearest in time.

    image: mono images (a file, folder or glob) with their times (timestamps.csv beside them,
    or files named by their time in ms; one image may have none: it takes the first frame).
    bag: a librealsense (.db3/.bag) or ROS recording (``rigkit.io.realsense.open_recording``;
    topics: {kind: topic} for ROS bags). align: "auto" | "rs" | "rigkit" | "none", how depth
    reaches the mono camera (:func:`bag_route`). max_skew / depth_skew / time_offset: ms (see
    the module docstring). The other arguments are those of ``fit_frames``; ``auto`` without
    a rig self-calibrates from the first ``frames`` pairs; on_error and resume as there (one
    manifest row per mono frame fitted). executor: ``executor(config, jobs) -> rows`` (a Dask
    cluster): the recording is played here once, unaligned, for the pairing, and each task
    plays its own time range (``bag_worker``); the outputs are those of a plain run. Returns a
    :class:`FitRun` whose record holds the pairing's skews.
    """
    from .. import io
    from ..fit.align import depth_aligner
    from ..io.realsense import open_recording
    from ..io.realsense_frames import assign_nearest

    full_rig, rig, rig_name = load_rig(rig, mono, realsense)
    fitter = make_fitter(method, options, max_depth)
    check_needs(fitter, rig, True)
    if fitter.name == "auto" and rig is None:
        n = calibration_frames(fitter)
        calib, factory = recording_frames(image, bag, n, max_skew, max_depth)
        rig = full_rig = self_calibrate(fitter, calib, factory, intrinsics)
        if rig is None:  # refused: the fitter itself (which knows why) does every frame
            method = fitter
    monos, times = mono_times(image)
    order = sorted(range(len(monos)), key=lambda i: times[i]) if times else [0]
    many = len(monos) > 1
    check_outputs(
        {"--out": (out, ".png", DEPTH_EXTS), "--out-support": (support, ".png", None),
         "--preview": (preview, ".png", None)},
        [m.stem for m in monos],
        many,
        {"--image": monos, "--bag": [Path(bag)]},
    )  # fmt: skip
    jobs, skews = [], []  # jobs: the frames fitted or resumed, small plain records
    nearest: dict = {}  # the mono frame skipped nearest to a recorded frame

    def on_skip(k, fr, skew):
        if not nearest or abs(skew) < abs(nearest["skew"]):
            nearest.update(skew=skew, mono=monos[order[k]].name, frame=fr.frame_number)

    with given_by("--bag"):
        opened = open_recording(bag, topics=topics)
    with opened as rec:
        mode, fit_rig = bag_route(fitter, rig, full_rig, rec, align, mono, realsense)
        direct = fit_rig is not rig  # depth camera straight into the mono camera
        depth_skew = depth_skew if depth_skew is not None else rec.frame_period_ms()
        mono_skew = max_skew + depth_skew if direct else max_skew
        if executor is not None:
            check_seekable(rec)
        # the straight route needs no colour: play the depth stream alone, paired by its time;
        # on a cluster, only the frames' times are read here (for the pairing): the workers
        # decode and align their own parts
        frames = rec.frames(
            align=mode,
            rig=full_rig,
            color=not direct,
            max_skew_ms=depth_skew,
            max_depth=max_depth,
            aligner=depth_aligner() if executor is None else None,
            **({} if executor is None else {"decode": False}),  # (a ROS bag has no decode=)
        )
        first_t: list = []  # the first frame's time: the origin of the seek positions
        if times is None:  # one image without a time: it takes the first recorded frame
            first = next(frames, None)
            pairs = [] if first is None else [(0, first, 0.0)]
            first_t += [] if first is None else [first.timestamp]
        else:
            sorted_t = [times[i] + time_offset for i in order]
            noted = (first_t.append(f.timestamp) or f if not first_t else f for f in frames)
            pairs = assign_nearest(sorted_t, noted, lambda f: f.timestamp, mono_skew, on_skip)
        outs = lambda stem: fit_outputs(stem, out, many, support, preview, fit_rig is not None)  # noqa: E731
        play = None
        if executor is not None:
            play = play_params(bag, topics, mode, full_rig, direct, depth_skew)
        config = fit_config(
            fitter, method, options, fit_rig, rig_name, outs(monos[0].stem), mono_name=mono,
            depth_scale=None, out_depth_scale=out_depth_scale, max_depth=max_depth,
            max_pixels=None,
            bag=_bag_fields(rec, mode, direct, (depth_skew, max_skew, time_offset)), play=play,
        )  # fmt: skip
        worker = build_worker(config, fitter=fitter)
        # Reading mono PNGs and writing outputs (cv2 releases the GIL) overlap with fitting.
        pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="rigkit-fit-io")
        reads: dict = {}
        pending: deque = deque()

        def rows():
            for k, fr, skew in progress(pairs, desc=f"fit {fitter.name} --bag", total=len(monos)):
                for j in range(k, min(k + 3, len(order))):
                    if j not in reads:
                        reads[j] = pool.submit(io.read_image, monos[order[j]])
                path = monos[order[k]]
                image_k = reads.pop(k)
                for j in [j for j in reads if j < k]:  # mono frames skipped by the pairing
                    reads.pop(j)
                if not fr.aligned and not direct:
                    raise RigkitError(
                        "--bag-align none leaves depth unaligned; fitting needs it aligned"
                    )
                where = f"{rec.path.name} frame {fr.frame_number}"
                if not np.isfinite(fr.depth).any():  # a RealSense's first frames can be empty
                    log.warning("%s holds no valid depth; skipped", where)
                    continue
                job = FrameJob(path.stem, {"image": str(path), "recording": where}, outs(path.stem))
                jobs.append(job)
                skews.append(skew)
                if batch.is_done(job):
                    continue
                color = None if direct else fr.color
                # the mono read's error (a corrupt image) is the frame's, caught in prepare
                prep = worker.prepare(job, lambda f=image_k, c=color, z=fr.depth: (_mono(f), c, z))
                if isinstance(prep, dict):  # failed: its row after those queued before it
                    while pending:
                        yield pending.popleft().result()
                    yield prep
                    continue
                pending.append(pool.submit(commit, prep, config.digest))
                while len(pending) > 8:  # bound the memory held by queued writes
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()

        folders = {Path(p).parent for p in outs(monos[0].stem).values()}
        made = [f for f in sorted(folders) if not f.exists()]  # by this run, if it writes none
        ready(executor)  # a cluster connected before the manifest is opened
        try:
            with Batch(config, manifest_path(out, many), on_error, resume, folders) as batch:
                if executor is None:
                    summary = batch.consume(rows())
                else:
                    planned = Planned(
                        (_bag_job(monos[order[k]], fr, rec, outs, play["path"], first_t, skew)
                         for k, fr, skew in pairs),
                        len(monos),
                        ({str(m.parent.resolve()) for m in monos} | {play["path"]},
                         {str(Path(p).parent.resolve()) for p in outs(monos[0].stem).values()}),
                        batch.is_done,
                    )  # fmt: skip
                    summary = on_cluster(executor, batch, config, planned, jobs, skews, progress)
                _fail_lost(batch, rec, bag, monos, order, jobs, outs, config.digest, direct)
        finally:
            frames.close()  # stop the playback now if the mono frames ran out first
            pool.shutdown(wait=True, cancel_futures=True)
        stats = dict(rec.stats)
        name = rec.path.name
        needed = ("depth",) if direct else ("color", "depth")
        played = rec.shortfall(needed)
    unpaired = _unpaired_colour(stats, name, direct)
    unmatched = _unmatched_mono(nearest, len(monos) - len(jobs), len(monos), mono_skew, direct)
    if not jobs:  # nothing paired: leave no empty manifest or folder behind
        _drop_empty(manifest_path(out, many), made)
    if not jobs and played and any(stats.get(k, 0) == 0 for k in needed):
        # the readers drop frames that do not decode: say so, not that the times differ
        raise RigkitError(
            f"--bag {bag} played {played}, so no mono frame could be paired: the recording "
            "may be damaged (check it with 'rigkit realsense-info --bag')"
        )
    if not jobs:
        raise RigkitError(unpaired if stats.get("pairs", 0) == 0 and unpaired else unmatched)
    if played and stats.get("ended") and len(jobs) == len(monos):
        log.warning("--bag %s played %s: the recording may be damaged", bag, played)
    for msg in (unpaired, unmatched if len(jobs) < len(monos) else None):
        if msg:
            log.warning("%s", msg)
    abs_skew = np.abs(np.asarray(skews, dtype=np.float64))
    record = {
        "method": fitter.name,
        "conf": fitter.conf,
        "rig": rig_name,
        "bag": str(bag),
        "bag_align": "direct (depth camera reprojected into mono)"
        if direct
        else stats.get("align"),
        "out_depth_scale": out_depth_scale,
        "max_depth_m": max_depth,
        "frames": len(jobs),
        **rig_source(fitter, manifest_routes(summary.manifest, [j.stem for j in jobs])),
        "pairing_skew_ms": {
            "median": float(np.median(abs_skew)) if abs_skew.size else None,
            "max": float(abs_skew.max()) if abs_skew.size else None,
            "window_mono": float(mono_skew),
            "color_depth_max": None if direct else float(stats.get("max_skew_ms", 0.0)),
            "window_color_depth": None if direct else float(depth_skew),
        },
    }
    path = write_record(record_path([Path(jobs[0].outputs["depth"])], many, "fit"), record)
    written = Outputs(jobs, ("depth",), summary.failed)
    return FitRun(
        written, path, to_plain(record), len(monos), {}, summary.failed, summary.resumed,
        summary.manifest, summary.reasons,
    )  # fmt: skip


def _bag_job(path: Path, fr, rec, outs, bag_path: str, first_t: list, skew: float):
    """(the job of mono image ``path`` paired with recorded frame ``fr``, its skew), with
    where a worker finds the frame again (``FrameJob.source``)."""
    from .bag_worker import seek_ms

    where = f"{rec.path.name} frame {fr.frame_number}"
    src = {"recording": bag_path, "frame": fr.frame_number, "t": fr.timestamp,
           "seek_ms": seek_ms(fr.timestamp, first_t[0], rec.frame_period_ms())}  # fmt: skip
    return FrameJob(path.stem, {"image": str(path), "recording": where}, outs(path.stem), src), skew


def _fail_lost(batch, rec, bag, monos, order, jobs, outs, digest, direct) -> None:
    """A recording that played to its end but fewer frames than it holds lost the frames that
    did not decode: each mono frame left without a recorded frame is then a failed frame
    (named in the manifest and the summary, exit 3 under --on-error skip), not a silent skip
    with exit 0."""
    played = rec.shortfall(("depth",) if direct else ("color", "depth"))
    if not jobs or not rec.stats.get("ended") or not played:
        return  # (nothing paired at all: fit_recording's own sentence says why)
    got = {j.stem for j in jobs}
    reason = RigkitError(
        f"--bag {bag} played {played}: the recording may be damaged, and no decoded frame "
        "was left to pair with this mono frame"
    )
    for i in order:
        m = monos[i]
        if m.stem not in got:
            job = FrameJob(m.stem, {"image": str(m), "recording": rec.path.name}, outs(m.stem))
            batch.add(failed_row(job, digest, reason, time.perf_counter()))


def _mono(future):
    """A mono image read ahead in a thread; its error names --image."""
    with given_by("--image"):
        return future.result()


def _drop_empty(manifest: Path, made: list[Path]) -> None:
    """Remove an empty manifest, and the folders this run made that stayed empty."""
    if manifest.is_file() and manifest.stat().st_size == 0:
        manifest.unlink()
    for folder in reversed(made):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()


def _bag_fields(rec, mode: str, direct: bool, windows: tuple) -> dict:
    """What of the recording changes the outputs, for the configuration hash: its file's
    size and time (not its contents: hashing gigabytes would cost more than the fit), the
    alignment route and the pairing's windows (depth_skew, max_skew, time_offset; ms)."""
    st = rec.path.stat()
    return {"name": rec.path.name, "bytes": st.st_size, "mtime_ns": st.st_mtime_ns,
            "align": mode, "direct": direct, "windows_ms": list(windows)}  # fmt: skip


def _unpaired_colour(stats: dict, name: str, direct: bool) -> str | None:
    """The sentence for recorded colour frames that found no depth frame, or None."""
    dropped = stats.get("color", 0) - stats.get("pairs", 0)
    if direct or dropped <= 0:
        return None
    msg = (
        f"{dropped} of {stats['color']} colour frames of {name} had no depth frame within "
        f"{stats.get('window_ms', 0):.1f} ms"
    )
    near = stats.get("nearest_unpaired")
    if near:
        msg += (
            f": the nearest was {abs(near['skew_ms']):.1f} ms, between colour frame "
            f"{near['color_frame']} and depth frame {near['depth_frame']}"
        )
    return msg + "; widen the colour-depth window with --depth-skew MS"


def _unmatched_mono(nearest: dict, skipped: int, total: int, window: float, direct: bool) -> str:
    """The sentence for mono frames that found no recorded frame."""
    what = "depth frame (reproject takes depth straight)" if direct else "colour frame"
    msg = f"{skipped} of {total} mono frames had no recorded {what} within {window:.1f} ms"
    if nearest:
        msg += (
            f": the nearest was {abs(nearest['skew']):.1f} ms, between mono image "
            f"{nearest['mono']} and recorded frame {nearest['frame']}"
        )
    elif skipped == total:
        msg += ": the recording gave no frame to pair with"
    flags = "--max-skew MS or --depth-skew MS" if direct else "--max-skew MS"
    return msg + f"; widen the window with {flags}, or shift the mono clock with --time-offset"


def bag_route(fitter, rig, full_rig, rec, mode: str, mono: str, realsense: str):
    """(align mode for the recording, rig for the fitter) of ``fit_recording``.

    A calibrated fitter that needs no colour (reproject) takes unregistered depth straight from
    the depth camera into the mono camera: one resampling instead of two, and no rs.align. The
    depth camera's pose comes from the rig when it has a ``realsense_depth`` camera, else from
    the recording's factory extrinsics chained to the rig's mono -> realsense pose.
    """
    has_color = "realsense" in rec.streams
    if "realsense_depth" not in rec.streams:
        raise RigkitError(
            f"{rec.path.name} has no depth stream (it has: {', '.join(rec.streams) or 'none'}); "
            "rigkit fit needs depth"
        )
    if not has_color and fitter.needs_color:
        raise RigkitError(
            f"{rec.path.name} has no colour stream (it has: {', '.join(rec.streams)}), which "
            f"method '{fitter.name}' needs; method 'reproject' with a rig that has a "
            "'realsense_depth' camera takes depth alone"
        )
    straight = (
        mode in ("auto", "rigkit")
        and rig is not None
        and fitter.needs_rig
        and not fitter.needs_color
        and (not rec.depth_registered() or not has_color)
    )
    if straight:
        if "realsense_depth" in full_rig.cameras:
            return "none", full_rig.pair(mono, "realsense_depth")
        factory = rec.rig()
        if not {"realsense", "realsense_depth"} <= set(factory.cameras):
            lacks = "; ".join(rec.lacks) or "it holds no depth-to-colour extrinsics"
            raise RigkitError(
                f"{rec.path.name} gives no pose of the depth camera ({lacks}); add a "
                "'realsense_depth' camera to the rig"
            )
        # the factory's colour -> depth pose chained to the rig's mono -> colour one
        T = factory.transform("realsense", "realsense_depth") @ full_rig.transform(mono, realsense)
        both = Rig(
            {mono: full_rig[mono], "realsense_depth": factory["realsense_depth"]},
            {"realsense_depth": (T[:3, :3], T[:3, 3])},
            reference=mono,
        )
        return "none", both.pair(mono, "realsense_depth")
    if not has_color:
        raise RigkitError(
            f"{rec.path.name} has no colour stream, so its depth cannot be aligned to colour; "
            "use method 'reproject' with a rig that has a 'realsense_depth' camera"
        )
    if mode == "auto" and full_rig is not None and "realsense_depth" in full_rig.cameras:
        mode = "rigkit"
    return mode, rig
