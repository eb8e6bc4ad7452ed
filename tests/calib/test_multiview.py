"""The multi-view RMS of a calibration, checked against an independent computation written
here with plain OpenCV, NumPy and SciPy, on a synthetic four-camera rig with exact ground truth
(corners projected by the true cameras, plus Gaussian noise)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from rigkit.calib import CameraViews, board_from_dict, calibrate_views
from rigkit.calib.detect import Detection
from rigkit.camera import Camera
from rigkit.rig import Rig

BOARD = board_from_dict(
    {"type": "charuco", "squares": [5, 7], "square": 0.04, "marker": 0.03,
     "dictionary": "DICT_4X4_50"}
)  # fmt: skip


def four_camera_rig(size=(640, 360), f=(520.0, 480.0, 560.0, 500.0)) -> Rig:
    """Four cameras on a 105-degree arc, each 1.1 m from the world origin and looking at it,
    cam0 the reference. ``rig.world`` holds each camera's world -> camera pose."""
    w, h = size
    world = {}
    for i, az in enumerate((-50.0, -15.0, 20.0, 55.0)):
        el = (-10.0, 5.0, -5.0, 10.0)[i]
        # camera looks at the world origin from azimuth az, elevation el, 1.1 m away
        R = Rotation.from_euler("yx", [-az, el], degrees=True).as_matrix()
        t = np.array([0.0, 0.0, 1.1])  # X_cam = R X_world + t puts the origin 1.1 m ahead
        world[f"cam{i}"] = (R, t)
    cams = {
        f"cam{i}": Camera(
            w,
            h,
            [[f[i], 0, w / 2 - 0.5 + 7 * i], [0, f[i] * 1.002, h / 2 - 0.5 - 5 * i], [0, 0, 1]],
            [-0.08 + 0.03 * i, 0.02, 0.0, 0.0, 0.0],
        )  # fmt: skip
        for i in range(4)
    }
    R0, t0 = world["cam0"]
    poses = {}
    for n, (R, t) in world.items():
        Rr = R @ R0.T
        poses[n] = (Rr, t - Rr @ t0)
    rig = Rig(cams, poses, "cam0")
    rig.world = world  # board poses are drawn in the world frame
    return rig


def board_moments(rig: Rig, n: int, seed: int, spread: float = 0.12, tilt: float = 35.0):
    """n board poses (board -> world): centred within ``spread`` m of the world origin, facing
    the cameras' arc, turned by up to ``tilt`` degrees."""
    rng = np.random.default_rng(seed)
    w_m, h_m = BOARD.size_m
    centre = np.array([w_m / 2, h_m / 2, 0.0])
    out = []
    for _ in range(n):
        # the board's z axis points away from the cameras (OpenCV board frame: z into board)
        R = Rotation.from_rotvec(np.radians(tilt) * rng.uniform(-1, 1, 3) * [1, 1, 0.5])
        R = R.as_matrix()
        c = rng.uniform(-spread, spread, 3) * [1, 0.6, 1]
        out.append((R, c - R @ centre))
    return out


def synthetic_views(rig: Rig, moments, noise: float, seed: int, keep=None):
    """Corners projected by the true cameras with Gaussian noise (px). Every camera whose
    image holds 6+ corners (within ``keep``'s central box when given: (fraction of width,
    fraction of height)) gets a view. Returns views and an identity pairing."""
    rng = np.random.default_rng(seed)
    P = BOARD.corner_points().astype(np.float64)
    views = {}
    for n, cam in rig.cameras.items():
        Rw, tw = rig.world[n]
        dets = {}
        for i, (R, t) in enumerate(moments):
            Xc = (P @ R.T + t) @ Rw.T + tw
            # a corner counts only when the board faces the camera and it is in the image
            normal = Rw @ R[:, 2]
            if Xc[:, 2].min() < 0.1 or normal @ (Xc.mean(0)) < 0.2 * np.linalg.norm(Xc.mean(0)):
                continue
            px = cam.project(Xc)
            bx, by = keep if keep else (1.0, 1.0)
            lo = np.array([(1 - bx) / 2 * cam.width, (1 - by) / 2 * cam.height])
            hi = np.array(cam.size) - lo
            ok = np.all((px >= lo) & (px <= hi - 1), axis=1)
            if ok.sum() < 6:
                continue
            noisy = px[ok] + rng.normal(0, noise, (ok.sum(), 2))
            ids = np.flatnonzero(ok).astype(np.int32)
            dets[str(i)] = Detection(ids, noisy.astype(np.float32), P[ok].astype(np.float32))
        views[n] = CameraViews(n, cam.size, dets, len(moments))
    pairing = {n: {k: k for k in v.detections} for n, v in views.items()}
    return views, pairing


def independent_multiview_rms(cams, poses, views, pairing, keys=None):
    """Per camera and overall multi-view RMS, written from scratch: for every moment that two
    or more cameras saw with 6+ corners, one board pose in the reference frame (SciPy rotation
    vector + translation), least squares over all its views, calibration fixed."""
    by_key = {}
    for n, v in views.items():
        for k, d in v.detections.items():
            if len(d) >= 6:
                by_key.setdefault(pairing[n][k], {})[n] = d
    sq = {n: 0.0 for n in cams}
    cnt = {n: 0 for n in cams}
    for k, obs in by_key.items():
        if len(obs) < 2 or (keys is not None and k not in keys):
            continue

        def res(x, obs=obs):
            Rb = Rotation.from_rotvec(x[:3]).as_matrix()
            out = []
            for n, d in obs.items():
                R, t = poses[n]
                Xc = (d.object_points.astype(np.float64) @ Rb.T + x[3:]) @ R.T + t
                px, _ = cv2.projectPoints(Xc, np.zeros(3), np.zeros(3), cams[n].K, cams[n].dist)
                out.append(px.reshape(-1, 2) - d.corners)
            return np.concatenate(out).ravel()

        best = None
        for n, d in obs.items():  # start from every camera's PnP, keep the best fit
            _, rv, tv = cv2.solvePnP(d.object_points, d.corners, cams[n].K, cams[n].dist)
            R, t = poses[n]
            Rb = R.T @ cv2.Rodrigues(rv)[0]
            x0 = np.r_[Rotation.from_matrix(Rb).as_rotvec(), R.T @ (tv.ravel() - t)]
            sol = least_squares(res, x0, method="trf", xtol=1e-14, ftol=1e-14, gtol=1e-14)
            if best is None or sol.cost < best.cost:
                best = sol
        r = best.fun.reshape(-1, 2)
        i = 0
        for n, d in obs.items():
            sq[n] += float(np.sum(r[i : i + len(d)] ** 2))
            cnt[n] += len(d)
            i += len(d)
    per = {n: np.sqrt(sq[n] / cnt[n]) for n in cams if cnt[n]}
    total = sum(sq.values()), sum(cnt.values())
    return np.sqrt(total[0] / total[1]), per, total


@pytest.fixture(scope="module")
def rig_views():
    rig = four_camera_rig()
    moments = board_moments(rig, 30, seed=2)
    views, pairing = synthetic_views(rig, moments, noise=0.3, seed=3)
    return rig, views, pairing


def test_report_multiview_rms_matches_an_independent_computation(rig_views):
    rig, views, pairing = rig_views
    assert all(len(v.detections) >= 15 for v in views.values())
    cal = calibrate_views(BOARD, views, pairing, cross_validation=False, joint_weights=(1.0,))
    mv = cal.multiview
    rms, per, _ = independent_multiview_rms(cal.rig.cameras, cal.rig.poses, views, pairing)
    assert mv["in_sample"]["rms_px"] == pytest.approx(rms, rel=1e-4)
    for n, r in per.items():
        assert mv["in_sample"]["per_camera_rms_px"][n] == pytest.approx(r, rel=1e-4), n
    # 0.3 px noise per coordinate: a multi-view fit cannot be below ~0.3 * sqrt(2) by much
    assert 0.3 < rms < 0.6
    # the true rig scores about the noise, with the same scorer
    true_rms, _, _ = independent_multiview_rms(rig.cameras, rig.poses, views, pairing)
    assert 0.3 < true_rms < 0.5

    # held out: calibrate on the even moments, score the odd ones, and the reverse
    keys = sorted({k for p in pairing.values() for k in p.values()}, key=int)
    shared = [k for k in keys if sum(k in p.values() for p in pairing.values()) >= 2]
    sq = n_all = 0
    for test in (shared[1::2], shared[0::2]):
        train_keys = set(keys) - set(test)
        sub = {
            n: CameraViews(n, v.size, {k: d for k, d in v.detections.items() if k in train_keys},
                           len(train_keys))
            for n, v in views.items()
        }  # fmt: skip
        sub_pair = {n: {k: k for k in v.detections} for n, v in sub.items()}
        half = calibrate_views(
            BOARD, sub, sub_pair, cross_validation=False, multiview=False, joint_weights=(1.0,)
        )
        # each half yields every candidate; the report's held-out figure is the chosen one's
        cams, poses = half.candidates[cal.choice]
        _, _, (s, c) = independent_multiview_rms(cams, poses, views, pairing, set(test))
        sq, n_all = sq + s, n_all + c
    assert mv["held_out"]["rms_px"] == pytest.approx(np.sqrt(sq / n_all), rel=1e-3)
    assert mv["held_out"]["rms_px"] > mv["in_sample"]["rms_px"]


def test_joint_refinement_recovers_focal_lengths_a_central_board_cannot():
    """The board stays in the central 25% of every image (half the width, half the height):
    each camera's own views then pin its focal length down poorly, and the other cameras'
    views of the same moments, through the bundle adjustment, pin it down."""
    rig = four_camera_rig()
    moments = board_moments(rig, 24, seed=11, spread=0.08, tilt=20.0)
    views, pairing = synthetic_views(rig, moments, noise=0.4, seed=21, keep=(0.5, 0.5))
    for n, v in views.items():
        c = np.concatenate([d.corners for d in v.detections.values()])
        w, h = v.size
        assert c[:, 0].min() >= w / 4 and c[:, 0].max() <= 3 * w / 4, n
        assert c[:, 1].min() >= h / 4 and c[:, 1].max() <= 3 * h / 4, n
    cal = calibrate_views(BOARD, views, pairing, cross_validation=False)
    cands = cal.multiview["candidates"]

    def worst(fx):
        return max(abs(fx[n] / rig[n].fx - 1) for n in rig.cameras)

    assert worst(cands["per-camera"]["fx"]) > 0.03
    assert cal.choice != "per-camera"
    assert worst({n: cal.rig[n].fx for n in rig.cameras}) < 0.01
    assert worst({n: cal.rig[n].fy for n in rig.cameras}) < 0.01
    # the choice is the lowest held-out multi-view RMS, and it beats the per-camera one
    held = {lb: c["held_out_rms_px"] for lb, c in cands.items()}
    assert held[cal.choice] == min(held.values()) < held["per-camera"]
    assert cal.rig.extra["calibration"]["intrinsics_from"] == cal.choice
    # the summary leads with the multi-view RMS and names the choice
    from rigkit.calib.report import report_dict, summary_text

    text = summary_text(report_dict(cal)).splitlines()
    assert text[0].startswith("multi-view RMS ") and "held out (2-fold over moments)" in text[0]
    assert text[2].startswith(f"  intrinsics: {cal.choice}, chosen by the held-out multi-view")
    assert "alternating / contiguous halves" in text[2]
