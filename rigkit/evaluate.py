"""Accuracy metrics for depth and disparity maps, shared by ``rigkit eval`` and the benchmarks.

All functions take float32 maps with NaN for unknown. A pixel counts as *evaluated* where the
ground truth is known (and the optional mask is true); *covered* where the prediction is known too.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError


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
