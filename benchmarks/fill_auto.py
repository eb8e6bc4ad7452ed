"""``auto``'s fill (every empty mono pixel) against library baselines, on the same input in one run.

Input: Middlebury dev scenes as mono + RealSense frames (``rigkit.compare.realsense_view``, as in
benchmarks/selfcal.py), optionally in the low-texture versions of benchmarks/transfer_middlebury.py
(``--textures``) and with degraded depth of other noise seeds (``--degrade-seeds``). Each frame is
self-calibrated by ``auto`` from that one frame with only the RealSense intrinsics (frames it
refuses fall back to ``robust`` in auto and are skipped here: their fill is robust's), then
reprojected with that rig without fill. Every filler gets the same depth, support codes and mono
image and must give every UNKNOWN, OCCLUDED and OUTSIDE pixel a depth (what ``auto`` fills by
default); a filler that leaves pixels is finished with ``rigkit.densify.fill_nearest``.

Fillers:
  current       rigkit.densify.fill_holes (reach 24 px, the background prior) + fill_nearest:
                auto's fill until this round
  gf-nc         guidedFilter(grey, z * k, 8, 1e-3 * 255^2) / guidedFilter(grey, k, ...) (k: known)
  dt-nc         dtFilter (recursive, sigma spatial 16, colour 16), normalized the same way
  fgs-nc        createFastGlobalSmootherFilter(mono, lambda 100, sigma colour 8), normalized
  fgs-nc-bg     fgs-nc with the background prior's sources (densify's far-side weights)
  slic-plane    a plane in 1/z per SLIC superpixel (``rigkit.fit._superpixel``) through the far-side
                known pixels of that superpixel, least squares then once more without residuals
                over 2 %; holes of superpixels with a plane take it, the rest ``current``
  rows          rigkit.densify_auto.fill_auto without the median (auto's fill_method=guided)
  median        rigkit.densify_auto.fill_auto with the median (auto's default fill)
  median-wide   the same with FGS lambda 100 and DT sigma spatial 100 px (as first measured)
  (and wmf-bg, lin-nc, dt-rest, freespace: see their docstrings)
(``cv2.ximgproc.fastBilateralSolverFilter`` raises "needs to be compiled with EIGEN" in the pip
build: checked and printed at start.)

Reported per frame and on the mean: good rate (share of all ground-truth pixels within 5 %,
``rigkit.evaluate.depth_metrics``) and the good rate of the filled pixels alone; ``robust`` on the
same frame for reference.

usage: PYTHONPATH=$PWD:$PWD/benchmarks .venv/bin/python benchmarks/fill_auto.py
           [--textures original,contrast,blur,patches] [--conditions clean,degraded]
           [--degrade-seeds 0,1,2] [--methods current,planes] [--scenes cones,teddy]
           [--cache /tmp/rigkit-fill-auto-cache]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from rigkit import densify
from rigkit.fit._superpixel import region_planes, slic
from rigkit.support import Support

CODES = (Support.UNKNOWN, Support.OCCLUDED, Support.OUTSIDE)
EPS = 1e-3 * 255**2


def frames(scenes, textures, conditions, seeds, cache: Path):
    """Yield (key, dict of mono, depth, support, gt, mask, robust) per frame; None for a frame
    whose self-calibration auto refuses. Cached as .npz per frame in ``cache``."""
    from transfer_middlebury import low_texture

    from rigkit.calib.selfcal import SelfCalError
    from rigkit.compare import realsense_view
    from rigkit.datasets import load_scene
    from rigkit.fit import FITTERS
    from rigkit.rig import Rig

    cache.mkdir(parents=True, exist_ok=True)
    for name in scenes:
        scene = None
        for texture in textures:
            for cond in conditions:
                for seed in seeds if cond == "degraded" else (0,):
                    key = f"{name}-{texture}-{cond}-{seed}"
                    path = cache / f"{key}-v2.npz"
                    if path.exists():
                        d = dict(np.load(path))
                        yield key, (_loaded(d) if d["ok"] else None)
                        continue
                    scene = scene or load_scene(name)
                    f = realsense_view(scene, scale=0.5, degrade=cond == "degraded", seed=seed)
                    mono, color = low_texture(f.mono, texture), low_texture(f.rs_color, texture)
                    auto = FITTERS["auto"](fill=False)
                    try:
                        auto.calibrate([(mono, color, f.rs_depth)], f.rig["realsense"])
                    except SelfCalError:
                        np.savez(path, ok=False)
                        yield key, None
                        continue
                    res = auto.fit(mono, color, f.rs_depth, Rig({"realsense": f.rig["realsense"]}))
                    rob = FITTERS["feature"]().fit(mono, color, f.rs_depth, f.rig)
                    d = {
                        "ok": True,
                        "rs_depth": f.rs_depth,
                        "rig": json.dumps(auto.calibration.rig.to_dict()),
                        "mono": mono,
                        "depth": res.depth,
                        "support": res.support,
                        "gt": f.gt,
                        "mask": f.mask,
                        "robust": rob.depth,
                    }
                    np.savez(path, **d)
                    yield key, _loaded(d)


def _loaded(d: dict) -> dict:
    from rigkit.rig import Rig

    return {**d, "rig": Rig.from_dict(json.loads(str(d["rig"])))}


# ---------------------------------------------------------------- fillers
# each takes the cached frame d (depth, support, mono, rs_depth, rig) and returns H x W depth
def _want(d):
    return ~(d["depth"] > 0) & np.isin(d["support"], CODES)


def _finish(d, est, base=None):
    """``est`` on the wanted pixels where positive; elsewhere ``base`` (default: the nearest
    known depth, rigkit.densify.fill_nearest)."""
    take = _want(d) & (est > 0)
    if base is None:
        out, sup = d["depth"].copy(), d["support"].copy()
        out[take], sup[take] = est[take], Support.FILLED
        return densify.fill_nearest(out, sup, CODES)[0]
    out = base.copy()
    out[take] = est[take]
    return out


def _z(d):
    return np.where(d["depth"] > 0, d["depth"], 0).astype(np.float32)


def _far(d, r=8):
    """densify's far-side source weights (the background prior) and z times them."""
    return densify.far_side(_z(d), r, 0.1)


def _nc(smooth, w, zw):
    num, den = smooth(zw), smooth(w)
    est = np.zeros_like(num)
    np.divide(num, den, out=est, where=den > 1e-3)
    return est


def _plain(d, smooth):
    k = (d["depth"] > 0).astype(np.float32)
    return _finish(d, _nc(smooth, k, _z(d) * k))


def _grey(d):
    return cv2.cvtColor(d["mono"], cv2.COLOR_BGR2GRAY)


def current(d):
    dd, s = densify.fill_holes(d["depth"], d["mono"], d["support"], fill_codes=CODES)
    return densify.fill_nearest(dd, s, CODES)[0]


def gf_nc(d):
    g = _grey(d)
    return _plain(d, lambda a: cv2.ximgproc.guidedFilter(g, a, 8, EPS))


def dt_nc(d):
    g = _grey(d)
    return _plain(d, lambda a: cv2.ximgproc.dtFilter(g, a, 16.0, 16.0, mode=cv2.ximgproc.DTF_RF))


def _fgs(d, lam=100.0, sigma=8.0):
    return cv2.ximgproc.createFastGlobalSmootherFilter(d["mono"], lam, sigma).filter


def fgs_nc(d):
    return _plain(d, _fgs(d))


def fgs_nc_bg(d):
    return _finish(d, _nc(_fgs(d), *_far(d)))


def wmf_bg(d, r=16, sigma=10.0):
    """cv2.ximgproc.weightedMedianFilter (guide: the mono image) over the far-side sources
    (its mask), where the window holds one; the rest ``current``."""
    src, zsrc = _far(d)
    med = cv2.ximgproc.weightedMedianFilter(
        d["mono"],
        zsrc,
        r,
        sigma=sigma,
        weightType=cv2.ximgproc.WMF_EXP,
        mask=(src > 0).view(np.uint8),
    )
    has = cv2.boxFilter(src, -1, (2 * r + 1, 2 * r + 1), normalize=False) >= 1
    return _finish(d, np.where(has, med, 0), current(d))


def slic_plane(d, n_sp=1200, min_samples=20, tol=0.02):
    """A plane in 1/z per SLIC superpixel through its far-side known pixels (least squares,
    then once more without the samples more than ``tol`` off); the rest ``current``."""
    z = _z(d)
    src, _ = _far(d)
    labels, n = slic(d["mono"], n_sp)
    idx = np.flatnonzero(src.ravel() > 0)
    zz = z.ravel()[idx]
    h, w = z.shape
    coef, _ = region_planes(labels, n, idx, zz, min_samples=min_samples)
    c = coef[labels.ravel()[idx]]
    with np.errstate(invalid="ignore", divide="ignore"):
        pred = 1.0 / (c[:, 0] * (idx % w) + c[:, 1] * (idx // w) + c[:, 2])
        keep = np.abs(pred / zz - 1) <= tol
    coef, _ = region_planes(labels, n, idx[keep], zz[keep], min_samples=min_samples)
    yy, xx = np.mgrid[0:h, 0:w]
    c = coef[labels]
    with np.errstate(invalid="ignore", divide="ignore"):
        est = 1.0 / (c[..., 0] * xx + c[..., 1] * yy + c[..., 2])
    est = np.where(np.isfinite(est) & (est < 2 * z.max()), est, 0).astype(np.float32)
    return _finish(d, est, current(d))


def lin_nc(d, radii=(8, 16, 32, 64), min_n=12, max_res=0.01, clamp=0.3, ridge=0.5):
    """First-order normalized convolution (a local plane in 1/z, weighted least squares over
    box windows of the far-side sources, from moment images): the smallest radius with
    ``min_n`` sources decides; the plane is used where it fits them to ``max_res`` (relative
    RMS) and stays within ``clamp`` of their mean depth, else ``current``."""
    src, _ = _far(d)
    z = _z(d)
    want = _want(d)
    h, w = z.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    W = src.astype(np.float64)
    q = np.where(src > 0, 1.0 / np.where(z > 0, z, 1), 0.0)
    iy, ix = np.nonzero(want)
    est = np.zeros(iy.size)
    done = np.zeros(iy.size, bool)
    for R in radii:
        k = (2 * R + 1, 2 * R + 1)

        def box(a, k=k):
            f = cv2.boxFilter(a, cv2.CV_64F, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
            return f[iy, ix]

        xs, ys = xx / R, yy / R
        s0 = box(W)
        n0 = np.maximum(s0, 1)
        mx, my, mq = box(W * xs) / n0, box(W * ys) / n0, box(W * q) / n0
        cxx = box(W * xs * xs) / n0 - mx * mx + ridge / 12
        cyy = box(W * ys * ys) / n0 - my * my + ridge / 12
        cxy = box(W * xs * ys) / n0 - mx * my
        cxq, cyq = box(W * xs * q) / n0 - mx * mq, box(W * ys * q) / n0 - my * mq
        cqq = box(W * q * q) / n0 - mq * mq
        det = cxx * cyy - cxy * cxy
        with np.errstate(invalid="ignore", divide="ignore"):
            det = np.where(det > 1e-12, det, np.nan)
            a, b = (cyy * cxq - cxy * cyq) / det, (cxx * cyq - cxy * cxq) / det
            rel = np.sqrt(np.maximum(cqq - a * cxq - b * cyq, 0)) / np.maximum(mq, 1e-9)
            qp = mq + a * (ix / R - mx) + b * (iy / R - my)
            zp = 1.0 / np.where(qp > 0, qp, np.nan)
        ok = (s0 >= min_n) & ~done
        fit = ok & np.isfinite(zp) & (rel <= max_res) & (np.abs(zp * mq - 1) <= clamp)
        est[fit] = zp[fit]
        done |= ok
    out = np.zeros(z.shape, np.float32)
    out[iy, ix] = est
    return _finish(d, out, current(d))


def _level0(d):
    """The wanted pixels that fill_holes fills from its full-size guided filter (a far-side
    source within 2 r of them and within ``reach``), as H x W bool."""
    src, _ = _far(d)
    den = cv2.ximgproc.createGuidedFilter(_grey(d), 8, 16.0**2).filter(src)
    dist = cv2.distanceTransform((~(d["depth"] > 0)).view(np.uint8), cv2.DIST_L2, 3)
    return _want(d) & (den > densify.MIN_WEIGHT) & (dist <= 24)


def dt_rest(d, sigma_s=100.0, sigma_c=32.0):
    """``current``, but the pixels it fills beyond its full-size guided filter (coarse levels,
    row background, nearest depth) take the domain transform's (cv2.ximgproc.dtFilter,
    recursive) normalized convolution of the far-side sources instead: an edge-aware
    propagation of unlimited reach."""
    f = cv2.ximgproc.createDTFilter(d["mono"], sigma_s, sigma_c, cv2.ximgproc.DTF_RF)
    est = _nc(f.filter, *_far(d))
    return _finish(d, np.where(_level0(d), 0, est), current(d))


def freespace(d, samples=64, tol=0.03):
    """``current``, then the free-space check: a filled point that the RealSense saw through
    (it projects onto a RealSense pixel measured more than ``tol`` farther) moves along its
    mono ray to the nearest of ``samples`` depths (even in 1/z over the known range) that it
    did not see through."""
    fill = current(d)
    rig, rs_depth = d["rig"], d["rs_depth"]
    T = rig.transform("mono", "realsense")
    iy, ix = np.nonzero(_want(d))
    n = rig["mono"].undistort_points(np.stack([ix, iy], 1).astype(float))
    ray = np.concatenate([n, np.ones((len(n), 1))], 1)
    kz = d["depth"][d["depth"] > 0]
    inv = np.linspace(
        1 / (np.percentile(kz, 99.5) * 1.25), 1 / (np.percentile(kz, 0.5) * 0.8), samples
    )
    h, w = rs_depth.shape

    def seen_through(z, ray):  # z (N, k) metres along rays (N, 3) -> bool (N, k)
        X = (ray[:, None, :] * z[..., None]) @ T[:3, :3].T + T[:3, 3]
        uv = rig["realsense"].project(X.reshape(-1, 3)).reshape(*z.shape, 2)
        with np.errstate(invalid="ignore"):
            u, v = np.round(uv[..., 0]), np.round(uv[..., 1])
            inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        D = np.full(z.shape, np.nan)
        D[inside] = rs_depth[v[inside].astype(int), u[inside].astype(int)]
        with np.errstate(invalid="ignore"):
            return inside & (X[..., 2] < D * (1 - tol))

    zf = fill[iy, ix].astype(np.float64)
    bad = np.flatnonzero(seen_through(zf[:, None], ray)[:, 0])
    out = fill.copy()
    if bad.size:
        st = seen_through(np.broadcast_to(1 / inv, (bad.size, samples)).copy(), ray[bad])
        gap = np.abs(inv[None, :] - 1 / zf[bad, None])
        gap[st] = np.inf
        j = np.argmin(gap, 1)
        ok = np.isfinite(gap[np.arange(bad.size), j])
        out[iy[bad[ok]], ix[bad[ok]]] = (1 / inv[j[ok]]).astype(np.float32)
    return out


def rows(d, median=False):
    """rigkit.densify_auto.fill_auto (rows beyond reach), then fill_nearest: auto's fill with
    --set fill_method=guided; ``median``: auto's default fill (fill_method=median)."""
    from rigkit.densify_auto import fill_auto

    dd, s = fill_auto(
        d["depth"], d["mono"], d["support"], fill_codes=CODES, rows_beyond_reach=True, median=median
    )
    return densify.fill_nearest(dd, s, CODES)[0]


def median(d):
    return rows(d, median=True)


def median_wide(d):
    """``median`` with the global filters as first measured: FGS lambda 100, DT sigma
    spatial 100 px (rigkit.densify_auto's constants before they were made local)."""
    from rigkit import densify_auto as da

    keep = da.FGS_LAMBDA, da.DT_SIGMA_S
    da.FGS_LAMBDA, da.DT_SIGMA_S = 100.0, 100.0
    try:
        return rows(d, median=True)
    finally:
        da.FGS_LAMBDA, da.DT_SIGMA_S = keep


METHODS = {
    "current": current,
    "rows": rows,
    "median": median,
    "median-wide": median_wide,
    "gf-nc": gf_nc,
    "dt-nc": dt_nc,
    "fgs-nc": fgs_nc,
    "fgs-nc-bg": fgs_nc_bg,
    "wmf-bg": wmf_bg,
    "slic-plane": slic_plane,
    "lin-nc": lin_nc,
    "dt-rest": dt_rest,
    "freespace": freespace,
}


def stages(d, out) -> dict:
    """Share of the evaluated pixels and of good ones (within 5 %) among the wanted pixels by
    the stage of ``current`` that fills them: the full-size guided filter, the rest within
    ``reach`` (coarse levels, row background, nearest), and beyond ``reach`` (fill_nearest)."""
    ev = d["mask"] & np.isfinite(d["gt"]) & (d["gt"] > 0)
    n = max(int(ev.sum()), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = ev & (np.abs(out / d["gt"] - 1) <= 0.05)
    l0 = _level0(d)
    dist = cv2.distanceTransform((~(d["depth"] > 0)).view(np.uint8), cv2.DIST_L2, 3)
    want = _want(d)
    parts = {"guided": l0, "coarse": want & ~l0 & (dist <= 24), "beyond": want & (dist > 24)}
    return {k: ((ev & m).sum() / n, (ok & m).sum() / n) for k, m in parts.items()}


def good(depth, gt, mask, where=None):
    """(good rate over all ground-truth pixels, good rate over those in ``where``)."""
    ev = mask & np.isfinite(gt) & (gt > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = ev & (np.abs(depth / gt - 1) <= 0.05)
    sub = ev if where is None else ev & where
    return float(ok.sum() / max(int(ev.sum()), 1)), float((ok & sub).sum() / max(int(sub.sum()), 1))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenes", default="cones,teddy,art,books,moebius,motorcycle")
    p.add_argument("--textures", default="original")
    p.add_argument("--conditions", default="clean,degraded")
    p.add_argument("--degrade-seeds", default="0")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--cache", type=Path, default=Path("/tmp/rigkit-fill-auto-cache"))
    a = p.parse_args(argv)
    try:
        cv2.ximgproc.createFastBilateralSolverFilter(np.zeros((8, 8, 3), np.uint8), 8, 8, 8)
    except cv2.error as exc:
        print(f"# fastBilateralSolverFilter unavailable: {str(exc).strip().splitlines()[-1]}")
    methods = a.methods.split(",")
    rows = []
    print("| frame | robust | " + " | ".join(methods) + " | filled share |")
    print("| --- | ---: |" + " ---: |" * (len(methods) + 1))
    for key, d in frames(
        a.scenes.split(","),
        a.textures.split(","),
        a.conditions.split(","),
        [int(s) for s in a.degrade_seeds.split(",")],
        a.cache,
    ):
        if d is None:
            print(f"# {key}: auto's self-calibration refused (falls back to robust): skipped")
            continue
        holes = ~(d["depth"] > 0)
        row = {"key": key, "robust": good(d["robust"], d["gt"], d["mask"])[0]}
        row["share"] = float((holes & d["mask"]).sum() / d["mask"].sum())
        for m in methods:
            t0 = time.perf_counter()
            out = METHODS[m](d)
            row[m + " s"] = time.perf_counter() - t0
            row[m], row[m + " holes"] = good(out, d["gt"], d["mask"], holes)
            if m == "current":
                row["stages"] = stages(d, out)
        rows.append(row)
        print(
            f"| {key} | {row['robust']:.3f} | "
            + " | ".join(f"{row[m]:.3f} ({row[m + ' holes']:.3f})" for m in methods)
            + f" | {row['share']:.3f} |",
            flush=True,
        )
    for cond in a.conditions.split(","):
        rs = [r for r in rows if f"-{cond}-" in r["key"]]
        if not rs:
            continue
        rob = np.array([r["robust"] for r in rs])
        print(f"\nmean ({cond}, {len(rs)} frames): robust {rob.mean():.4f}")
        print("| filler | good | filled good | − robust | − robust, worst | ms (median) |")
        print("| --- | ---: | ---: | ---: | ---: | ---: |")
        for m in methods:
            g = np.array([r[m] for r in rs])
            print(
                f"| {m} | {g.mean():.4f} | {np.mean([r[m + ' holes'] for r in rs]):.3f} | "
                f"{(g - rob).mean():+.4f} | {(g - rob).min():+.4f} | "
                f"{np.median([r[m + ' s'] for r in rs]) * 1000:.0f} |"
            )
        if all("stages" in r for r in rs):
            st = {k: np.mean([r["stages"][k] for r in rs], axis=0) for k in rs[0]["stages"]}
            print(
                "current's filled pixels by stage (share of all; good): "
                + ", ".join(
                    f"{k} {v[0]:.3f} ({v[1]:.3f}, {v[1] / max(v[0], 1e-9):.0%})"
                    for k, v in st.items()
                )
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
