"""``auto``: the calibrated route without a calibration shoot.

With a calibrated rig (cameras ``mono`` and ``realsense``) it is ``reproject``. Without one it
self-calibrates the rig from the frames themselves (``rigkit.calib.selfcal``: matches between
the mono and RealSense colour images, with the RealSense depth, pooled over frames) and then
reprojects with that rig. The RealSense intrinsics must be known: pass a rig holding only the
``realsense`` camera (a one-camera rig file); a rig with both cameras is a calibrated rig.

Use :meth:`AutoFitter.calibrate` once on the first frames of a recording, then :meth:`fit` on
every frame: each costs what ``reproject`` costs. ``fit`` without a prior calibration
self-calibrates from its one frame; when that frame cannot determine the rig (too little
texture, too few points: the self-calibration refuses), it falls back to ``feature``'s
``robust`` preset, which transfers depth with fewer matches (``fallback``). ``info["rig_source"]``
says where the rig came from, with the self-calibration's uncertainty, or why it fell back.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace

from ..errors import RigkitError
from ..options import Option, choice, defaults
from ..rig import Rig
from . import register
from .base import DepthResult, FitterBase, Support, support_counts
from .feature_options import PRESETS as FEATURE_PRESETS
from .reproject import ReprojectFitter

log = logging.getLogger("rigkit.fit.auto")


@register("auto")
class AutoFitter(FitterBase):
    """Reproject with the given rig, or with one self-calibrated from the frames.

    fit(mono H x W x 3 uint8 BGR, rs_color h x w x 3 uint8 BGR, rs_depth h x w float32 metres
    NaN unknown aligned to rs_color, rig) -> DepthResult at H x W, as ``reproject``. rig: a
    calibrated rig (cameras mono and realsense), or a rig with only the ``realsense`` camera
    (its intrinsics) to self-calibrate against, or None after :meth:`calibrate`.

    Options: those of ``reproject`` (``fill`` on by default: a complete depth map);
    ``fill_outside`` (the fill also reaches the mono pixels outside the RealSense's view, as far
    as ``fill_reach``); ``fill_all`` (then every pixel still unknown, of the codes filled, takes
    the nearest depth: a complete map, its filled pixels FILLED in ``support``); ``fallback``
    (the ``feature`` preset for a single frame that does not self-calibrate, or None to raise
    the refusal instead); ``frames`` (how many frames the CLI
    self-calibrates from, at most); ``selfcal`` (a dict of options over
    ``rigkit.calib.selfcal.DEFAULTS``; by default fx may be known to 10% instead of 2%).
    """

    options = {
        **ReprojectFitter.options,
        "fill": replace(ReprojectFitter.options["fill"], default=True),
        # the strip beside the image that the RealSense cannot see (its baseline's near-range
        # blind side) is most of what reproject's fill leaves unknown: docs/selfcal.md
        "fill_outside": Option(
            True, "the fill also reaches mono pixels outside the RealSense's view", bool
        ),
        # what the fill leaves (farther than fill_reach from depth: mostly the strip beyond
        # the RealSense's view) takes the nearest depth, as robust fills every superpixel: on
        # the degraded dev scenes +0.007 of good rate, more than robust's own depth there
        # (docs/selfcal.md)
        "fill_all": Option(
            True,
            "after the fill, every pixel still without depth takes a depth (FILLED): outside "
            "the RealSense's view the nearest one along its row, else the nearest one",
            bool,
        ),
        # the median of three edge-aware fills (rigkit.densify_auto): better with a
        # well-textured mono image, worse with a poor one (low contrast, blur, plain
        # patches), and about 2-3 times the fill's cost: docs/selfcal.md, "The fill"
        "fill_method": choice(
            "guided",
            ("guided", "median"),
            "guided: reproject's fill; median: the median of it, OpenCV's fast global "
            "smoother and domain transform (for well-textured scenes)",
        ),
        "fallback": choice(
            "robust",
            tuple(FEATURE_PRESETS),
            "feature preset for a single frame that does not self-calibrate (none: refuse)",
            none=True,
        ),
        "frames": Option(10, "how many frames the CLI self-calibrates from, at most", int, low=1),
        # fx known to 10% is enough here: the depth it carries depends on fx and t_z together,
        # which the frames do determine (a rig file for other scenes wants selfcal's 2%); the
        # depth itself must be carried to 2% (1 sigma), selfcal's standard for fx
        "selfcal": Option(
            {"max_fx_std": 0.10, "max_depth_std": 0.02},
            "options over rigkit.calib.selfcal.DEFAULTS (a mapping)",
            dict,
        ),
    }
    default_conf = defaults(options)
    needs_color = True

    def __init__(self, **options):
        super().__init__(**options)
        keys = ReprojectFitter.default_conf
        opts = {k: v for k, v in self.conf.items() if k in keys}
        # auto fills itself (below), so that the fill may reach outside the RealSense's view
        self._reproject = ReprojectFitter(**{**opts, "fill": False})
        self.calibration = None  # a rigkit.calib.selfcal.SelfCal once calibrated
        self.refused = None  # why calibrate() was refused, when every frame falls back

    def calibrate(self, frames, rs_cam, mono_cam=None, fall_back: bool = False):
        """Self-calibrate from frames [(mono, rs_color, rs_depth), ...] with the RealSense colour
        camera ``rs_cam`` (and known mono intrinsics ``mono_cam``, else solved for); later
        ``fit`` calls use the result. Returns the SelfCal.

        fall_back: when the self-calibration is refused (SelfCalError) and the ``fallback``
        option names a preset, return None instead of raising; every later ``fit`` then uses
        that ``feature`` preset, and its ``info["rig_source"]`` says so with the reason."""
        from ..calib.selfcal import SelfCalError, self_calibrate

        frames = list(frames)
        if not frames:
            raise RigkitError("auto: no frames to self-calibrate from")
        size = frames[0][0].shape[1::-1]
        self.calibration, self.refused = None, None
        try:
            self.calibration = self_calibrate(
                frames, rs_cam, size, mono_cam, conf=dict(self.conf["selfcal"])
            )
        except SelfCalError as exc:
            if not (fall_back and self.conf["fallback"]):
                raise
            self.refused = str(exc)
        return self.calibration

    def fit(self, mono, rs_color, rs_depth, rig: Rig | None = None) -> DepthResult:
        t0 = time.perf_counter()
        selfcal_s = None
        own = self.calibration is not None and rig is self.calibration.rig  # calibrate()'s
        if (
            not own
            and rig is not None
            and {_name(rig, "mono"), _name(rig, "realsense")} <= set(rig.cameras)
        ):
            use, source = rig, {"source": "rig"}
        else:
            cal = self.calibration
            if cal is None and self.refused is not None:  # calibrate() was refused: said once
                return self._fall_back(mono, rs_color, rs_depth, self.refused, t0, warn=False)
            if cal is None:
                if rig is None or _name(rig, "realsense") not in rig.cameras:
                    raise RigkitError(
                        "method 'auto' needs the RealSense intrinsics to self-calibrate "
                        "(--intrinsics realsense=FILE, or --bag) or a calibrated --rig"
                    )
                if rs_color is None:
                    raise RigkitError("method 'auto' needs the RealSense colour image")
                from ..calib.selfcal import SelfCalError, self_calibrate

                try:
                    cal = self_calibrate(
                        [(mono, rs_color, rs_depth)],
                        rig[_name(rig, "realsense")],
                        mono.shape[1::-1],
                        conf=dict(self.conf["selfcal"]),
                    )
                except SelfCalError as exc:
                    if not self.conf["fallback"]:
                        raise
                    return self._fall_back(mono, rs_color, rs_depth, exc, t0)
                selfcal_s = time.perf_counter() - t0
            use = cal.rig
            source = {"source": "selfcal", **cal.summary()}
        res = self._reproject.fit(mono, rs_color, rs_depth, use)
        if self.conf["fill"]:
            res = self._fill(res, mono)
        res.info["rig_source"] = source
        res.info["conf"] = dict(self.conf)
        if selfcal_s is not None:  # the stages of reproject, after the self-calibration
            res.info["timings"] = {"selfcal": selfcal_s, **res.info["timings"]}
            res.info["timings"]["total"] = time.perf_counter() - t0
        return res

    def _fall_back(self, mono, rs_color, rs_depth, exc, t0: float, warn=True) -> DepthResult:
        """The frame does not self-calibrate: ``feature`` with the ``fallback`` preset (checked
        against the feature presets when the fitter was built). warn: log it (once per frame;
        after a refused :meth:`calibrate` the caller has said it once for all frames)."""
        from .feature import FeatureFitter

        preset = self.conf["fallback"]
        selfcal_s = time.perf_counter() - t0
        if warn:
            log.warning("auto: %s; falling back to feature %s for this frame", exc, preset)
        res = FeatureFitter(preset=preset, fill=self.conf["fill"]).fit(mono, rs_color, rs_depth)
        res.info["rig_source"] = fallback_source(preset, str(exc))
        res.info["conf"] = dict(self.conf)
        # the failed self-calibration is a stage of this result too
        res.info["timings"] = {"selfcal": selfcal_s, **res.info["timings"]}
        res.info["timings"]["total"] = time.perf_counter() - t0
        return res

    def _fill(self, res: DepthResult, mono) -> DepthResult:
        """reproject's hole fill (``rigkit.densify.fill_holes``, through
        ``rigkit.densify_auto.fill_auto``), with OUTSIDE pixels too when ``fill_outside``;
        with ``fill_method`` median, each filled pixel the median of three fills; then, with
        ``fill_all``, every pixel of those codes still unknown takes a depth: an OUTSIDE one its
        row's, the rest the nearest (``rigkit.densify.fill_nearest``)."""
        from ..densify import DEFAULT_FILL_CODES, fill_nearest
        from ..densify_auto import fill_auto

        t1 = time.perf_counter()
        codes = DEFAULT_FILL_CODES + ((Support.OUTSIDE,) if self.conf["fill_outside"] else ())
        depth, support = fill_auto(
            res.depth,
            mono,
            res.support,
            reach=int(self.conf["fill_reach"]),
            sigma_color=float(self.conf["fill_sigma"]),
            fill_codes=codes,
            rows_beyond_reach=bool(self.conf["fill_all"]),
            median=self.conf["fill_method"] == "median",
        )
        if self.conf["fill_all"]:
            depth, support = fill_nearest(depth, support, codes)
        info = dict(res.info)
        fill_s = time.perf_counter() - t1
        t = dict(info["timings"])
        total = t.pop("total") + fill_s
        info["timings"] = {**t, "fill": fill_s, "total": total}
        info["counts"] = support_counts(support)
        return DepthResult(depth, support, info)


def fallback_source(preset: str, reason: str) -> dict:
    """``info["rig_source"]`` (and the run record) of a frame that fell back to ``feature``."""
    return {"source": f"feature {preset} (fallback)", "reason": reason}


def _name(rig: Rig, role: str) -> str:
    """The camera of ``role`` in ``rig`` (``Rig.pair`` roles, else the camera of that name)."""
    return rig.roles.get(role, role)
