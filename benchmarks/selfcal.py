"""Self-calibration (`rigkit selfcal`, `rigkit fit --method auto`): the figures of docs/selfcal.md.

Parts (all by default, or name some with --parts):
  synthetic   rigs from rigkit.calib.selfcal_synthetic: a textured room 0.6-5 m, 5 frames, mono
              1920x1200 with k1 = -0.06, RealSense 640x480 with degraded depth, ~50 mm and ~2
              degrees apart (each seed draws its own RealSense pose, frame subset and depth
              noise). Known intrinsics: rotation and translation error; unknown: fx error; for
              both, whether the reported 1-sigma covers the true error.
  drift       the seed-0 rig given as --rig after turning it by 1 degree and moving it 10 mm, and
              unchanged: the drift reported against the truth.
  speed       selfcal of 5 frames, medians of --repeats runs, on all cores and on one.
  middlebury  the six dev scenes, one frame each, only the RealSense intrinsics given: auto
              against reproject with the true rig and against feature robust and paper;
              --textures and --degrade-seeds add unseen variants (low texture, other noise).

The mono renders (1920x1200, the slow part) are cached in --cache; the RealSense views are
rendered for each seed (its pose differs). (Over 400 lines: the four parts of issue 15's
closing figures share the setup and the argument parsing, so they stay in one script.)

usage: .venv/bin/python benchmarks/selfcal.py [--parts synthetic,drift,speed,middlebury]
           [--seeds 20] [--first-seed 0] [--jobs 2] [--cache /tmp/rigkit-selfcal-cache]
           [--json out.json]
           [--textures original,contrast,blur,patches] [--degrade-seeds 0,1,2]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from rigkit.calib import selfcal_synthetic as ss
from rigkit.calib.selfcal import self_calibrate
from rigkit.calib.selfcal_boot import DEPTHS, angle_deg
from rigkit.rig import Rig

MONO_SIZE = (1920, 1200)
POOL = 10  # mono poses rendered once; each seed uses 5 of them
N_FRAMES = 5


def mono_pool(cache: Path):
    """The room, its POOL world poses and the mono renders (cached as .npz)."""
    scene = ss.room(0)
    poses = ss.world_poses(POOL, seed=0)
    rig = ss.true_rig(seed=0)
    path = cache / "mono_pool_v1.npz"
    if path.exists():
        monos = list(np.load(path)["monos"])
    else:
        cache.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        monos = ss.render_mono(rig, poses, scene)
        np.savez(path, monos=np.stack(monos))
        print(f"# rendered {POOL} mono views in {time.perf_counter() - t0:.0f} s -> {path}")
    return scene, poses, monos


def seed_frames(seed: int, scene, poses, monos):
    """(true rig, frames) of one seed: its own RealSense pose, 5 of the pool's poses, its own
    depth noise."""
    rig = ss.true_rig(seed=seed)
    pick = np.random.default_rng(seed).choice(POOL, N_FRAMES, replace=False)
    rs = ss.render_realsense(rig, [poses[i] for i in pick], scene, degrade_seed=seed)
    return rig, [(monos[i], c, d) for i, (c, d) in zip(pick, rs, strict=True)]


def axis_px(rig: Rig) -> np.ndarray:
    """Mono pixels (3, 2) of the points 1, 3 and 10 m along the RealSense's optical axis."""
    T = rig.transform("realsense", "mono")
    X = np.array([[0, 0, d] for d in DEPTHS], float) @ T[:3, :3].T + T[:3, 3]
    return rig["mono"].project(X)


def errors(true: Rig, est: Rig) -> dict:
    T0, T1 = true.transform("mono", "realsense"), est.transform("mono", "realsense")
    px = np.linalg.norm(axis_px(est) - axis_px(true), axis=1)
    return {
        "rotation_deg": angle_deg(T1[:3, :3], T0[:3, :3]),
        "translation_mm": float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) * 1000),
        # per axis of the rig's t (the RealSense's position in its own frame), in mm
        "translation_mm_xyz": [float(v) for v in np.abs(T1[:3, 3] - T0[:3, 3]) * 1000],
        "fx_pct": float(abs(est["mono"].fx / true["mono"].fx - 1) * 100),
        **{f"px_at_{d:g}m": float(v) for d, v in zip(DEPTHS, px, strict=True)},
    }


def seed_rows(seed: int, cache: Path, conf: dict | None = None) -> list[dict]:
    """Self-calibrate one seed's frames with known and with unknown mono intrinsics."""
    scene, poses, monos = mono_pool(cache)
    rig, frames = seed_frames(seed, scene, poses, monos)
    rows = []
    for mode in ("known", "unknown"):
        t0 = time.perf_counter()
        res = self_calibrate(
            frames, rig["realsense"], MONO_SIZE, rig["mono"] if mode == "known" else None, conf=conf
        )
        rows.append(
            {
                "seed": seed,
                "mode": mode,
                "err": errors(rig, res.rig),
                "sigma": res.sigma,
                "rms": res.rms_px,
                "points": res.n_points,
                "seconds": time.perf_counter() - t0,
                "fixed": res.fixed,
            }
        )
    return rows


def synthetic(seeds, cache: Path, conf: dict | None = None, jobs: int = 1) -> list[dict]:
    """``jobs`` > 1 runs that many seeds side by side in worker processes (the per-seed
    seconds then include their competition for the cores)."""
    from concurrent.futures import ProcessPoolExecutor

    mono_pool(cache)  # render the cache once, before any worker needs it
    rows = []
    print("| seed | mode | rot err ° | σ | trans err mm | σ | fx err % | σ | RMS px | points | s |")
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    seeds = list(seeds)
    if jobs > 1:
        pool = ProcessPoolExecutor(jobs)
        results = pool.map(seed_rows, seeds, [cache] * len(seeds), [conf] * len(seeds))
    else:
        pool, results = None, (seed_rows(seed, cache, conf) for seed in seeds)
    for got in results:
        for r in got:
            e, s = r["err"], r["sigma"]
            rows.append(r)
            print(
                f"| {r['seed']} | {r['mode']} | {e['rotation_deg']:.4f} | "
                f"{s['rotation_deg']:.4f} | {e['translation_mm']:.3f} | "
                f"{s['translation_mm']:.3f} | {e['fx_pct']:.4f} | "
                f"{s['fx_pct']:.4f} | {r['rms']:.3f} | {r['points']} | {r['seconds']:.1f} |",
                flush=True,
            )
    if pool is not None:
        pool.shutdown()
    for mode in ("known", "unknown"):
        rs = [r for r in rows if r["mode"] == mode]
        print(f"\n{mode} intrinsics over {len(rs)} seeds:")
        for k in ("rotation_deg", "translation_mm", "fx_pct", *(f"px_at_{d:g}m" for d in DEPTHS)):
            if mode == "known" and k == "fx_pct":
                continue
            err = np.array([r["err"][k] for r in rs])
            sig = np.array([r["sigma"][k] for r in rs])
            print(
                f"  {k}: max error {err.max():.4f}, median {np.median(err):.4f}; 1-sigma covers "
                f"the error in {int(np.sum(err <= sig))} of {len(rs)} (median sigma "
                f"{np.median(sig):.4f}, median error / sigma {np.median(err / sig):.2f})"
            )
        if all("translation_mm_xyz" in r["sigma"] for r in rs):
            err = np.array([r["err"]["translation_mm_xyz"] for r in rs])
            sig = np.array([r["sigma"]["translation_mm_xyz"] for r in rs])
            print(
                "  translation per axis x, y, z: 1-sigma covers the error in "
                + ", ".join(f"{int(v)}" for v in np.sum(err <= sig, axis=0))
                + f" of {len(rs)} (median error / sigma "
                + ", ".join(f"{v:.2f}" for v in np.median(err / sig, axis=0))
                + ")"
            )
    return rows


def moved(rig: Rig, degrees: float, mm: float) -> Rig:
    """The rig with the RealSense turned by ``degrees`` (axis (1, 1, 0)) and moved ``mm``
    along (1, -1, 1) / sqrt(3)."""
    dR = cv2.Rodrigues(np.array([1.0, 1.0, 0.0]) / np.sqrt(2) * np.deg2rad(degrees))[0]
    R, t = rig.poses["realsense"]
    dt = np.array([1.0, -1.0, 1.0]) / np.sqrt(3) * mm / 1000
    return Rig(dict(rig.cameras), {"realsense": (dR @ R, t + dt)}, "mono")


def drift(cache: Path) -> list[dict]:
    scene, poses, monos = mono_pool(cache)
    rig, frames = seed_frames(0, scene, poses, monos)
    rows = []
    print("\n| start rig | reported rotation ° (σ) | reported translation mm (σ) | moved? |")
    print("| --- | ---: | ---: | --- |")
    for label, start in (("true rig", rig), ("turned 1°, moved 10 mm", moved(rig, 1.0, 10.0))):
        d = self_calibrate(frames, rig["realsense"], MONO_SIZE, start=start).drift
        rows.append({"start": label, **d})
        print(
            f"| {label} | {d['rotation_deg']:.4f} ({d['rotation_sigma_deg']:.4f}) | "
            f"{d['translation_mm']:.3f} ({d['translation_sigma_mm']:.3f}) | {d['moved']} |"
        )
    return rows


def speed(cache: Path, repeats: int) -> dict:
    """selfcal of 5 frames (all threads and one), SIFT at 640x480 as the machine's pace (92 ms
    quoted in FACTS.md), and auto's per-frame cost after calibrating against reproject's."""
    from rigkit.fit import FITTERS

    scene, poses, monos = mono_pool(cache)
    rig, frames = seed_frames(0, scene, poses, monos)
    out = {}
    n_all = cv2.getNumThreads()
    grey = cv2.cvtColor(frames[0][1], cv2.COLOR_BGR2GRAY)
    sift = cv2.SIFT_create()
    for mode in ("known", "unknown"):
        for threads in (n_all, 1):
            cv2.setNumThreads(threads)
            ts, ref = [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                sift.detectAndCompute(grey, None)
                ref.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                self_calibrate(
                    frames, rig["realsense"], MONO_SIZE, rig["mono"] if mode == "known" else None
                )
                ts.append(time.perf_counter() - t0)
            out[f"{mode}, {threads} thread(s)"] = float(np.median(ts))
            out[f"SIFT 640x480 reference during {mode}, {threads}"] = float(np.median(ref))
    cv2.setNumThreads(n_all)
    auto = FITTERS["auto"](fill=False)
    auto.calibrate(frames, rig["realsense"])
    # the same rig for the filled variants: auto's default fill, its median fill, reproject's
    fitters = {
        "auto per frame after calibration": (auto, False),
        "reproject per frame": (FITTERS["reproject"](), True),
        "auto + fill per frame": (FITTERS["auto"](), False),
        "auto + fill median per frame": (FITTERS["auto"](fill_method="median"), False),
        "reproject + fill per frame": (FITTERS["reproject"](fill=True), True),
    }
    for f, _ in fitters.values():
        f.calibration = auto.calibration
    times = {k: [] for k in fitters}
    for k in range(max(repeats, 5) * len(frames)):  # interleaved, warm (JIT compiled)
        mono, color, depth = frames[k % len(frames)]
        for label, (f, needs_rig) in fitters.items():
            t0 = time.perf_counter()
            f.fit(mono, color, depth, auto.calibration.rig if needs_rig else None)
            times[label].append(time.perf_counter() - t0)
    for label, ts in times.items():
        out[label] = float(np.median(ts[len(frames) :]))
    print("\n| timing (median) | s |")
    print("| --- | ---: |")
    for k, v in out.items():
        print(f"| {k} | {v:.3f} |")
    ratio = out["auto per frame after calibration"] / out["reproject per frame"]
    print(f"auto / reproject per frame: {ratio:.2f}")
    for fill in ("auto + fill per frame", "auto + fill median per frame"):
        print(f"{fill} / reproject + fill: {out[fill] / out['reproject + fill per frame']:.2f}")
    return out


def middlebury(
    selfcal_conf: dict | None = None, textures=("original",), degrade_seeds=(0,)
) -> list[dict]:
    """auto (RealSense intrinsics only, one frame) against reproject with the true rig, both
    without and with hole filling, and feature robust; good rates. ``selfcal_conf``: options
    over auto's self-calibration ones. ``textures``: the low-texture versions of
    benchmarks/transfer_middlebury.py (original, contrast, blur, patches); ``degrade_seeds``:
    the seeds of the degraded depth (0 is the dev figure, others are unseen variants). auto is
    calibrated once per frame and then fits with each of its fills (a frame that does not
    self-calibrate falls back to feature robust, as auto's fit does); ``auto-fill-view`` fills
    only inside the RealSense's view, as reproject-fill does (``fill_outside=false``);
    ``auto-fill-reach`` fills as far as ``fill_reach`` only (``fill_all=false``); ``auto-fill``
    is auto's default (then the row's depth outside the view, the nearest depth for what is
    left); ``auto-fill-median`` is ``fill_method=median``; ``reach+robust`` gives what
    auto-fill-reach leaves robust's depth instead (robust's transfer as the alternative)."""
    from transfer_middlebury import low_texture

    from rigkit.compare import realsense_view
    from rigkit.datasets import DEV_SCENES, load_scene
    from rigkit.errors import RigkitError
    from rigkit.evaluate import depth_metrics
    from rigkit.fit import FITTERS

    sc = {**FITTERS["auto"].default_conf["selfcal"], **(selfcal_conf or {})}
    autos = {
        "auto": {"fill": False, "selfcal": sc},
        "auto-fill-view": {"fill_outside": False, "fill_all": False, "selfcal": sc},
        "auto-fill-reach": {"fill_all": False, "selfcal": sc},
        "auto-fill": {"selfcal": sc},
        "auto-fill-median": {"fill_method": "median", "selfcal": sc},
    }
    others = {
        "reproject": ("reproject", {}),
        "reproject-fill": ("reproject", {"fill": True}),
        "robust": ("feature", {}),
        "paper": ("feature", {"preset": "paper"}),
    }
    labels = [*autos, *others, "reach+robust"]
    rows = []
    print(
        "\n| scene | texture | depth | seed | " + " | ".join(labels) + " | auto ÷ reproject | "
        "auto-fill − robust |"
    )
    print("| --- | --- | --- | ---: |" + " ---: |" * (len(labels) + 2))
    for name in DEV_SCENES:
        scene = load_scene(name)
        for texture in textures:
            for cond in ("clean", "degraded"):
                for seed in degrade_seeds if cond == "degraded" else (0,):
                    f = realsense_view(scene, scale=0.5, degrade=cond == "degraded", seed=seed)
                    mono, color = low_texture(f.mono, texture), low_texture(f.rs_color, texture)
                    g = {}
                    try:
                        cal = FITTERS["auto"](**autos["auto"]).calibrate(
                            [(mono, color, f.rs_depth)], f.rig["realsense"]
                        )
                        s_ = cal.summary()
                        g["auto_selfcal"] = {k: s_[k] for k in ("rms_px", "points", "fixed")}
                        g["auto_selfcal"]["fx_sigma_pct"] = s_["sigma"]["fx_pct"]
                    except RigkitError as exc:  # auto's fit falls back to robust (below)
                        print(f"# {name} {texture} {cond} {seed} auto's selfcal: {exc}")
                        cal = None
                    only_rs = Rig({"realsense": f.rig["realsense"]})
                    got = {}
                    for label, opts in autos.items():
                        fitter = FITTERS["auto"](**opts)
                        fitter.calibration = cal  # None: auto falls back to feature robust
                        res = got[label] = fitter.fit(mono, color, f.rs_depth, only_rs)
                        g[label] = depth_metrics(res.depth, f.gt, f.mask)["good_rate"]
                    g["auto_source"] = res.info["rig_source"]["source"]
                    auto_fill = got["auto-fill"]
                    for label, (method, opts) in others.items():
                        try:
                            res = FITTERS[method](**opts).fit(mono, color, f.rs_depth, f.rig)
                            g[label] = depth_metrics(res.depth, f.gt, f.mask)["good_rate"]
                            if label == "robust":
                                g["pixels"] = breakdown(auto_fill, res.depth, f.gt, f.mask)
                                rest = got["auto-fill-reach"].depth.copy()
                                hole = ~np.isfinite(rest)
                                rest[hole] = res.depth[hole]
                                g["reach+robust"] = depth_metrics(rest, f.gt, f.mask)["good_rate"]
                        except RigkitError as exc:
                            print(f"# {name} {texture} {cond} {seed} {label}: {exc}")
                            g[label] = 0.0
                            g.setdefault("reach+robust", g["auto-fill-reach"])
                    row = {"scene": name, "texture": texture, "condition": cond, "seed": seed}
                    rows.append({**row, **g})
                    print(
                        f"| {name} | {texture} | {cond} | {seed} | "
                        + " | ".join(f"{g[k]:.3f}" for k in labels)
                        + f" | {g['auto'] / max(g['reproject'], 1e-9):.3f} | "
                        f"{g['auto-fill'] - g['robust']:+.3f} |",
                        flush=True,
                    )
                    if "pixels" in g:
                        print("#   auto-fill's pixels: " + _pixels_line(g["pixels"]), flush=True)
    for texture in textures:
        for cond in ("clean", "degraded"):
            rs = [r for r in rows if r["condition"] == cond and r["texture"] == texture]
            m = {k: np.mean([r[k] for r in rs]) for k in labels}
            worst = min(r["auto"] / max(r["reproject"], 1e-9) for r in rs)
            above = sum(r["auto-fill"] > r["robust"] for r in rs)
            as_good = sum(r["auto-fill"] >= r["robust"] - 0.0005 for r in rs)
            fell = sum(r["auto_source"] != "selfcal" for r in rs)
            margin = min(r["auto-fill"] - r["robust"] for r in rs)
            with_px = [r["pixels"] for r in rs if "pixels" in r]
            if with_px:
                mean_px = {
                    k: {q: float(np.mean([p[k][q] for p in with_px])) for q in with_px[0][k]}
                    for k in with_px[0]
                }
                print(f"#   mean ({texture}, {cond}) auto-fill's pixels: " + _pixels_line(mean_px))
            print(
                f"mean ({texture}, {cond}, {len(rs)} frames): "
                + ", ".join(f"{k} {v:.4f}" for k, v in m.items())
                + f"; worst auto / reproject {worst:.3f}; auto-fill above robust on {above} "
                f"and at least as good on {as_good} of {len(rs)} (smallest margin {margin:+.4f}); "
                f"fell back to robust on {fell}"
            )
            med = [r["auto-fill-median"] - r["robust"] for r in rs]
            print(
                f"  auto-fill-median - robust: mean {np.mean(med):+.4f}, at least as good on "
                f"{sum(v >= -0.0005 for v in med)} of {len(rs)} (smallest margin {min(med):+.4f})"
            )
    return rows


def breakdown(auto_res, robust_depth, gt, mask) -> dict:
    """Where auto-fill's good rate comes from: for its pixels that reproject saw (observed),
    that its fill reached (filled) and that stayed unknown, each one's share of the evaluated
    pixels (those with ground truth, as ``depth_metrics``) and the shares of good pixels there
    for auto-fill and for ``robust`` (within 5%)."""
    from rigkit.support import Support

    ev = mask & np.isfinite(gt) & (gt > 0)
    n = max(int(ev.sum()), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        good_a = ev & (np.abs(auto_res.depth / gt - 1) <= 0.05)
        good_r = ev & (np.abs(robust_depth / gt - 1) <= 0.05)
    known = np.isfinite(auto_res.depth)
    parts = {
        "observed": known & (auto_res.support == Support.OBSERVED),
        "filled": known & (auto_res.support == Support.FILLED),
        "unknown": ~known,
    }
    parts["other"] = known & ~parts["observed"] & ~parts["filled"]
    return {
        k: {
            "share": float((ev & m).sum() / n),
            "auto_good": float((good_a & m).sum() / n),
            "robust_good": float((good_r & m).sum() / n),
        }
        for k, m in parts.items()
    }


def _pixels_line(px: dict) -> str:
    return ", ".join(
        f"{k} {v['share']:.3f} (good: auto {v['auto_good']:.3f}, robust {v['robust_good']:.3f})"
        for k, v in px.items()
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--parts", default="synthetic,drift,speed,middlebury")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="synthetic: seeds FIRST .. FIRST + SEEDS - 1 (20 for a check on unseen seeds)",
    )
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--jobs", type=int, default=1, help="synthetic: seeds run side by side")
    p.add_argument("--cache", type=Path, default=Path("/tmp/rigkit-selfcal-cache"))
    p.add_argument("--json", help="also write every row as JSON here")
    p.add_argument(
        "--textures",
        default="original",
        help="middlebury: low-texture versions (original,contrast,blur,patches)",
    )
    p.add_argument(
        "--degrade-seeds",
        default="0",
        help="middlebury: seeds of the degraded depth (0: the dev figure; others: variants)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a self-calibration option (rigkit.calib.selfcal.DEFAULTS) for every part",
    )
    a = p.parse_args(argv)
    import yaml

    parts = a.parts.split(",")
    conf = {k: yaml.safe_load(v) for k, v in (x.split("=", 1) for x in a.set)}
    out = {}
    if "synthetic" in parts:
        seeds = range(a.first_seed, a.first_seed + a.seeds)
        out["synthetic"] = synthetic(seeds, a.cache, conf, a.jobs)
    if "drift" in parts:
        out["drift"] = drift(a.cache)
    if "speed" in parts:
        out["speed"] = speed(a.cache, a.repeats)
    if "middlebury" in parts:
        out["middlebury"] = middlebury(
            conf, a.textures.split(","), [int(v) for v in a.degrade_seeds.split(",")]
        )
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
