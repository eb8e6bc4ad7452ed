"""``auto``: the calibrated route without a calibration shoot.

With a calibrated rig (cameras ``mono`` and ``realsense``) it is ``reproject``. Without one it
self-calibrates the rig from the frames themselves (``rigkit.calib.selfcal``: matches between
the mono and RealSense colour images, with the RealSense depth, pooled over frames) and then
reprojects with that rig. The RealSense intrinsics must be known: pass a rig holding only the
``realsense`` camera (a one-camera rig file); a rig with both cameras is a calibrated rig.

Use :meth:`AutoFitter.calibrate` once on the first frames of a recording, then :meth:`fit` on
every frame: each costs what ``reproject`` costs. ``fit`` without a prior calibration
self-calibrates from its one frame. ``info["rig_source"]`` says where the rig came from, with
the self-calibration's uncertainty.
"""

from __future__ import annotations

from ..errors import RigkitError
from ..rig import Rig
from . import register
from .base import DepthResult, FitterBase
from .reproject import ReprojectFitter


@register("auto")
class AutoFitter(FitterBase):
    """Reproject with the given rig, or with one self-calibrated from the frames.

    fit(mono H x W x 3 uint8 BGR, rs_color h x w x 3 uint8 BGR, rs_depth h x w float32 metres
    NaN unknown aligned to rs_color, rig) -> DepthResult at H x W, as ``reproject``. rig: a
    calibrated rig (cameras mono and realsense), or a rig with only the ``realsense`` camera
    (its intrinsics) to self-calibrate against, or None after :meth:`calibrate`.

    Options: those of ``reproject`` (``fill`` on by default: a complete depth map), ``frames``
    (how many frames the CLI self-calibrates from, at most) and ``selfcal`` (a dict of options
    over ``rigkit.calib.selfcal.DEFAULTS``; by default fx may be known to 10% instead of 2%).
    """

    # fx known to 10% is enough here: the depth it carries depends on fx and t_z together, which
    # the frames do determine (a rig file for other scenes wants selfcal's 2%)
    default_conf = {
        **ReprojectFitter.default_conf,
        "fill": True,
        "frames": 10,
        "selfcal": {"max_fx_std": 0.10},
    }
    needs_color = True

    def __init__(self, **options):
        super().__init__(**options)
        keys = ReprojectFitter.default_conf
        self._reproject = ReprojectFitter(**{k: v for k, v in self.conf.items() if k in keys})
        self.calibration = None  # a rigkit.calib.selfcal.SelfCal once calibrated

    def calibrate(self, frames, rs_cam, mono_cam=None):
        """Self-calibrate from frames [(mono, rs_color, rs_depth), ...] with the RealSense colour
        camera ``rs_cam`` (and known mono intrinsics ``mono_cam``, else solved for); later
        ``fit`` calls use the result. Returns the SelfCal."""
        from ..calib.selfcal import self_calibrate

        frames = list(frames)
        if not frames:
            raise RigkitError("auto: no frames to self-calibrate from")
        size = frames[0][0].shape[1::-1]
        self.calibration = self_calibrate(
            frames, rs_cam, size, mono_cam, conf=dict(self.conf["selfcal"])
        )
        return self.calibration

    def fit(self, mono, rs_color, rs_depth, rig: Rig | None = None) -> DepthResult:
        if rig is not None and {_name(rig, "mono"), _name(rig, "realsense")} <= set(rig.cameras):
            use, source = rig, {"source": "rig"}
        else:
            cal = self.calibration
            if cal is None:
                if rig is None or _name(rig, "realsense") not in rig.cameras:
                    raise RigkitError(
                        "method 'auto' needs the RealSense intrinsics to self-calibrate "
                        "(--intrinsics realsense=FILE, or --bag) or a calibrated --rig"
                    )
                if rs_color is None:
                    raise RigkitError("method 'auto' needs the RealSense colour image")
                from ..calib.selfcal import self_calibrate

                cal = self_calibrate(
                    [(mono, rs_color, rs_depth)],
                    rig[_name(rig, "realsense")],
                    mono.shape[1::-1],
                    conf=dict(self.conf["selfcal"]),
                )
            use = cal.rig
            source = {"source": "selfcal", **cal.summary()}
        res = self._reproject.fit(mono, rs_color, rs_depth, use)
        res.info["rig_source"] = source
        res.info["conf"] = dict(self.conf)
        return res


def _name(rig: Rig, role: str) -> str:
    """The camera of ``role`` in ``rig`` (``Rig.pair`` roles, else the camera of that name)."""
    return rig.roles.get(role, role)
