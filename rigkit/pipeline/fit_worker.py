"""One frame of the fit stages: the fitter built from its name, the frame's checks, its
outputs by role, the batch configuration and its hash, and ``FitWorker``, which reads, checks,
fits and writes one frame (``rigkit.pipeline.batch``'s worker for ``stage="fit"``).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from ..errors import RigkitError, given_by
from ..rig import Rig
from .batch import BatchConfig, FrameJob, Prepared, commit, failed_row
from .outputs import output_path

log = logging.getLogger("rigkit.fit")

# the flag that names each output, for a failed write's sentence (batch.commit)
OUTPUT_FLAGS = {"depth": "--out", "depth_camera": "--out", "support": "--out-support",
                "support_color": "--out-support", "preview": "--preview"}  # fmt: skip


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


def check_frame(mono, color, depth, rig, names, flags=None) -> None:
    """Refuse, in one sentence naming the flag and the file, a frame whose depth holds no
    valid pixel or whose sizes disagree with each other or with the rig's two cameras
    (``rig.pair``), before the fitter runs (its own checks name only the argument).

    names: {"image" | "depth" | "color": path} the frame was read from, for the message;
    flags: {role: flag} that gave each (default "--image", "--depth", "--color")."""
    flag = {"image": "--image", "depth": "--depth", "color": "--color", **(flags or {})}
    if not np.isfinite(depth).any():
        raise RigkitError(
            f"{flag['depth']} {names['depth']} holds no valid depth (every pixel is 0 or "
            "unknown); check that it is the depth image, its --depth-scale, and that the "
            "RealSense emitter was on"
        )
    if color is not None and color.shape[:2] != depth.shape[:2]:
        raise RigkitError(
            f"{flag['depth']} {names['depth']} is {depth.shape[1]}x{depth.shape[0]} but the "
            f"colour image {names['color']} ({flag['color']}) is {color.shape[1]}x"
            f"{color.shape[0]}; the depth must be aligned to the RealSense colour image"
        )
    if rig is None:
        return
    for key, img, role in (("depth", depth, "realsense"), ("image", mono, "mono")):
        w, h = rig[rig.role(role)].size
        if img.shape[:2] != (h, w):
            raise RigkitError(
                f"{flag[key]} {names[key]} is {img.shape[1]}x{img.shape[0]} but the rig's "
                f"{role} camera is {w}x{h}; give images at the calibrated resolution"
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
            # max_pixels only refuses; play: how a worker replays a recording, whose file
            # (name, size, time), route and windows are in params["bag"]
            **{k: v for k, v in params.items() if k not in ("max_pixels", "play")},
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
        with given_by("--image"):
            m = io.read_image(f["image"], max_pixels=p["max_pixels"])
        with given_by("--depth"):
            raw = io.read_depth(f["depth"], scale=p["depth_scale"], max_pixels=p["max_pixels"])
        with given_by("--color"):
            c = io.read_image(f["color"], max_pixels=p["max_pixels"]) if "color" in f else None
        return m, c, limit_depth(raw, p["max_depth"])

    def process(self, job: FrameJob, frame=None) -> dict:
        """Fit and write one frame (``frame``: its arrays (mono, colour or None, depth), or a
        callable giving them, else read from ``job.inputs``); its manifest row."""
        prep = self.prepare(job, frame)
        return prep if isinstance(prep, dict) else commit(prep, self.config.digest, OUTPUT_FLAGS)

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

        if callable(frame):
            frame = frame()
        mono, color, depth = self.read(job) if frame is None else frame
        src = job.inputs.get("recording")
        names = {k: Path(job.inputs.get(k, src or "")) for k in ("image", "depth", "color")}
        bag = {"depth": "--bag", "color": "--bag"} if src else None
        check_frame(mono, color, depth, self.rig, names, bag)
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
        src = result.info.get("rig_source")
        if isinstance(src, dict) and "source" in src:  # auto: which route this frame took
            metrics["route"] = src["source"]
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
