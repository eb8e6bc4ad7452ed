"""Middlebury rectified stereo pairs with ground-truth disparity for both views.

Each scene becomes a :class:`StereoScene`: the two views, ground-truth disparity and depth for
each (NaN unknown) and a :class:`Rig` with cameras ``left`` (reference) and ``right``.

Disparity conventions (Middlebury): for the left map ``x_right = x_left - d``; for the right map
``x_left = x_right + d``. 2003 PNGs store 4 d, 2005 PNGs 3 d, 0 unknown; 2014 stores float PFM
with inf unknown.

Geometry. 2014 has a real ``calib.txt``: ``Z = baseline * f / (d + doffs)``, and cam1's cx is
cam0's plus doffs. 2003 and 2005 carry no calibration, so we take one focal length
(f = image width in pixels, a 53° field of view) and a pure x baseline (160 mm, the 2005 rig's),
with equal cx. Any fixed f*B reproduces the ground-truth correspondences exactly; only the metric
scale of depth is a convention (docs/decisions.md).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from ..io.depth import read_disparity
from ..io.images import read_image
from ..rig import Rig

# scene name -> (dataset folder, left image, right image, left disp, right disp, png scale)
_LAYOUT = {
    "middlebury2003": ("imL.png", "imR.png", "disp2.png", "disp6.png", 1 / 4),
    "middlebury2005": ("view1.png", "view5.png", "disp1.png", "disp5.png", 1 / 3),
    "middlebury2014q": ("im0.png", "im1.png", "disp0GT.pfm", "disp1GT.pfm", 1.0),
}
DEV_SCENES = ("cones", "teddy", "art", "books", "moebius", "motorcycle")
_UNCALIBRATED_BASELINE = 0.16  # metres


@dataclass
class StereoScene:
    """A rectified pair with ground truth.

    left, right: H x W x 3 uint8 BGR. disp_left, disp_right: H x W float32 pixels, NaN unknown.
    depth_left, depth_right: H x W float32 metres (z), NaN unknown. rig: cameras "left"
    (reference) and "right". nocc_left/right: H x W bool non-occluded masks where the set has
    them (2014), else None. doffs: cx_right - cx_left in pixels. ndisp: the set's published
    disparity search range in pixels, rounded up to a multiple of 16 (64 for 2003, 80 for 2005,
    calib.txt's ndisp for 2014).
    """

    name: str
    left: np.ndarray
    right: np.ndarray
    disp_left: np.ndarray
    disp_right: np.ndarray
    depth_left: np.ndarray
    depth_right: np.ndarray
    rig: Rig
    doffs: float = 0.0
    ndisp: int = 64
    nocc_left: np.ndarray | None = None
    nocc_right: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def fB(self) -> float:
        """Focal length (px) times baseline (m): ``Z = fB / (d + doffs)``."""
        return self.rig["left"].fx * self.rig.baseline("left", "right")


def find_data_root(start: Path | None = None) -> Path | None:
    """The shared data folder: ``$RIGKIT_DATA``, else ``../shared/data`` above the repo."""
    env = os.environ.get("RIGKIT_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    here = Path(start or Path(__file__)).resolve()
    for parent in [here, *here.parents]:
        cand = parent.parent / "shared" / "data"
        if (parent / "pyproject.toml").is_file() and cand.is_dir():
            return cand
    cand = Path.cwd().parent / "shared" / "data"
    return cand if cand.is_dir() else None


def load_scene(name: str, root: Path | None = None) -> StereoScene:
    """Load a dev scene by name (cones, teddy, art, books, moebius, motorcycle)."""
    root = Path(root) if root else find_data_root()
    if root is None:
        raise RigkitError("the shared data folder was not found; set RIGKIT_DATA to its path")
    for ds in _LAYOUT:
        if (root / ds / name).is_dir():
            return load_middlebury(root / ds / name)
    raise RigkitError(f"scene {name!r} is not in {root}; known scenes: {', '.join(DEV_SCENES)}")


def load_middlebury(folder) -> StereoScene:
    """Load one Middlebury scene folder; its layout (2003, 2005, 2014) is recognised from the
    file names, so a copied scene (such as the bundled Motorcycle) loads the same way."""
    folder = Path(folder)
    ds = next((k for k, v in _LAYOUT.items() if (folder / v[0]).is_file()), None)
    if ds is None:
        raise RigkitError(f"{folder} does not hold a Middlebury scene (imL/view1/im0 images)")
    li, ri, ld, rd, scale = _LAYOUT[ds]
    left, right = read_image(folder / li), read_image(folder / ri)
    dl = read_disparity(folder / ld, scale=scale)
    dr = read_disparity(folder / rd, scale=scale)
    h, w = dl.shape
    nocc_l = nocc_r = None
    if ds == "middlebury2014q":
        calib = _read_calib(folder / "calib.txt")
        K0, K1 = calib["cam0"], calib["cam1"]
        doffs, B = calib["doffs"], calib["baseline"] / 1000.0
        ndisp = 16 * math.ceil(calib.get("ndisp", 64) / 16)
        nocc_l = _read_mask(folder / "mask0nocc.png")
        nocc_r = _read_mask(folder / "mask1nocc.png")
    else:
        f = float(w)
        K0 = K1 = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
        doffs, B = 0.0, _UNCALIBRATED_BASELINE
        ndisp = 64 if ds == "middlebury2003" else 80
    rig = Rig(
        {"left": Camera(w, h, K0), "right": Camera(w, h, K1)},
        {"right": (np.eye(3), np.array([-B, 0.0, 0.0]))},
        reference="left",
    )
    fB = K0[0, 0] * B
    with np.errstate(divide="ignore", invalid="ignore"):
        zl = (fB / (dl + doffs)).astype(np.float32)
        zr = (fB / (dr + doffs)).astype(np.float32)
    zl[~(zl > 0) | ~np.isfinite(zl)] = np.nan
    zr[~(zr > 0) | ~np.isfinite(zr)] = np.nan
    return StereoScene(
        name=folder.name,
        left=left,
        right=right,
        disp_left=dl,
        disp_right=dr,
        depth_left=zl,
        depth_right=zr,
        rig=rig,
        doffs=float(doffs),
        ndisp=ndisp,
        nocc_left=nocc_l,
        nocc_right=nocc_r,
        meta={"dataset": ds, "path": str(folder)},
    )


def bundled_scene() -> StereoScene:
    """The Middlebury 2014 Motorcycle pair shipped inside the package (for ``rigkit demo``)."""
    return load_middlebury(Path(__file__).resolve().parents[1] / "data" / "motorcycle")


def _read_calib(path: Path) -> dict:
    if not path.is_file():
        raise RigkitError(f"{path} is missing; a Middlebury 2014 scene needs its calib.txt")
    out = {}
    for line in path.read_text().splitlines():
        if "=" not in line:
            continue
        key, val = (s.strip() for s in line.split("=", 1))
        if val.startswith("["):
            rows = [r.split() for r in val.strip("[]").split(";")]
            out[key] = np.array(rows, dtype=np.float64)
        else:
            out[key] = float(val)
    return out


def _read_mask(path: Path) -> np.ndarray | None:
    if not path.is_file():
        return None
    return read_image(path, grey=True) == 255  # 255 non-occluded, 128 occluded, 0 unknown
