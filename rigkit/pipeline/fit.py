"""``fit_frames``: a depth-fitting method over image / depth files or folders.

The stage behind ``rigkit fit --depth``: files pair by stem, each frame is read, checked and
fitted, its depth (and support codes, preview) written atomically, and one record of the
configuration goes beside the outputs. ``fit_recording`` (recording.py) is the same over a
RealSense recording; both share the per-frame writer here.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RigkitError
from ..io.decode import DEFAULT_MAX_PIXELS
from ..io.realsense_frames import MAX_DEPTH_M
from ..rig import Rig
from .batch import (
    BatchConfig,
    FrameJob,
    Outputs,
    Prepared,
    commit,
    failed_row,
    manifest_path,
    run_batch,
)
from .outputs import DEPTH_EXTS, check_outputs, output_path
from .record import record_path, to_plain, write_record

log = logging.getLogger("rigkit.fit")


def _no_bar(iterable, desc: str = "", total: int | None = None):
    return iterable


@dataclass
class FitRun:
    """What a fit stage did: the depth maps of its frames, the record's path and the record,
    the frames that failed (``on_error="skip"``) or were resumed, and the manifest."""

    written: Sequence[Path]  # the depth maps of the frames that are done (batch.Outputs)
    record_path: Path
    record: dict = field(default_factory=dict)
    inputs: int = 0  # mono frames given (fit_recording: some may find no recorded frame)
    skipped: dict = field(default_factory=dict)  # role -> stems it lacked (skip_missing)
    failed: list[str] = field(default_factory=list)  # stems of failed frames (on_error="skip")
    resumed: int = 0  # frames a manifest showed complete (resume=True), not redone
    manifest: Path | None = None  # manifest.jsonl (docs/formats.md)
    reasons: dict = field(default_factory=dict)  # stem -> sentence, for the first failures


def make_fitter(method, options: dict | None = None, max_depth: float | None = None):
    """``method``: a registered name (built with ``options``) or a fitter already built. A
    method with a ``max_depth`` option gets the stage's ``max_depth`` unless options set it
    (its range test then knows the depth cut-off)."""
    from ..fit import FITTERS

    if not isinstance(method, str):
        return method
    if method not in FITTERS:
        raise RigkitError(f"unknown method {method!r}; choose one of {', '.join(sorted(FITTERS))}")
    options = dict(options or {})
    if max_depth is not None and "max_depth" in FITTERS[method].default_conf:
        options.setdefault("max_depth", max_depth)
    return FITTERS[method](**options)


def load_rig(rig, mono: str, realsense: str) -> tuple[Rig | None, Rig | None, str | None]:
    """(full rig, the fitter's pair, the rig file's name for the record) from a rig file path,
    a Rig, or None."""
    if rig is None:
        return None, None, None
    name = None
    if not isinstance(rig, Rig):
        name = str(rig)
        rig = Rig.load(rig)
    return rig, rig.pair(mono, realsense), name


def check_needs(fitter, rig, has_color: bool) -> None:
    """Refuse, before any work, a method that needs a rig or a colour image it lacks."""
    if rig is None and fitter.needs_rig:
        raise RigkitError(f"method '{fitter.name}' needs --rig (make one with 'rigkit calibrate')")
    if not has_color and fitter.needs_color:
        raise RigkitError(f"method '{fitter.name}' needs --color, the RealSense colour image")


def check_frame(mono, color, depth, rig, names) -> None:
    """Refuse, in one sentence naming the file, a frame whose depth holds no valid pixel or
    whose sizes disagree with each other or with the rig's two cameras (``rig.pair``), before
    the fitter runs (its own checks name only the argument).

    names: {"image" | "depth" | "color": path} the frame was read from, for the message."""
    if not np.isfinite(depth).any():
        raise RigkitError(
            f"{names['depth'].name} holds no valid depth (every pixel is 0 or unknown); check "
            "that it is the depth image, its --depth-scale, and that the RealSense emitter was on"
        )
    if color is not None and color.shape[:2] != depth.shape[:2]:
        raise RigkitError(
            f"{names['depth'].name} is {depth.shape[1]}x{depth.shape[0]} but the colour image "
            f"{names['color'].name} is {color.shape[1]}x{color.shape[0]}; the depth must be "
            "aligned to the RealSense colour image"
        )
    if rig is None:
        return
    for key, img, role in (("depth", depth, "realsense"), ("image", mono, "mono")):
        w, h = rig[rig.role(role)].size
        if img.shape[:2] != (h, w):
            raise RigkitError(
                f"{names[key].name} is {img.shape[1]}x{img.shape[0]} but the rig's {role} camera "
                f"is {w}x{h}; give images at the calibrated resolution"
            )


def fit_outputs(stem: str, out, many: bool, support=None, preview=None, camera=False) -> dict:
    """{role: path} of one fitted frame: ``depth`` (and ``depth_camera``, its camera record,
    when the map has one), ``support`` and ``support_color``, ``preview``."""
    from ..io.depth import depth_camera_path

    depth = output_path(out, stem, many, ".png")
    outs = {"depth": str(depth)}
    if camera:
        outs["depth_camera"] = str(depth_camera_path(depth))
    if support:
        raw = output_path(support, stem, many, ".png")
        outs["support"] = str(raw)
        outs["support_color"] = str(raw.with_suffix(".color.png"))
    if preview:
        outs["preview"] = str(output_path(preview, stem, many, ".png"))
    return outs


def fit_config(fitter, method, options, rig, rig_file, outputs: dict, **params) -> BatchConfig:
    """The picklable configuration of a fit batch and its hash (``batch.config_hash``).

    fitter: the fitter built (its name and resolved conf go into the hash); method / options:
    what rebuilds it in another process (a name; an object fitter travels as itself). rig: the
    fitter's Rig (or None); rig_file: the rig file read, whose bytes are hashed. outputs:
    {role: path} of one frame (the roles and extensions are hashed). params: mono_name,
    depth_scale, out_depth_scale, max_depth, max_pixels."""
    from .batch import config_hash, file_digest, rig_fields

    digest = config_hash(
        {
            "stage": "fit",
            "method": fitter.name,
            "conf": fitter.conf,
            "rig": rig_fields(rig),
            "rig_file": file_digest(rig_file),
            "outputs": {role: Path(p).suffix.lower() for role, p in outputs.items()},
            **{k: v for k, v in params.items() if k != "max_pixels"},  # it only refuses
        }
    )
    build = {"method": method, "options": dict(options or {})}
    if not isinstance(method, str):
        build = {"method": fitter.name, "fitter": fitter}
    return BatchConfig("fit", {**build, "rig": rig, **params}, digest)


class FitWorker:
    """The per-frame worker of the fit stages (``batch.build_worker``): reads a frame's files,
    checks them, fits, and writes the depth (and its camera record, support codes with their
    coloured copy, preview) together.

    config.params: method, options (or fitter), rig (the fitter's two-camera Rig or None),
    mono_name, depth_scale, out_depth_scale, max_depth, max_pixels. fitter: one already built
    in this process (the local run), else it is built from the params."""

    def __init__(self, config: BatchConfig, fitter=None):
        p = config.params
        self.config = config
        self.fitter = (
            fitter or p.get("fitter") or make_fitter(p["method"], p["options"], p["max_depth"])
        )
        self.rig = p["rig"]
        rig = self.rig
        # the map lies on the mono camera's pixels: its camera goes beside it for 'rigkit eval'
        self.camera = None if rig is None else Rig({p["mono_name"]: rig[rig.role("mono")]})

    def read(self, job: FrameJob):
        """(mono, colour or None, depth in metres) of a job's files."""
        from .. import io
        from ..io.realsense_frames import limit_depth

        p, f = self.config.params, job.inputs
        m = io.read_image(f["image"], max_pixels=p["max_pixels"])
        raw = io.read_depth(f["depth"], scale=p["depth_scale"], max_pixels=p["max_pixels"])
        c = io.read_image(f["color"], max_pixels=p["max_pixels"]) if "color" in f else None
        return m, c, limit_depth(raw, p["max_depth"])

    def process(self, job: FrameJob, frame=None) -> dict:
        """Fit and write one frame (``frame``: its arrays, else read from ``job.inputs``);
        its manifest row."""
        prep = self.prepare(job, frame)
        return prep if isinstance(prep, dict) else commit(prep, self.config.digest)

    def prepare(self, job: FrameJob, frame=None) -> Prepared | dict:
        """Read, check and fit one frame: what ``batch.commit`` writes, or its failed row."""
        t0 = time.perf_counter()
        try:
            return self._prepare(job, frame, t0)
        except RigkitError as exc:
            return failed_row(job, self.config.digest, exc, t0)

    def _prepare(self, job: FrameJob, frame, t0: float) -> Prepared:
        from .. import viz
        from ..io.depth import _depth_rig, encode_depth
        from ..io.images import encode_image

        mono, color, depth = self.read(job) if frame is None else frame
        src = job.inputs.get("recording")
        names = {k: Path(job.inputs.get(k, src or "")) for k in ("image", "depth", "color")}
        check_frame(mono, color, depth, self.rig, names)
        result = self.fitter.fit(mono, color, depth, self.rig)
        known = np.isfinite(result.depth)
        if not known.any():
            raise RigkitError(blank_reason(self.fitter, result, names["image"].name))
        outs, scale = job.outputs, self.config.params["out_depth_scale"]
        z = result.depth
        writes = [("depth", lambda t: t.write_bytes(encode_depth(outs["depth"], z, scale)))]
        if "depth_camera" in outs:
            cam = _depth_rig(self.camera, result.depth.shape)
            writes.append(("depth_camera", lambda t: t.write_text(cam.to_yaml())))
        if "support" in outs:
            codes = result.support.astype(np.uint8)
            writes.append(("support", lambda t: t.write_bytes(encode_image(t, codes))))
            # the raw codes (0-4) look black in a viewer: a coloured copy with its legend beside
            pic = lambda t: t.write_bytes(encode_image(t, viz.support_picture(result.support)))  # noqa: E731
            writes.append(("support_color", pic))
        if "preview" in outs:
            shown = self.fitter.preview(result, mono, color, depth)
            writes.append(("preview", lambda t: t.write_bytes(encode_image(t, shown))))
        # without a camera, an old NAME.rig.yaml from an earlier run must not claim one
        stale = [] if "depth_camera" in outs else [_camera_file(outs["depth"])]
        log.debug("%s: %.1f%% of pixels have depth", job.stem, 100 * known.mean())
        metrics = {"coverage": round(float(known.mean()), 4)}
        return Prepared(job, [(outs[r], fn) for r, fn in writes], metrics, t0, stale)


def _camera_file(depth_path) -> str:
    from ..io.depth import depth_camera_path

    return str(depth_camera_path(depth_path))


def blank_reason(fitter, result, image: str) -> str:
    """The sentence for a fit that found no depth anywhere (a blank or textureless pair): a
    per-frame failure, never an all-unknown map written as a success."""
    n = result.info.get("matches_with_depth") if isinstance(result.info, dict) else None
    why = f"only {n} usable feature matches with depth" if n is not None else "no pixel had depth"
    return (
        f"method '{fitter.name}' found no depth for {image} ({why}: a blank or textureless "
        "pair, or the cameras do not overlap), so nothing was written for it"
    )


def rig_source(fitter) -> dict:
    """For the record of ``auto``: where its rig came from (a self-calibration's summary)."""
    if getattr(fitter, "name", "") != "auto":
        return {}
    cal = getattr(fitter, "calibration", None)
    if cal is None:
        return {"rig_source": "rig file"}
    return {"rig_source": to_plain(cal.summary()), "selfcal_rig": cal.rig.to_dict()}


def self_calibrate(fitter, frames, factory=None, intrinsics: dict | None = None) -> Rig:
    """``auto`` without a rig: self-calibrate ``fitter`` from ``frames`` [(mono, colour,
    depth)] with the RealSense intrinsics (``intrinsics["realsense"]``, else ``factory``: a
    recording's) and known mono ones if given. Returns the rig it found."""
    known = intrinsics or {}
    rs_cam = known.get("realsense") or factory
    if rs_cam is None:
        raise RigkitError(
            "method 'auto' without --rig needs the RealSense intrinsics: --intrinsics "
            "realsense=FILE (a one-camera rig file, e.g. from 'rigkit realsense-info') or --bag"
        )
    for _, color, depth in frames:
        if color.shape[:2] != depth.shape or depth.shape[1::-1] != rs_cam.size:
            raise RigkitError(
                f"the RealSense frames are {depth.shape[1]}x{depth.shape[0]} (colour "
                f"{color.shape[1]}x{color.shape[0]}) but the RealSense intrinsics are for "
                f"{rs_cam.width}x{rs_cam.height}"
            )
    cal = fitter.calibrate(frames, rs_cam, known.get("mono"))
    s = cal.sigma
    log.info(
        "auto: self-calibrated from %d frame(s): RMS %.2f px, 1-sigma rotation %.3f deg, "
        "translation %.2f mm, fx %.2f%%",
        cal.n_frames,
        cal.rms_px,
        s["rotation_deg"],
        s["translation_mm"],
        s["fx_pct"],
    )
    return cal.rig


def calibration_frames(fitter) -> int:
    """How many frames ``auto`` self-calibrates from (its ``frames`` option, at least 1)."""
    n = int(fitter.conf["frames"])
    if n < 1:
        raise RigkitError("--set frames=N needs N >= 1")
    return n


def fit_frames(
    method,
    image,
    depth,
    out,
    *,
    color=None,
    rig=None,
    mono: str = "mono",
    realsense: str = "realsense",
    options: dict | None = None,
    intrinsics: dict | None = None,
    depth_scale: float = 0.001,
    out_depth_scale: float = 0.001,
    max_depth: float | None = MAX_DEPTH_M,
    support=None,
    preview=None,
    skip_missing: bool = False,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    on_error: str = "stop",
    resume: bool = False,
    executor=None,
    progress=_no_bar,
) -> FitRun:
    """Fit depth for the mono camera from image / depth files, one frame or folders of them.

    method: a ``rigkit.fit.FITTERS`` name (built with ``options``) or a fitter. image, depth,
    color: a file, a folder or a glob each (mono images; RealSense depth aligned to its colour,
    .png in units of ``depth_scale`` metres or .npy / .pfm metres; RealSense colour images):
    frames pair by file stem. out: a depth file (.png 16-bit in units of ``out_depth_scale``
    metres, or .npy float32 metres) or a folder. rig: a rig file, a Rig or None; mono /
    realsense: the two cameras' names in it. intrinsics: {"realsense" | "mono": Camera} for
    ``auto`` without a rig. max_depth: metres beyond which depth is unknown. support / preview:
    where to write the support codes / a picture (a file or a folder), or None. progress:
    ``progress(iterable, desc=..., total=...)`` wraps each loop (a progress bar).
    skip_missing: leave out frames that one input lacks (``FitRun.skipped``) instead of
    refusing (``io.pair_frames``). max_pixels: the largest image read, checked from each file's
    header before it is decoded (None: no limit). on_error: "stop" (the first failed frame
    raises its RigkitError) or "skip" (it is named in ``FitRun.failed`` and the manifest, and
    the batch goes on). resume: skip the frames the manifest shows complete under the same
    configuration (``rigkit.pipeline.batch``). executor: ``executor(config, jobs) -> rows``
    runs the frames elsewhere (``batch.run_chunk`` on a cluster); None: here, in order.

    Writes each frame's outputs together, atomically, one manifest row per frame
    (``manifest.jsonl``) and the configuration record beside them; returns a :class:`FitRun`.
    Bad input raises RigkitError in one sentence, before any output. A frame that fails (a
    corrupt file, no valid depth, wrong sizes, a blank pair) leaves its old outputs as they
    were.
    """
    from .. import io
    from ..io.realsense_frames import limit_depth

    full_rig, rig, rig_name = load_rig(rig, mono, realsense)
    inputs = {
        "image": io.list_files(image, io.images.IMAGE_EXTS),
        "depth": io.list_files(depth, io.depth.DEPTH_EXTS),
    }
    if color:
        inputs["color"] = io.list_files(color, io.images.IMAGE_EXTS)
    fitter = make_fitter(method, options, max_depth)
    check_needs(fitter, rig, "color" in inputs)
    pairing = io.pair_frames(inputs, skip_missing=skip_missing)
    frames = pairing.frames

    def read(fr):
        m = io.read_image(fr["image"], max_pixels=max_pixels)
        raw = io.read_depth(fr["depth"], scale=depth_scale, max_pixels=max_pixels)
        c = io.read_image(fr["color"], max_pixels=max_pixels) if "color" in fr else None
        return m, c, limit_depth(raw, max_depth)

    if fitter.name == "auto" and rig is None:
        n = calibration_frames(fitter)
        if not all("color" in fr for fr in frames):
            raise RigkitError("method 'auto' needs --color, the RealSense colour image")
        calib = [read(fr) for fr in progress(frames[:n], desc="read frames for selfcal")]
        rig = self_calibrate(fitter, calib, None, intrinsics)
    many = len(frames) > 1
    check_outputs(
        {"--out": (out, ".png", DEPTH_EXTS), "--out-support": (support, ".png", None),
         "--preview": (preview, ".png", None)},
        [fr["image"].stem for fr in frames],
        many,
        {f"--{k}": v for k, v in inputs.items()},
    )  # fmt: skip
    jobs = [
        FrameJob(
            fr["image"].stem,
            {role: str(path) for role, path in fr.items()},
            fit_outputs(fr["image"].stem, out, many, support, preview, rig is not None),
        )
        for fr in frames
    ]
    config = fit_config(
        fitter, method, options, rig, rig_name, jobs[0].outputs, mono_name=mono,
        depth_scale=depth_scale, out_depth_scale=out_depth_scale, max_depth=max_depth,
        max_pixels=max_pixels,
    )  # fmt: skip
    manifest = manifest_path(out, many)
    summary = run_batch(config, jobs, manifest, on_error, resume, progress, executor, fitter=fitter)
    record = {
        "method": fitter.name,
        "conf": fitter.conf,
        "rig": rig_name,
        "depth_scale": depth_scale,
        "out_depth_scale": out_depth_scale,
        "max_depth_m": max_depth,
        "frames": len(frames),
        "skipped": pairing.missing,
        **rig_source(fitter),
    }
    path = write_record(record_path([Path(jobs[0].outputs["depth"])], many, "fit"), record)
    return FitRun(
        Outputs(jobs, ("depth",), summary.failed), path, to_plain(record), len(frames),
        pairing.missing, summary.failed, summary.resumed, summary.manifest, summary.reasons,
    )  # fmt: skip


def read_frames(
    image,
    color,
    depth,
    max_frames: int,
    depth_scale: float = 0.001,
    max_depth: float | None = MAX_DEPTH_M,
    progress=_no_bar,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The first ``max_frames`` frames [(mono, colour, depth)] of image / colour / depth files
    (a file, folder or glob each), one of each per frame, paired by stem: the input of a
    self-calibration (``rigkit selfcal``). Depth in float32 metres (NaN unknown)."""
    from .. import io
    from ..io.realsense_frames import limit_depth

    files = {
        "image": io.list_files(image, io.images.IMAGE_EXTS),
        "color": io.list_files(color, io.images.IMAGE_EXTS),
        "depth": io.list_files(depth, io.depth.DEPTH_EXTS),
    }
    counts = {k: len(v) for k, v in files.items()}
    if len(set(counts.values())) > 1:
        raise RigkitError(
            f"the frame counts differ ({counts['image']} mono images, {counts['color']} colour "
            f"images, {counts['depth']} depth maps): selfcal needs one of each per frame"
        )
    pairs = io.pair_by_stem(files)
    if len(pairs) < counts["image"]:
        raise RigkitError(
            f"only {len(pairs)} of {counts['image']} frames pair by file name between --image, "
            "--color and --depth; give each frame's three files the same stem"
        )
    frames = []
    for fr in progress(pairs[:max_frames], desc="read frames"):
        mono = io.read_image(fr["image"])
        rs_color = io.read_image(fr["color"])
        rs_depth = limit_depth(io.read_depth(fr["depth"], scale=depth_scale), max_depth)
        if rs_color.shape[:2] != rs_depth.shape:
            raise RigkitError(
                f"{fr['depth'].name} is {rs_depth.shape[1]}x{rs_depth.shape[0]} but "
                f"{fr['color'].name} is {rs_color.shape[1]}x{rs_color.shape[0]}; the depth "
                "must be aligned to colour"
            )
        if frames and mono.shape != frames[0][0].shape:
            raise RigkitError(f"{fr['image'].name} differs in size from the first mono image")
        frames.append((mono, rs_color, rs_depth))
    return frames
