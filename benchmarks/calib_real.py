"""Calibration figures on the real sets in ../shared/data/calib, and on the synthetic rig.

Prints what issue 3's "Done when" asks for:
  1. synthetic 2-camera rig (1920x1440 k1=-0.2 + 640x480, 24 poses, blur + noise): errors;
     and the synthetic 4-camera rig with a central board (issue 19): fx of each candidate;
  2. OpenCV's chessboard stereo set: pairs detected, stereo RMS, left fx against OpenCV's 535.9,
     and OpenCV's classic pipeline (findChessboardCorners + cornerSubPix + calibrateCamera) as
     the peer, run here in the same process;
  3. OpenCV's ChArUco photo: corners detected;
  4. caliscope's four cameras from video: K and relative poses against their camera_array.toml,
     once fully from the videos and once with their intrinsics fixed (poses alone), and the
     multi-view RMS (one rigid board pose per moment) of theirs and ours on the same
     detections, ours also held out (2-fold over moments).

Run: .venv/bin/python benchmarks/calib_real.py [--no-synthetic]
"""

from __future__ import annotations

import argparse
import glob
import sys
import time
import tomllib
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rigkit.calib import (  # noqa: E402
    BoardDetector,
    CameraViews,
    board_from_dict,
    calibrate_sources,
    calibrate_views,
    load_board,
)
from rigkit.calib.caliscope import read_caliscope_array  # noqa: E402
from rigkit.calib.extrinsics import rotation_angle_deg  # noqa: E402
from rigkit.calib.multiview import multiview_score  # noqa: E402
from rigkit.calib.pipeline import paired_detections  # noqa: E402
from rigkit.datasets import find_data_root  # noqa: E402
from rigkit.io import read_image  # noqa: E402

BOARDS = REPO / "calib" / "boards"


def synthetic() -> None:
    from rigkit.calib.views import random_board_poses, render_rig_views
    from rigkit.synthetic import example_rig

    board = board_from_dict(
        {"type": "charuco", "squares": [8, 6], "square": 0.035, "marker": 0.026,
         "dictionary": "DICT_5X5_100"}
    )  # fmt: skip
    rig = example_rig(mono_size=(1920, 1440), mono_dist=[-0.2, 0.04, 0, 0, 0])
    t0 = time.perf_counter()
    poses = random_board_poses(board, rig["mono"], 24, seed=1)
    images = render_rig_views(board, rig, poses, supersample=2, blur_sigma=0.8, noise_sigma=2.0)
    t1 = time.perf_counter()
    det = BoardDetector(board)
    views = {}
    for n, imgs in images.items():
        found = {str(i): det.detect(im) for i, im in enumerate(imgs)}
        views[n] = CameraViews(
            n, rig[n].size, {k: d for k, d in found.items() if d}, len(imgs),
            [k for k, d in found.items() if d is None],
        )  # fmt: skip
    pairing = {n: {k: k for k in v.detections} for n, v in views.items()}
    cal = calibrate_views(board, views, pairing, reference="mono")
    t2 = time.perf_counter()
    print(f"\n== synthetic rig: 24 poses, render {t1 - t0:.1f} s, detect+calibrate {t2 - t1:.1f} s")
    for n in ("mono", "realsense"):
        a, b = rig[n], cal.rig[n]
        print(
            f"  {n:9s} fx {100 * (b.fx / a.fx - 1):+.3f}%  fy {100 * (b.fy / a.fy - 1):+.3f}%  "
            f"cx {b.cx - a.cx:+.2f} px  cy {b.cy - a.cy:+.2f} px  k1 {b.dist[0]:+.4f} "
            f"(true {a.dist[0] if a.dist.size else 0:+.4f})  RMS {cal.intrinsics[n].rms:.3f} px  "
            f"cross-val max {cal.cross[n]['max_px']:.2f} px"
        )
    R0, t0_ = rig.poses["realsense"]
    R1, t1_ = cal.rig.poses["realsense"]
    print(
        f"  baseline {np.linalg.norm(t1_) * 1000:.2f} mm (true 50.00, "
        f"{100 * (np.linalg.norm(t1_) / np.linalg.norm(t0_) - 1):+.3f}%)  rotation error "
        f"{rotation_angle_deg(R1 @ R0.T):.3f} deg  stereo RMS {cal.pairs[0].rms:.3f} px"
    )
    print("  (tolerances: fx, fy 0.3%; cx, cy 2 px; baseline 1%; rotation 0.2 deg)")


def synthetic_four() -> None:
    """The synthetic four-camera rig of tests/calib/test_multiview.py with its board in the
    central 25% of every image: fx of each candidate against the truth."""
    sys.path.insert(0, str(REPO / "tests" / "calib"))
    from test_multiview import BOARD, board_moments, four_camera_rig, synthetic_views

    rig = four_camera_rig()
    moments = board_moments(rig, 24, seed=11, spread=0.08, tilt=20.0)
    views, pairing = synthetic_views(rig, moments, noise=0.4, seed=21, keep=(0.5, 0.5))
    t0 = time.perf_counter()
    cal = calibrate_views(BOARD, views, pairing, cross_validation=False)
    print(
        f"\n== synthetic 4-camera rig, board in the central 25% of each image, 24 moments, "
        f"0.4 px noise, {time.perf_counter() - t0:.1f} s"
    )
    for label, c in cal.multiview["candidates"].items():
        err = "  ".join(f"{n} {100 * (f / rig[n].fx - 1):+.2f}%" for n, f in c["fx"].items())
        print(
            f"  {label:16s} fx error {err}; multi-view RMS in sample {c['in_sample_rms_px']:.3f}"
            f", held out {c['held_out_rms_px']:.3f} / {c['held_out_contiguous_rms_px']:.3f} px"
        )
    print(f"  chosen: {cal.choice}")


def opencv_peer(files: list[str]) -> tuple[float, float, int]:
    """OpenCV's stereo_calib.cpp recipe for one camera: classic detector + cornerSubPix +
    calibrateCamera with the 5-parameter model. Returns (fx, RMS, views)."""
    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 0.025
    objs, imgs = [], []
    for f in files:
        g = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(
            g, (9, 6), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if ok:
            crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
            imgs.append(cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit))
            objs.append(obj)
    rms, K, *_ = cv2.calibrateCamera(objs, imgs, (640, 480), None, None)
    return float(K[0, 0]), float(rms), len(imgs)


def chessboard(root: Path) -> None:
    d = root / "calib" / "opencv_chessboard_stereo"
    t0 = time.perf_counter()
    cal = calibrate_sources(
        load_board(BOARDS / "opencv_chessboard_9x6.yaml"),
        {"left": str(d / "left*.jpg"), "right": str(d / "right*.jpg")},
    )
    dt = time.perf_counter() - t0
    p = cal.pairs[0]
    fx = cal.rig["left"].fx
    print(f"\n== OpenCV chessboard stereo set (9x6, 25 mm), {dt:.1f} s")
    print(
        f"  detected: left {len(cal.views['left'].detections)}/13, right "
        f"{len(cal.views['right'].detections)}/13, pairs used {len(p.views)}/13"
    )
    print(
        f"  stereo RMS {p.rms:.3f} px (fixed intrinsics {p.rms_fixed:.3f}); baseline "
        f"{p.baseline * 1000:.1f} mm; rotation {p.angle_deg:.2f} deg"
    )
    print(
        f"  left fx {fx:.2f} vs OpenCV's 535.92: {100 * (fx / 535.92 - 1):+.2f}%; "
        f"left RMS {cal.intrinsics['left'].rms:.3f} px (OpenCV's file: 0.393); cross-val max "
        f"{cal.cross['left']['max_px']:.2f} px"
    )
    pfx, prms, pn = opencv_peer(sorted(glob.glob(str(d / "left*.jpg"))))
    print(f"  peer, OpenCV classic pipeline on left: fx {pfx:.2f}, RMS {prms:.3f} px, {pn} views")


def charuco_photo(root: Path) -> None:
    img = read_image(root / "calib" / "charuco_photo" / "choriginal.jpg")
    det = BoardDetector(load_board(BOARDS / "charuco_photo_5x7.yaml")).detect(img)
    print(f"\n== OpenCV ChArUco photo: {0 if det is None else len(det)} corners detected (of 24)")


def _compare(ours, theirs, title: str) -> None:
    print(f"  -- {title}")
    for n in ours.cameras:
        a, b = ours[n], theirs[n]
        line = (
            f"  {n}: fx {a.fx:7.1f} vs {b.fx:7.1f} ({100 * (a.fx / b.fx - 1):+.1f}%)  fy "
            f"{a.fy:7.1f} vs {b.fy:7.1f}  cx {a.cx:6.1f} vs {b.cx:6.1f}  cy {a.cy:6.1f} vs "
            f"{b.cy:6.1f}"
        )
        print(line)
    for n in ours.cameras:
        if n == ours.reference:
            continue
        Ra, ta = ours.poses[n]
        Rb, tb = theirs.poses[n]
        cosang = ta @ tb / np.linalg.norm(ta) / np.linalg.norm(tb)
        ba, bb = np.linalg.norm(ta), np.linalg.norm(tb)
        print(
            f"  {ours.reference}->{n}: baseline {ba:.3f} vs {bb:.3f} m, rotation "
            f"{rotation_angle_deg(Ra):.2f} vs {rotation_angle_deg(Rb):.2f} deg; "
            f"difference: rotation {rotation_angle_deg(Ra @ Rb.T):.2f} deg, translation "
            f"{np.linalg.norm(ta - tb) * 1000:.0f} mm, direction "
            f"{np.degrees(np.arccos(np.clip(cosang, -1, 1))):.2f} deg"
        )


def caliscope(root: Path) -> None:
    base = root / "calib" / "caliscope_4cam"
    ext = base / "calibration" / "extrinsic"
    theirs = read_caliscope_array(base / "camera_array.toml")
    their_rms = {
        f"cam{k}": v["error"]
        for k, v in tomllib.loads((base / "camera_array.toml").read_text())["cameras"].items()
    }
    board = load_board(BOARDS / "caliscope_4x5_inverted.yaml")
    sources = {f"cam{i}": str(ext / f"cam_{i}.mp4") for i in range(4)}
    t0 = time.perf_counter()
    cal = calibrate_sources(board, sources, timestamps=str(ext / "timestamps.csv"))
    dt = time.perf_counter() - t0
    print(f"\n== caliscope 4 cameras, 1280x720 videos, inverted 4x5 board, {dt:.1f} s")
    for n, v in cal.views.items():
        it, cv = cal.intrinsics[n], cal.cross[n]
        print(
            f"  {n}: board in {len(v.detections)}/{v.n_frames} frames, {len(it.used)} views "
            f"used, RMS {it.rms:.3f} px (theirs {their_rms[n]:.3f}), std fx "
            f"{it.std['fx']:.1f} cx {it.std['cx']:.1f} px, cross-val max {cv['max_px']:.0f} px"
            f" (median {cv['median_px']:.1f})"
        )
    _print_extrinsics(cal)
    dets = paired_detections(cal.views, cal.pairing)
    their_mv = multiview_score(theirs.cameras, theirs.poses, dets)
    _print_multiview("caliscope's camera_array.toml (in sample)", their_mv.to_dict())
    _print_multiview("rigkit, everything from the videos, in sample", cal.multiview["in_sample"])
    _print_multiview("rigkit, 2-fold held out over moments", cal.multiview["held_out"])
    for label, c in cal.multiview["candidates"].items():
        print(
            f"  candidate {label}: in sample {c['in_sample_rms_px']:.3f} px, held out "
            f"{c.get('held_out_rms_px', float('nan')):.3f} (alternating) / "
            f"{c.get('held_out_contiguous_rms_px', float('nan')):.3f} (contiguous halves); fx "
            + ", ".join(f"{n} {f:.1f}" for n, f in c["fx"].items())
            + "; single-view RMS "
            + ", ".join(f"{n} {r:.3f}" for n, r in c["single_view_rms_px"].items())
        )
    print(f"  chosen: {cal.choice}")
    _compare(cal.rig, theirs, "everything from the videos vs camera_array.toml")
    cal2 = calibrate_sources(
        board,
        sources,
        timestamps=str(ext / "timestamps.csv"),
        fixed=dict(theirs.cameras),
        cross_validation=False,
    )
    _print_extrinsics(cal2, " (their K)")
    _print_multiview("rigkit's poses with their K fixed, in sample", cal2.multiview["in_sample"])
    _print_multiview("rigkit's poses with their K fixed, held out", cal2.multiview["held_out"])
    _compare(cal2.rig, theirs, "their intrinsics fixed, our poses vs theirs")
    floor(cal, ext / "timestamps.csv")


def floor(cal, timestamps: Path) -> None:
    """What the ~1 px multi-view floor goes with, on the chosen calibration (fixed): board
    speed (motion blur), tilt (corner bias with viewing angle), the cameras' frame-time
    differences, a per-camera delay and a rolling-shutter readout, each as a correction of the
    corners by their image velocity (from the same camera's neighbouring frames). The delay and
    readout are fitted on the even moments and scored on the odd ones, and the reverse."""
    import csv

    from rigkit.calib.multiview import fit_moment, fold_keys, shared_moments

    ft = {
        (f"cam{r['cam_id']}", r["sync_index"]): float(r["frame_time"])
        for r in csv.DictReader(timestamps.open())
    }
    dets = paired_detections(cal.views, cal.pairing)
    cams, T = cal.rig.cameras, {n: cal.rig.pose(n) for n in cal.rig.cameras}

    def velocity(n, k):
        d, a, b = dets[n][k], dets[n].get(str(int(k) - 1)), dets[n].get(str(int(k) + 1))
        v = np.full((len(d), 2), np.nan)
        if a is None or b is None:
            return v
        dt = ft[(n, str(int(k) + 1))] - ft[(n, str(int(k) - 1))]
        for j, i in enumerate(d.ids):
            ia, ib = np.flatnonzero(a.ids == i), np.flatnonzero(b.ids == i)
            if ia.size and ib.size:
                v[j] = (b.corners[ib[0]] - a.corners[ia[0]]) / dt
        return v

    recs = []
    for k in shared_moments(dets):
        obs = {n: dets[n][k] for n in cams if k in dets[n] and len(dets[n][k]) >= 6}
        Tb, res = fit_moment(cams, T, obs)
        tbar = np.mean([ft[(n, k)] for n in obs])
        for n, r in res.items():
            Xc = (T[n] @ Tb @ np.r_[obs[n].object_points.mean(0), 1])[:3]
            normal = (T[n] @ Tb)[:3, 2]
            tilt = np.degrees(np.arccos(abs(normal @ Xc) / np.linalg.norm(Xc)))
            y = obs[n].corners[:, 1:2] / cal.views[n].size[1] - 0.5
            recs.append((n, k, r, velocity(n, k), ft[(n, k)] - tbar, tilt, y))

    def rms(rs):
        r = np.concatenate(rs)
        return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))

    print("\n== the multi-view floor (caliscope session, rigkit's chosen calibration fixed)")
    print(f"  multi-view RMS {rms([x[2] for x in recs]):.3f} px over {len(recs)} views")
    known = [x for x in recs if np.isfinite(x[3]).all()]
    speed = np.array([np.median(np.linalg.norm(x[3], axis=1)) for x in known])
    for lo, hi in ((0, 25), (25, 50), (50, 100), (100, 1e9)):
        sel = [x for x, s in zip(known, speed, strict=True) if lo <= s < hi]
        if sel:
            print(
                f"  board speed {lo}-{hi:.0f} px/s: {len(sel)} views, RMS "
                f"{rms([x[2] for x in sel]):.3f} px"
            )
    for lo, hi in ((0, 35), (35, 50), (50, 65), (65, 90)):
        sel = [x for x in recs if lo <= x[5] < hi]
        if sel:
            print(f"  tilt {lo}-{hi} deg: {len(sel)} views, RMS {rms([x[2] for x in sel]):.3f} px")
    dts = np.array([abs(x[4]) for x in known]) * 1000
    print(
        f"  frame-time spread within a moment: median {np.median(dts):.1f} ms, max "
        f"{dts.max():.1f} ms; {len(known)} of {len(recs)} views have both neighbouring frames"
    )
    even, odd = fold_keys({x[1] for x in known})
    models = {
        "known frame-time differences": lambda x: x[3] * x[4],
        "per-camera delay": lambda x: x[3],
        "rolling-shutter readout": lambda x: x[3] * x[6],
    }
    base = rms([x[2] for x in known])
    for name, basis in models.items():
        out = []
        for train, test in ((even, odd), (odd, even)):
            groups = sorted(cams) if name == "per-camera delay" else [None]
            for g in groups:
                tr = [x for x in known if x[1] in train and g in (None, x[0])]
                te = [x for x in known if x[1] in test and g in (None, x[0])]
                b = np.concatenate([basis(x) for x in tr])
                r = np.concatenate([x[2] for x in tr])
                c = -float(np.sum(r * b) / np.sum(b * b))  # r + c * basis = 0 at best
                out += [x[2] + c * basis(x) for x in te]
        print(
            f"  corrected by a {name} (fitted on half the moments): held-out RMS "
            f"{rms(out):.3f} px (uncorrected {base:.3f})"
        )


def _print_multiview(title: str, mv: dict) -> None:
    """One line: the multi-view RMS overall and per camera (one rigid board pose per moment)."""
    if "rms_px" not in mv:
        print(f"  multi-view RMS, {title}: skipped ({mv.get('skipped')})")
        return
    per = "  ".join(f"{n} {r:.3f}" for n, r in mv["per_camera_rms_px"].items())
    print(f"  multi-view RMS, {title}: {mv['rms_px']:.3f} px over {mv['moments']} moments ({per})")


def _print_extrinsics(cal, tag: str = "") -> None:
    """One line per camera pair (common views, stereo RMS) and the bundle adjustment's RMS."""
    for p in cal.pairs:
        print(
            f"  pair {p.parent}-{p.child}{tag}: {len(p.views)} common views, "
            f"stereo RMS {p.rms:.3f} px"
        )
    if cal.bundle:
        b = cal.bundle
        print(
            f"  bundle adjustment{tag}: {b.frames} moments, RMS {b.rms_before:.3f} -> "
            f"{b.rms_after:.3f} px"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-synthetic", action="store_true")
    args = ap.parse_args()
    root = find_data_root(REPO)
    if not args.no_synthetic:
        synthetic()
        synthetic_four()
    if root is None:
        print("../shared/data is missing: only the synthetic figures were measured")
        return 0
    chessboard(root)
    charuco_photo(root)
    caliscope(root)
    return 0


if __name__ == "__main__":
    sys.exit(main())
