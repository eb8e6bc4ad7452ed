"""The one interface every depth-fitting method implements, and its result type."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from ..errors import InputError
from ..options import Option, check
from ..rig import Rig
from ..support import Support  # noqa: F401  (re-exported: rigkit.fit.base.Support)
from ..viz import fit_preview

# The shared timing stage names (seconds under info["timings"]); a method uses those it has.
STAGES = (
    "selfcal",  # auto: self-calibrating the rig from the frame
    "rectify",  # stereo: remapping the pair
    "outliers",  # feature: dropping RealSense depth its neighbours do not corroborate
    "resize",  # feature: the mono image to the working size
    "match",  # feature matching (feature), disparity search (stereo)
    "transfer",  # feature: carrying the depth across
    "reproject",  # reproject: the z-buffered reprojection
    "superpixels",  # feature: SLIC
    "fill",  # hole filling (feature, reproject)
    "filter",  # stereo: the fill or WLS filter of the disparity
    "upsample",  # feature: enlarging to full size
    "total",  # every method: the whole call
)


def support_counts(support: np.ndarray) -> dict[str, int]:
    """Pixels per :class:`Support` code, keyed by its lower-case name (``info["counts"]``)."""
    return {s.name.lower(): int(np.count_nonzero(support == s)) for s in Support}


@dataclass
class DepthResult:
    """Depth for the mono camera.

    depth: H x W float32 metres at the mono camera's full resolution, NaN unknown.
    support: H x W uint8 :class:`Support` codes.
    info: the schema every method shares (stereo's ``StereoResult`` too):
      ``info["timings"]``: stage -> seconds, with the stage names of :data:`STAGES` and always
      ``"total"``; ``info["counts"]``: name -> number (for fitters, pixels per Support code,
      lower-case: ``"observed"``, ``"filled"``, ...); ``info["conf"]``: the resolved
      configuration. Method-specific entries (``"diagnostics"``, ``"rig_source"``) sit beside.
    """

    depth: np.ndarray
    support: np.ndarray
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.depth.dtype != np.float32 or self.depth.ndim != 2:
            raise InputError(
                f"depth must be H x W float32, got {self.depth.dtype} {self.depth.shape}"
            )
        if self.support.shape != self.depth.shape:
            raise InputError("support must have the same shape as depth")


@runtime_checkable
class DepthFitter(Protocol):
    """A method that turns a RealSense frame into depth for the mono camera.

    ``fit(mono, rs_color, rs_depth, rig)``: mono H x W x 3 uint8 BGR at full resolution;
    rs_color h x w x 3 uint8 BGR (may be None for methods that do not need it); rs_depth h x w
    float32 metres aligned to rs_color, NaN unknown; rig the calibrated rig or None: any two
    cameras by name through ``rig.pair(mono=..., realsense=...)`` (or a rig whose cameras are
    called ``mono`` and ``realsense``).

    ``needs_rig`` / ``needs_color``: whether ``fit`` refuses a missing rig / RealSense colour
    image, so a caller can say what is missing before any work starts.
    """

    name: ClassVar[str]
    default_conf: ClassVar[dict]
    needs_rig: ClassVar[bool]
    needs_color: ClassVar[bool]
    conf: dict

    def fit(
        self,
        mono: np.ndarray,
        rs_color: np.ndarray | None,
        rs_depth: np.ndarray,
        rig: Rig | None = None,
    ) -> DepthResult: ...


def merge_conf(default: dict, options: dict[str, Any], method: str) -> dict:
    """Merge user ``options`` over ``default``; an unknown key is an error naming it."""
    unknown = sorted(set(options) - set(default))
    if unknown:
        raise InputError(
            f"unknown option(s) {', '.join(unknown)} for method {method!r}; "
            f"known: {', '.join(sorted(default))}"
        )
    return {**default, **options}


class FitterBase:
    """Shared plumbing for fitters: option merging over ``default_conf``, presets, a preview.

    A subclass declares its ``options`` (name -> :class:`rigkit.options.Option`: type, range,
    help) and sets ``default_conf`` (and optionally ``presets``: name -> partial conf, applied
    under the user's options), then implements ``fit``. Every value is checked against its
    declaration when the fitter is built, so a bad one is refused before any work.
    ``needs_rig`` / ``needs_color`` let the CLI say what is missing before any work starts.
    """

    name: ClassVar[str] = "?"
    options: ClassVar[dict[str, Option]] = {}
    default_conf: ClassVar[dict] = {}
    presets: ClassVar[dict[str, dict]] = {}
    needs_rig: ClassVar[bool] = False
    needs_color: ClassVar[bool] = False

    def __init__(self, **options):
        preset = options.pop("preset", None)
        base = dict(self.default_conf)
        if preset is not None:
            if preset not in self.presets:
                known = ", ".join(sorted(self.presets)) or "none"
                raise InputError(
                    f"unknown preset {preset!r} for method {self.name!r}; known: {known}"
                )
            base.update(self.presets[preset])
        self.conf = merge_conf(base, options, self.name)
        check(self.options, options, f"method {self.name!r}")
        if preset is not None:
            self.conf["preset"] = preset

    def preview(self, result: DepthResult, mono, rs_color, rs_depth) -> np.ndarray:
        """Side-by-side picture: mono image | fitted depth | support codes, with the depth's
        colour bar (metres) and the support legend under them (H x W x 3 uint8)."""
        return fit_preview(self.name, result.depth, result.support, mono)
