"""RealSense depth into a mono camera: rigkit's ``reproject`` against its peers, in one process.

Peers: librealsense ``rs.align`` (through ``pyrealsense2.software_device``), Open3D
``t.geometry.PointCloud.project_to_depth_image`` (1 thread and its default), and
``cv2.registerDepth`` (with dilation), and rigkit with all its threads and with one. All get the
same 1280x720 RealSense depth (fx 921.6, noise-free with 0.1 mm steps, or with ``--noise``
D415-like noise and 1 mm steps; holes where a D415 has them) of ``rigkit.synthetic.default_scene``
and write 1920x1080 (fx 1400) or 4096x3072 (fx 3000) mono depth, 50 mm to the left, turned 0° or
2°, with and without Brown-Conrady distortion on the mono lens. Ground truth: the scene
ray-cast in the mono camera.

Metrics (each over the mono pixels with ground truth):
- time: median of ``--runs`` calls (warm; rigkit's one-time ray table and JIT load excluded and
  printed separately). The peers take turns call by call in a shuffled order, so load changes
  hit all alike, in three rounds: rigkit with rs.align, rigkit on one thread with rs.align,
  the other peers with rs.align (a third job in a round slows the others; see ``run_case``).
  "x align" is against rs.align's median in the same round.
- coverage: share of *fillable* pixels that got depth. Fillable: the true surface point, seen
  from the RealSense, lands on a RealSense pixel whose depth is known and within 1 % of it (the
  RealSense measured that very surface there).
- med|dz|: median |pred - truth| in mm over the pixels that got depth.
- bg: background showing through: share of *interior* pixels (fillable pixels whose whole
  (2r+1)² neighbourhood is fillable and free of depth edges, r = one RealSense pixel in mono
  pixels) whose prediction is more than 5 % behind the truth.
- salt: share of interior pixels left empty while all their 8 neighbours got depth.
- off1%: share of fillable pixels whose depth is more than 1 % off (wrong z, or misplaced).
rs.align gets the mono distortion as ``modified_brown_conrady`` (it ignores ``brown_conrady`` on
the target), the closest it can model.

Hole-heavy and real inputs (``--cases``, issue 12): the scene degraded to 50 % and 75 % holes
without noise (exact ground truth), ``degrade_depth`` with D415 noise and 75 % holes, and the
shared real D435 depth frame (640x480, and doubled to 1280x960); rigkit and rs.align only.

usage: .venv/bin/python benchmarks/reproject_peers.py [--runs 9] [--sizes 1080p 4k] [--cache DIR]
                                                     [--angles 0 2] [--noise] [--cases clean ...]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from rigkit import synthetic as syn
from rigkit._deps import open3d, realsense
from rigkit.camera import Camera
from rigkit.fit import FITTERS
from rigkit.rig import Rig

RS = Camera(1280, 720, [[921.6, 0, 639.5], [0, 921.6, 359.5], [0, 0, 1]])
MONO = {
    "1080p": Camera(1920, 1080, [[1400.0, 0, 959.5], [0, 1400.0, 539.5], [0, 0, 1]]),
    "4k": Camera(4096, 3072, [[3000.0, 0, 2047.5], [0, 3000.0, 1535.5], [0, 0, 1]]),
}
DIST = np.array([-0.12, 0.08, 0.0008, -0.0006, -0.02])  # k1 k2 p1 p2 k3, a webcam-like lens
BASELINE = 0.05


def rot_y(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def make_rig(mono: Camera, angle: float, src: Camera = RS) -> Rig:
    R = rot_y(angle)
    return Rig({"mono": mono, "realsense": src}, {"realsense": (R, -R @ [BASELINE, 0, 0])}, "mono")


def cached(cache: Path | None, name: str, fn):
    if cache is None:
        return fn()
    path = cache / f"{name}.npy"
    if path.is_file():
        return np.load(path)
    out = fn()
    cache.mkdir(parents=True, exist_ok=True)
    np.save(path, out)
    return out


# -- peers ----------------------------------------------------------------------------------
class RsAlign:
    """rs.align(color) on a software device whose 'colour' stream is the mono camera."""

    def __init__(self, mono: Camera, T: np.ndarray, depth_units: float = 1e-4, src: Camera = RS):
        rs = realsense("the benchmark")
        self.rs, self.units, self.n, self.src = rs, depth_units, 0, src
        dev = rs.software_device()
        ds, cs = dev.add_sensor("Depth"), dev.add_sensor("Color")
        self.dprof = ds.add_video_stream(self._stream(rs.stream.depth, rs.format.z16, 2, src, 0))
        self.cprof = cs.add_video_stream(self._stream(rs.stream.color, rs.format.rgb8, 3, mono, 1))
        ds.add_read_only_option(rs.option.depth_units, depth_units)
        ext = rs.extrinsics()
        ext.rotation = list(T[:3, :3].ravel(order="F"))  # librealsense: column-major
        ext.translation = list(T[:3, 3])
        self.dprof.register_extrinsics_to(self.cprof, ext)
        dev.create_matcher(rs.matchers.default)
        self.sync = rs.syncer()
        ds.open(self.dprof)
        cs.open(self.cprof)
        ds.start(self.sync)
        cs.start(self.sync)
        self.ds, self.cs, self.dev = ds, cs, dev
        self.colour = np.zeros((mono.height, mono.width, 3), np.uint8)
        self.align = rs.align(rs.stream.color)
        self.keep = []

    def _stream(self, kind, fmt, bpp, cam: Camera, uid):
        rs = self.rs
        intr = rs.intrinsics()
        intr.width, intr.height = cam.width, cam.height
        intr.fx, intr.fy, intr.ppx, intr.ppy = cam.fx, cam.fy, cam.cx, cam.cy
        d = np.zeros(5)
        d[: min(5, cam.dist.size)] = cam.dist[:5]
        intr.model = rs.distortion.modified_brown_conrady if np.any(d) else rs.distortion.none
        intr.coeffs = list(d)
        st = rs.video_stream()
        st.type, st.index, st.uid = kind, 0, uid
        st.width, st.height, st.fps, st.bpp, st.fmt = cam.width, cam.height, 30, bpp, fmt
        st.intrinsics = intr
        return st

    def _frame(self, sensor, prof, pixels, bpp, width):
        rs = self.rs
        f = rs.software_video_frame()
        f.pixels, f.stride, f.bpp = pixels, width * bpp, bpp
        f.timestamp = self.n * 33.0
        f.domain = rs.timestamp_domain.hardware_clock
        f.frame_number = self.n
        f.profile = prof.as_video_stream_profile()
        if bpp == 2:
            f.depth_units = self.units
        self.keep.append(pixels)  # librealsense reads the buffer later; keep it alive
        sensor.on_video_frame(f)

    def frameset(self, depth: np.ndarray):
        """Push one depth + colour pair; return the syncer's frameset holding both."""
        z16 = np.nan_to_num(np.round(depth / self.units), nan=0).astype(np.uint16)
        for _ in range(10):
            self.n += 1
            self.keep = self.keep[-8:]
            self._frame(self.ds, self.dprof, z16, 2, self.src.width)
            self._frame(self.cs, self.cprof, self.colour, 3, self.colour.shape[1])
            fs = self.sync.wait_for_frames(5000)
            if fs.get_depth_frame() and fs.get_color_frame():  # the first may hold colour only
                return fs
        raise RuntimeError("the syncer never paired depth with colour")

    def run(self, fs) -> np.ndarray:
        out = self.align.process(fs).get_depth_frame()
        z = np.asanyarray(out.get_data()).astype(np.float32) * self.units
        z[z == 0] = np.nan
        return z


def open3d_project(o3d, depth, mono: Camera, T, threads: int | None):
    if threads is not None:
        o3d.utility.set_max_threads(threads)
    z16 = np.nan_to_num(np.round(depth * 1e4), nan=0).astype(np.uint16)
    K_rs = o3d.core.Tensor(RS.K, o3d.core.float32)  # the clean scenes only (``others``)
    pcd = o3d.t.geometry.PointCloud.create_from_depth_image(
        o3d.t.geometry.Image(z16), K_rs, depth_scale=1e4, depth_max=100.0
    )
    img = pcd.project_to_depth_image(
        mono.width,
        mono.height,
        o3d.core.Tensor(mono.K, o3d.core.float32),
        o3d.core.Tensor(T, o3d.core.float32),
        depth_scale=1.0,
        depth_max=100.0,  # its default of 3.0 silently drops everything beyond 3 m
    )
    z = np.asarray(img.as_tensor().numpy(), np.float32).reshape(mono.height, mono.width)
    z[z <= 0] = np.nan
    return z


def register_depth(depth, mono: Camera, T):
    d = np.nan_to_num(depth, nan=0).astype(np.float32)
    dist = mono.dist if mono.dist.size else np.zeros(5)
    out = cv2.registerDepth(RS.K, mono.K, dist, T, d, mono.size, None, True)
    out = out.astype(np.float32)
    out[~(out > 0)] = np.nan
    return out


# -- metrics --------------------------------------------------------------------------------
def fillable_and_interior(gt, src, mono: Camera, T_mono_to_rs, r: int, cam: Camera = RS):
    """Masks of mono pixels whose true surface the RealSense measured, and their interior."""
    rays = mono.pixel_rays().reshape(-1, 2)
    z = gt.ravel().astype(np.float64)
    ok = np.isfinite(z)
    P = np.column_stack([rays[ok] * z[ok, None], z[ok]])
    Q = P @ T_mono_to_rs[:3, :3].T + T_mono_to_rs[:3, 3]
    uv = np.round(cam.project(Q)).astype(np.int64, copy=False) if len(Q) else np.zeros((0, 2))
    inb = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    zs = np.full(len(Q), np.nan)
    zs[inb] = src[uv[inb, 1], uv[inb, 0]]
    good = np.abs(zs - Q[:, 2]) <= 0.01 * Q[:, 2]
    fill = np.zeros(z.size, bool)
    fill[np.flatnonzero(ok)[good]] = True
    fill = fill.reshape(gt.shape)
    g = np.where(np.isfinite(gt), gt, 0).astype(np.float32)
    lo = cv2.erode(np.where(g > 0, g, 1e6).astype(np.float32), np.ones((3, 3), np.uint8))
    hi = cv2.dilate(g, np.ones((3, 3), np.uint8))
    edge = hi > lo * 1.05
    k = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
    bad = cv2.dilate((edge | ~fill).astype(np.uint8), k) > 0
    return fill, fill & ~bad


def metrics(pred, gt, fill, interior) -> dict:
    have = np.isfinite(pred)
    both = have & np.isfinite(gt)
    nb = cv2.filter2D(have.astype(np.uint8), -1, np.ones((3, 3), np.float32))  # counts incl. self
    salt = interior & ~have & (nb == 8)
    behind = interior & have & (pred > gt * 1.05)
    return {
        "coverage": float((fill & have).sum() / max(fill.sum(), 1)),
        "med_mm": float(np.median(np.abs(pred[both] - gt[both])) * 1000) if both.any() else np.nan,
        "bg": float(behind.sum() / max(interior.sum(), 1)),
        "salt": float(salt.sum() / max(interior.sum(), 1)),
        "off1": float((fill & both & (np.abs(pred - gt) > 0.01 * gt)).sum() / max(fill.sum(), 1)),
    }


def timed_round_robin(fns: dict, runs: int) -> dict:
    """name -> (median seconds, last output). The peers take turns, one call each per round,
    so a change in the machine's load hits them all alike (the machine is shared); the order
    is shuffled every round, so no peer always runs right after the same other one (whose
    cache use or spinning worker threads it would inherit)."""
    outs = {name: fn() for name, fn in fns.items()}  # warm
    times = {name: [] for name in fns}
    order = list(fns)
    rng = np.random.default_rng(0)
    for _ in range(runs):
        rng.shuffle(order)
        for name in order:
            fn = fns[name]
            t0 = time.perf_counter()
            outs[name] = fn()
            times[name].append(time.perf_counter() - t0)
    return {name: (statistics.median(times[name]), outs[name]) for name in fns}


def run_case(
    o3d, default_threads, src, gt, mono: Camera, angle: float, runs: int, cam=RS, others=True
) -> dict:
    """Time and score every peer on one scene (``src`` depth in camera ``cam``; ``gt`` None:
    no ground truth, times only; ``others`` False: rigkit and rs.align only); returns
    name -> (seconds, x rs.align, metrics or None)."""
    rig = make_rig(mono, angle, cam)
    T = rig.transform("realsense", "mono")
    r = int(np.ceil(mono.fx / cam.fx)) + 1
    if gt is not None:
        fill, interior = fillable_and_interior(gt, src, mono, np.linalg.inv(T), r, cam)
    image = np.zeros((mono.height, mono.width, 3), np.uint8)
    fitter = FITTERS["reproject"]()
    t0 = time.perf_counter()
    fitter.fit(image, None, src, rig)
    first = time.perf_counter() - t0
    single = FITTERS["reproject"](threads=1)
    align = RsAlign(mono, T, src=cam)
    frames = align.frameset(src)
    # Three rounds, each shuffled call by call: rigkit against rs.align alone; rigkit on one
    # thread against rs.align; the other peers against rs.align. Everything in a round shares
    # the last level cache and the two cores, so a third job in the rotation slows the other
    # two: the other peers allocate and free tens of MB per call, and the job right after one
    # of them runs slower on this 2-core machine (rigkit: 11.0 -> 15.2 ms right after
    # cv2.registerDepth, for the same CPU time: its two threads overlap less); a second rigkit
    # fitter brings its own 40 MB of scratch (rigkit 10.8 -> 15.1 ms with it in the round).
    # Each peer's "x rs.align" uses rs.align's median from its own round.
    rounds = [
        {
            "rigkit reproject": lambda: fitter.fit(image, None, src, rig).depth,
            "rs.align": lambda: align.run(frames),
        },
        {
            "rigkit, 1 thread": lambda: single.fit(image, None, src, rig).depth,
            "rs.align": lambda: align.run(frames),
        },
        {
            "rs.align": lambda: align.run(frames),
            "open3d (1 thread)": lambda: open3d_project(o3d, src, mono, T, 1),
            "cv2.registerDepth": lambda: register_depth(src, mono, T),
            "open3d (default)": lambda: open3d_project(o3d, src, mono, T, default_threads),
        },
    ][: 3 if others else 2]
    res = {}
    for peers in rounds:
        timed = timed_round_robin(peers, runs)
        base = timed["rs.align"][0]
        for name, (sec, pred) in timed.items():
            if name not in res:
                score = metrics(pred, gt, fill, interior) if gt is not None else None
                res[name] = (sec, sec / base, score)
    o3d.utility.set_max_threads(default_threads)
    res["_first"] = first
    return res


# -- inputs ---------------------------------------------------------------------------------
# The hole-heavy and real cases (issue 12). Rendered: default_scene degraded without noise
# (0.1 mm steps, 3 px bands beside edges) to 50 % and 75 % holes, so the accuracy still has exact
# ground truth; "strongest": degrade_depth with D415 noise (2.4 mm at 1 m, 1 mm steps) and 75 %
# holes, the most of everything the issue asks for. Real: the shared D435 recording's first depth
# frame (640x480, its factory intrinsics), and that frame doubled to 1280x960 (each pixel 2x2,
# so its holes and ragged edges keep their shapes at a 1280-wide RealSense's density).
BAG = (
    Path(__file__).resolve().parents[1] / "../shared/data/realsense/single_depth_color_640x480.bag"
)
CASES = ("clean", "holes50", "holes75", "strongest", "real", "real2x")


def rendered_case(gt_rs: np.ndarray, case: str) -> np.ndarray:
    if case == "strongest":
        return syn.degrade_depth(gt_rs, seed=1, blob_fraction=0.75)
    fraction = {"holes50": 0.5, "holes75": 0.75}[case]
    src = syn.degrade_depth(gt_rs, seed=1, sigma_at_1m=0.0, quantum=1e-4, blob_fraction=fraction)
    return src


def real_case(case: str) -> tuple[Camera, np.ndarray]:
    """The real frame and its depth camera (``real``), or both doubled (``real2x``)."""
    from rigkit.io.realsense import Recording

    rec = Recording(BAG)
    cam = rec.rig()["realsense_depth"]
    depth = next(iter(rec.frames(color=False))).depth
    if case == "real2x":
        K = cam.K.copy()
        K[:2] *= 2
        K[:2, 2] += 0.5  # pixel centres at integers: (u + 0.5) * 2 - 0.5
        cam = Camera(cam.width * 2, cam.height * 2, K, cam.dist)
        depth = np.repeat(np.repeat(depth, 2, axis=0), 2, axis=1)
    return cam, depth


def print_case(title: str, res: dict) -> None:
    first = res.pop("_first")
    print(f"\n{title}  (rigkit first call {first * 1000:.0f} ms)")
    print(
        f"{'method':20s} {'ms':>8s} {'x align':>8s} {'cover':>7s} "
        f"{'med|dz|mm':>10s} {'bg':>7s} {'salt':>7s} {'off1%':>7s}"
    )
    for name, (sec, ratio, m) in res.items():
        row = f"{name:20s} {sec * 1000:8.1f} {ratio:8.2f}"
        if m is not None:
            row += (
                f" {m['coverage']:7.2%} {m['med_mm']:10.3f} {m['bg']:7.3%} {m['salt']:7.3%}"
                f" {m['off1']:7.2%}"
            )
        print(row, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--sizes", nargs="+", default=["1080p", "4k"], choices=list(MONO))
    ap.add_argument("--angles", nargs="+", type=float, default=[0.0, 2.0])
    ap.add_argument("--cache", type=Path, help="folder to keep the ray-cast ground truth in")
    ap.add_argument(
        "--noise",
        action="store_true",
        help="D415-like depth noise (2.4 mm at 1 m, growing with z²; 1 mm steps) instead of none",
    )
    ap.add_argument(
        "--cases",
        nargs="+",
        default=["clean"],
        choices=CASES,
        help="inputs: clean (the rendered scene, 5 %% holes, every peer, with and without mono "
        "distortion); holes50, holes75, strongest (rendered, degraded; rigkit and rs.align); "
        "real, real2x (the shared D435 recording's depth frame; times only, no ground truth)",
    )
    args = ap.parse_args(argv)
    o3d = open3d("the benchmark")
    default_threads = o3d.utility.get_max_threads()
    scene = syn.default_scene()
    for angle in args.angles:
        R, t = make_rig(MONO["1080p"], angle).poses["realsense"]
        gt_rs = cached(args.cache, f"rs_{angle:g}", lambda R=R, t=t: syn.render(scene, RS, R, t)[1])
        for case in args.cases:
            cam, gt_of = RS, None
            if case == "clean":
                sigma, quantum = (0.0024, 1e-3) if args.noise else (0.0, 1e-4)
                src = syn.degrade_depth(
                    gt_rs, seed=1, sigma_at_1m=sigma, quantum=quantum, blob_fraction=0.05
                )
            elif case.startswith("real"):
                cam, src = real_case(case)
            else:
                src = rendered_case(gt_rs, case)
            print(
                f"\n== {case}, angle {angle:g}°: source {cam.width}x{cam.height}, holes "
                f"{np.isnan(src).mean():.1%}",
                flush=True,
            )
            for size in args.sizes:
                for distorted in (False, True) if case == "clean" else (False,):
                    mono = MONO[size]
                    if distorted:
                        mono = Camera(mono.width, mono.height, mono.K, DIST)
                    tag = f"{size}{'_dist' if distorted else ''}"
                    if cam is RS:
                        gt_of = cached(
                            args.cache, f"mono_{tag}", lambda m=mono: syn.render(scene, m)[1]
                        )
                    res = run_case(
                        o3d, default_threads, src, gt_of, mono, angle, args.runs, cam,
                        others=case == "clean",
                    )  # fmt: skip
                    print_case(f"{case}, {tag}, {angle:g}°", res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
