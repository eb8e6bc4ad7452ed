"""The composed pictures: a fit's preview, feature matches and superpixels, calibration coverage.

They are built from the primitives of :mod:`rigkit.viz` (colours, keys, layout) and take plain
arrays (or duck-typed records), so the layers that draw (``rigkit.fit``, ``rigkit.calib``) only
call down into here. Every function returns an H x W x 3 uint8 BGR picture.
"""

from __future__ import annotations

import cv2
import numpy as np

from . import (
    CORNER_REJECTED,
    CORNER_USED,
    COVER_BACKGROUND,
    EDGE_BAND,
    cell_colour,
    colorize_depth,
    coverage_legend,
    depth_colorbar,
    depth_range,
    figure_grid,
    support_image,
    support_legend,
    with_key,
)


def fit_preview(method: str, depth: np.ndarray, support: np.ndarray, mono: np.ndarray):
    """Side-by-side picture: mono image | fitted depth | support codes, with the depth's
    colour bar (metres) and the support legend under them. depth H x W float32 metres (NaN
    unknown), support H x W uint8 codes, mono H x W x 3 uint8 BGR."""
    near, far = depth_range(depth)
    tiles = [
        ("mono image", mono),
        (f"depth ({method})", colorize_depth(depth, near, far)),
        ("support", support_image(support)),
    ]
    pic = figure_grid([tiles], tile_height=360)
    return with_key(pic, [lambda w: depth_colorbar(near, far, w), support_legend])


def feature_preview(depth, diagnostics: dict, mono, rs_color, rs_depth) -> np.ndarray:
    """Figure 5 of the paper in one picture: matches | superpixels | result | RealSense depth,
    captioned, with the depth colour bar (metres) under them. depth: the fitted H x W float32
    metres; diagnostics: the feature fitter's ``info["diagnostics"]`` (mono_small, mono_pts,
    rs_pts, labels; each optional); rs_color h x w x 3 uint8; rs_depth h x w float32 metres."""
    d = diagnostics
    small = d.get("mono_small", cv2.resize(mono, rs_color.shape[1::-1]))
    n = 0 if d.get("mono_pts") is None else len(d["mono_pts"])
    matches = draw_matches(small, rs_color, d.get("mono_pts"), d.get("rs_pts"))
    tiles = [(f"{n} matches: mono | RealSense", matches)]
    if "labels" in d:
        tiles.append(("superpixels", draw_superpixels(small, d["labels"])))
    near, far = depth_range(rs_depth)
    tiles += [
        ("fitted depth (mono)", colorize_depth(depth, near, far)),
        ("RealSense depth", colorize_depth(rs_depth, near, far)),
    ]
    pic = figure_grid([tiles], tile_height=360)
    return with_key(pic, [lambda w: depth_colorbar(near, far, w)])


def draw_matches(a, b, pa, pb, max_lines: int = 300) -> np.ndarray:
    """The two images side by side (same height) with a line per match (random colours)."""
    hb = a.shape[0]
    sb = cv2.resize(b, (max(1, round(b.shape[1] * hb / b.shape[0])), hb))
    f = hb / b.shape[0]
    canvas = np.concatenate([a, sb], axis=1).copy()
    if pa is None or len(pa) == 0:
        return canvas
    rng = np.random.default_rng(0)
    step = max(1, len(pa) // max_lines)
    for p, q in zip(pa[::step], pb[::step], strict=True):
        col = tuple(int(v) for v in rng.integers(60, 256, 3))
        p1 = (round(float(p[0])), round(float(p[1])))
        p2 = (round(float(q[0]) * f) + a.shape[1], round(float(q[1]) * f))
        cv2.line(canvas, p1, p2, col, 1, cv2.LINE_AA)
        cv2.circle(canvas, p1, 2, col, -1)
        cv2.circle(canvas, p2, 2, col, -1)
    return canvas


def draw_superpixels(img, labels) -> np.ndarray:
    """The image with superpixel boundaries drawn in yellow."""
    edge = np.zeros(labels.shape, bool)
    edge[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    edge[1:, :] |= labels[1:, :] != labels[:-1, :]
    out = img.copy()
    out[edge] = (0, 255, 255)
    return out


def coverage_image(views: dict, rep: dict, edge: float, height: int = 360) -> np.ndarray:
    """The calibration report's picture: one panel per camera, covered grid cells tinted, every
    used corner as a dot, rejected views' corners in red, and the key figures written on top.

    views: {camera: view} with ``view.size`` (w, h) and ``view.detections`` {view id:
    detection with ``corners`` N x 2 px} (a ``rigkit.calib`` Calibration's ``views``); rep: the
    report dict of ``rigkit.calib.report.report_dict``; edge: the share of each side that counts
    as the edge band."""
    panels = []
    for n, v in views.items():
        w, h = v.size
        s = height / h
        W = max(int(round(w * s)), 320)
        img = np.full((height, W, 3), COVER_BACKGROUND, np.uint8)
        c = rep["cameras"][n]
        counts = np.array(c["coverage"]["cells"])
        gy, gx = counts.shape
        for i in range(gy):
            for j in range(gx):
                if counts[i, j]:
                    p0 = (int(j * w / gx * s), int(i * h / gy * s))
                    p1 = (int((j + 1) * w / gx * s) - 1, int((i + 1) * h / gy * s) - 1)
                    cv2.rectangle(img, p0, p1, cell_colour(int(counts[i, j])), -1)
        band = (int(edge * w * s), int(edge * h * s))
        cv2.rectangle(img, band, (int(W - band[0]), height - band[1]), EDGE_BAND, 1)
        rejected = set(c["rejected_views"])
        for k, d in v.detections.items():
            colour = CORNER_REJECTED if k in rejected else CORNER_USED
            for x, y in d.corners * s:
                cv2.circle(img, (int(x), int(y)), 1, colour, -1, cv2.LINE_AA)
        cv = c["cross_validation"]
        text = [
            f"{n}  {w}x{h}  RMS {c['rms_px']:.3f} px",
            f"views {len(c['views_used'])} used / {len(rejected)} rejected",
            f"coverage {c['coverage']['covered_fraction']:.0%}"
            + (f"  cross-val max {cv['max_px']:.2f} px" if "max_px" in cv else ""),
        ]
        missing = [e for e, ok in c["coverage"]["edges_covered"].items() if not ok]
        if missing:
            text.append("NOT COVERED: " + ", ".join(missing))
        for i, line in enumerate(text):
            col = (80, 80, 255) if line.startswith("NOT") else (255, 255, 255)
            cv2.putText(
                img, line, (6, 18 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.5, col, 1, cv2.LINE_AA
            )
        panels.append(img)
    gap = np.full((height, 6, 3), 255, np.uint8)
    row = [panels[0]]
    for p in panels[1:]:
        row += [gap, p]
    # the picture explains its own marks (one place for every key)
    return with_key(np.hstack(row), [lambda w: coverage_legend(w, edge)])
