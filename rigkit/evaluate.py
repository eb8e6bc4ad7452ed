"""Accuracy metrics for depth and disparity maps, shared by ``rigkit eval`` and the benchmarks.

All functions take float32 maps with NaN for unknown. A pixel counts as *evaluated* where the
ground truth is known (and the optional mask is true); *covered* where the prediction is known too.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError, given_by


def _valid(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None):
    pred, gt = np.asarray(pred, np.float32), np.asarray(gt, np.float32)
    if pred.shape != gt.shape:
        raise InputError(f"pred has shape {pred.shape} but gt has shape {gt.shape}")
    ev = np.isfinite(gt) & (gt > 0)
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != gt.shape:
            raise InputError(f"mask has shape {mask.shape} but gt has shape {gt.shape}")
        ev &= mask
    cov = ev & np.isfinite(pred) & (pred > 0)
    return pred, gt, ev, cov


def depth_metrics(pred, gt, mask=None, good_threshold: float = 0.05) -> dict:
    """Standard depth metrics of ``pred`` against ``gt`` (both H x W float32 metres).

    Returns a dict: n (evaluated pixels), coverage (covered / evaluated), abs_rel (mean |Δz|/z over
    covered), rmse (metres, covered), median_rel (median |Δz|/z, covered), median_abs (metres),
    delta1 (share of covered with max(p/g, g/p) < 1.25), good_rate (share of *evaluated* pixels
    within ``good_threshold`` relative error: missing counts as not good).
    NaN where a metric has no pixels.
    """
    pred, gt, ev, cov = _valid(pred, gt, mask)
    n, c = int(ev.sum()), int(cov.sum())
    out = {"n": n, "coverage": c / n if n else float("nan")}
    if c == 0:
        out.update(
            abs_rel=np.nan,
            rmse=np.nan,
            median_rel=np.nan,
            median_abs=np.nan,
            delta1=np.nan,
            good_rate=0.0 if n else np.nan,
        )
        return {k: float(v) if k != "n" else v for k, v in out.items()}
    p, g = pred[cov].astype(np.float64), gt[cov].astype(np.float64)
    err = np.abs(p - g)
    rel = err / g
    ratio = np.maximum(p / g, g / p)
    out.update(
        abs_rel=float(rel.mean()),
        rmse=float(np.sqrt(np.mean(err**2))),
        median_rel=float(np.median(rel)),
        median_abs=float(np.median(err)),
        delta1=float(np.mean(ratio < 1.25)),
        good_rate=float(np.sum(rel <= good_threshold) / n),
    )
    return out


def bad_pixel_rate(pred_disp, gt_disp, threshold: float = 2.0, mask=None) -> dict:
    """Middlebury bad-N for disparity (pixels): share of evaluated pixels off by more than
    ``threshold``, **invalid predictions counted as bad** so sparse output does not look good.

    Returns bad (that share), invalid (share of evaluated pixels with no prediction), n.
    """
    pred = np.asarray(pred_disp, np.float32)
    gt = np.asarray(gt_disp, np.float32)
    if pred.shape != gt.shape:
        raise InputError(f"pred_disp has shape {pred.shape} but gt_disp has shape {gt.shape}")
    ev = np.isfinite(gt)
    if mask is not None:
        ev &= np.asarray(mask, bool)
    n = int(ev.sum())
    if n == 0:
        return {"bad": float("nan"), "invalid": float("nan"), "n": 0}
    have = ev & np.isfinite(pred)
    bad = ev & ~(have & (np.abs(pred - gt) <= threshold))
    return {"bad": float(bad.sum() / n), "invalid": float((ev & ~have).sum() / n), "n": n}


METRIC_COLUMNS = [  # (key, header, format)
    ("coverage", "coverage", "{:8.1%}"),
    ("abs_rel", "AbsRel", "{:8.4f}"),
    ("rmse", "RMSE[m]", "{:8.4f}"),
    ("median_rel", "MedRel", "{:8.4f}"),
    ("delta1", "d<1.25", "{:8.1%}"),
    ("good_rate", "good", "{:8.1%}"),
]


def camera_offset_px(a, b) -> float:
    """How far apart two cameras put the same ray: the largest distance (pixels) between where
    camera ``a`` and camera ``b`` see the rays of ``a``'s pixels, over a 17 x 13 grid spanning
    ``a``'s image (corners included). ``inf`` when the image sizes differ. a, b: ``Camera``."""
    if a.size != b.size:
        return float("inf")
    w, h = a.size
    u, v = np.meshgrid(np.linspace(0, w - 1, 17), np.linspace(0, h - 1, 13))
    px = np.column_stack([u.ravel(), v.ravel()])
    n = a.undistort_points(px)
    back = b.project(np.column_stack([n, np.ones(len(n))]))
    return float(np.max(np.linalg.norm(back - px, axis=1)))


CAMERA_TOLERANCE_PX = 0.5  # two depth maps whose cameras agree this well are one pixel grid


def check_same_camera(pred_path, gt_path) -> None:
    """Refuse (InputError, one sentence) a prediction whose recorded camera (``NAME.rig.yaml``
    beside it) differs from the ground truth's by more than ``CAMERA_TOLERANCE_PX`` anywhere in
    the image. Nothing is checked when either file has no recorded camera."""
    from .io import depth_camera_path, read_depth_camera

    a, b = read_depth_camera(pred_path), read_depth_camera(gt_path)
    if a is None or b is None:
        return
    off = camera_offset_px(a, b)
    if off > CAMERA_TOLERANCE_PX:
        apart = "" if np.isinf(off) else f"; the same ray lands up to {off:.1f} px apart"
        raise InputError(
            f"{pred_path} lies on another camera than its ground truth {gt_path} ("
            f"{_describe(a)} in {depth_camera_path(pred_path).name} against {_describe(b)} in "
            f"{depth_camera_path(gt_path).name}{apart}), so its pixels do not line up with the "
            "truth's: write the prediction on the ground truth's camera (rigkit stereo does so "
            "unless --rectified-grid is given)"
        )


def _describe(cam) -> str:
    return f"{cam.width}x{cam.height}, fx {cam.fx:.1f}, cx {cam.cx:.1f}, cy {cam.cy:.1f}"


def evaluate_files(
    frames, scale: float = 0.001, gt_scale: float | None = None, good_threshold: float = 0.05
) -> dict:
    """Metrics for paired files. frames: iterable of dicts with "pred", "gt" and optional "mask"
    paths. Returns {"frames": {stem: metrics}, "overall": metrics over all pixels pooled}.
    A pair whose recorded cameras differ is refused (:func:`check_same_camera`)."""
    from .io import read_depth, read_image

    per, preds, gts, masks, done = {}, [], [], [], []
    for fr in frames:
        check_same_camera(fr["pred"], fr["gt"])
        with given_by("--pred"):
            pred = read_depth(fr["pred"], scale=scale)
        with given_by("--gt"):
            gt = read_depth(fr["gt"], scale=gt_scale or scale)
        if pred.shape != gt.shape:
            raise InputError(
                f"--pred {fr['pred']} is {pred.shape[1]}x{pred.shape[0]} but its ground truth "
                f"--gt {fr['gt']} is {gt.shape[1]}x{gt.shape[0]}"
            )
        with given_by("--mask"):
            mask = read_image(fr["mask"], grey=True) > 0 if "mask" in fr else None
        if mask is not None and mask.shape != gt.shape:
            raise InputError(
                f"--mask {fr['mask']} is {mask.shape[1]}x{mask.shape[0]} but the depth maps "
                f"are {gt.shape[1]}x{gt.shape[0]}"
            )
        per[fr["pred"].stem] = depth_metrics(pred, gt, mask, good_threshold)
        done.append(fr)
        preds.append(pred.ravel())
        gts.append(gt.ravel())
        masks.append(np.ones(gt.size, bool) if mask is None else mask.ravel())
    overall = depth_metrics(
        np.concatenate(preds), np.concatenate(gts), np.concatenate(masks), good_threshold
    )
    if per and overall["n"] == 0:  # all-NaN metrics with exit 0 would pass for a result
        where = "inside --mask " if any("mask" in fr for fr in done) else ""
        raise InputError(
            f"--gt holds no known depth {where}in any of its {len(per)} frame(s) (first: "
            f"{done[0]['gt']}), so there is nothing to evaluate; check --gt and --gt-depth-scale"
        )
    return {"frames": per, "overall": overall}


def format_rows(rows, first: str = "frame", seconds: bool = False) -> str:
    """A plain-text table of metrics: rows is a list of (name, metrics dict). With ``seconds``,
    a last column shows each row's ``"seconds"`` entry in milliseconds."""
    head = f"{first:<24}" + "".join(f"{h:>9}" for _, h, _ in METRIC_COLUMNS)
    head += f"{'time':>9}" if seconds else ""
    lines = [head, "-" * len(head)]
    for name, m in rows:
        cells = "".join(
            " " + (fmt.format(m[k]) if np.isfinite(m[k]) else f"{'-':>8}")
            for k, _, fmt in METRIC_COLUMNS
        )
        if seconds:
            cells += f" {m['seconds'] * 1000:6.0f}ms"
        lines.append(f"{name[:24]:<24}{cells}")
    return "\n".join(lines)


def format_table(report: dict) -> str:
    """The table of an :func:`evaluate_files` report: a row per frame, then the pooled row."""
    rows = list(report["frames"].items())
    if len(rows) > 1 or not rows:
        rows.append(("overall", report["overall"]))
    return format_rows(rows)


def nonoccluded_mask(disp_left, disp_right, tol: float = 1.0) -> np.ndarray:
    """Left-view pixels seen by both cameras, from ground truth for both views (Middlebury
    2003/2005 ship no occlusion masks).

    disp_left, disp_right: H x W float32 px, NaN unknown, ``x_right = x_left - d``. A left pixel
    is non-occluded when its match lies inside the right image and the right map's disparity
    there (at the nearest pixel) agrees within ``tol`` px. Returns H x W bool.
    """
    dl = np.asarray(disp_left, np.float32)
    dr = np.asarray(disp_right, np.float32)
    if dl.shape != dr.shape or dl.ndim != 2:
        raise InputError(f"disp_left {dl.shape} and disp_right {dr.shape} must be one H x W shape")
    h, w = dl.shape
    with np.errstate(invalid="ignore"):
        xr = np.round(np.arange(w, dtype=np.float32)[None, :] - dl)
        inside = np.isfinite(dl) & (xr >= 0) & (xr <= w - 1)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    back = np.full((h, w), np.nan, np.float32)
    back[inside] = dr[rows[inside], xr[inside].astype(np.intp)]
    with np.errstate(invalid="ignore"):
        return inside & (np.abs(back - dl) <= tol)
