"""Every picture rigkit draws, and the keys that explain them (colour bars, legends).

A picture a user looks at must explain itself: each depth colouring comes with a colour bar in
metres, each support picture with the legend of its codes, each error map with its scale. The
functions here take and return H x W x 3 uint8 BGR images (OpenCV's order) and draw with OpenCV
only, so no plotting library is needed.

- :func:`colorize_depth` (turbo on inverse depth, unknown black) and :func:`depth_colorbar`;
- :func:`support_image` (``SUPPORT_COLOURS``) and :func:`support_legend`;
- :func:`error_map` (relative error) and :func:`error_colorbar`;
- layout: :func:`side_by_side`, :func:`label`, :func:`figure_grid`, :func:`with_key`;
- composed pictures (``figures.py``): :func:`fit_preview`, :func:`feature_preview`,
  :func:`draw_matches`, :func:`draw_superpixels`, :func:`coverage_image` (calibration).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE, BLACK = (255, 255, 255), (0, 0, 0)

# -- depth ---------------------------------------------------------------------------------


def depth_range(depth: np.ndarray) -> tuple[float, float]:
    """The default colour range of a depth map: the 2nd and 98th percentiles of its known values
    in metres (0.5..5 m when nothing is known)."""
    d = np.asarray(depth, np.float32)
    vals = d[np.isfinite(d) & (d > 0)]
    if not vals.size:
        return 0.5, 5.0
    lo, hi = np.percentile(vals, [2, 98])
    return float(lo), float(hi)


def _depth_unit(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """0..1 (1 = near) on inverse depth, so colour spreads evenly over a scene."""
    inv = np.zeros(depth.shape, np.float32)
    known = np.isfinite(depth) & (depth > 0)
    inv[known] = (1.0 / np.clip(depth[known], near, far) - 1.0 / far) / (1.0 / near - 1.0 / far)
    return inv


def _span(near: float, far: float) -> tuple[float, float]:
    return float(near), float(max(far, near * 1.0001 + 1e-6))


def colorize_depth(
    depth: np.ndarray,
    near: float | None = None,
    far: float | None = None,
    colormap: int = cv2.COLORMAP_TURBO,
) -> np.ndarray:
    """Turn H x W float32 metres into an H x W x 3 uint8 BGR picture; unknown is black.

    near/far fix the colour range in metres so that two pictures compare; by default they are the
    2nd and 98th percentiles of the known values (:func:`depth_range`). Near is red, far is blue
    (inverse depth spreads colour evenly over the scene). :func:`depth_colorbar` draws the key.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must be H x W, got shape {depth.shape}")
    lo, hi = depth_range(depth)
    near, far = _span(lo if near is None else near, hi if far is None else far)
    img = cv2.applyColorMap(
        np.round(_depth_unit(depth, near, far) * 255).astype(np.uint8), colormap
    )
    img[~(np.isfinite(depth) & (depth > 0))] = 0
    return img


def _nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """Round values between lo and hi, about n of them."""
    step = 10 ** math.floor(math.log10(max(hi - lo, 1e-9) / n))
    for m in (1, 2, 5, 10):
        if (hi - lo) / (m * step) <= n:
            step *= m
            break
    first = math.ceil(lo / step) * step
    return [round(first + i * step, 10) for i in range(int((hi - first) / step + 1e-9) + 1)]


def _bar(width: int, unit_to_colour, ticks, fmt, title: str, swatches=()) -> np.ndarray:
    """A horizontal key ``width`` px wide: a title, a colour ramp with labelled ticks (ticks:
    list of (position 0..1 along the ramp, value)), then (colour, name) swatches."""
    h, left, right = 58, 8, 8
    out = np.full((h, width, 3), 255, np.uint8)
    cv2.putText(out, title, (left, 14), FONT, 0.42, BLACK, 1, cv2.LINE_AA)
    sw_w = sum(22 + cv2.getTextSize(n, FONT, 0.4, 1)[0][0] + 14 for _, n in swatches)
    x0, x1 = left, max(left + 60, width - right - sw_w)
    ramp = unit_to_colour(np.linspace(0, 1, x1 - x0, dtype=np.float32))
    out[20:36, x0:x1] = ramp[None, :, :]
    for pos, val in ticks:
        x = int(round(x0 + pos * (x1 - x0 - 1)))
        cv2.line(out, (x, 36), (x, 40), BLACK, 1)
        text = fmt(val)
        tw = cv2.getTextSize(text, FONT, 0.38, 1)[0][0]
        tx = min(max(x - tw // 2, 0), width - tw)
        cv2.putText(out, text, (tx, 52), FONT, 0.38, BLACK, 1, cv2.LINE_AA)
    x = x1 + 14
    for colour, name in swatches:
        cv2.rectangle(out, (x, 20), (x + 16, 36), colour, -1)
        cv2.rectangle(out, (x, 20), (x + 16, 36), (128, 128, 128), 1)
        cv2.putText(out, name, (x + 20, 33), FONT, 0.4, BLACK, 1, cv2.LINE_AA)
        x += 22 + cv2.getTextSize(name, FONT, 0.4, 1)[0][0] + 14
    return out


def depth_colorbar(near: float, far: float, width: int = 480) -> np.ndarray:
    """The key of :func:`colorize_depth` for ``near``..``far`` metres: a ramp from near (red) to
    far (blue) with ticks in metres, and the black "unknown" swatch. 58 x width x 3 uint8."""
    near, far = _span(near, far)

    def colours(u):  # u along the bar is depth, linear in metres
        z = near + u * (far - near)
        inv = _depth_unit(z[None, :], near, far)[0]
        return cv2.applyColorMap(np.round(inv * 255).astype(np.uint8)[None], cv2.COLORMAP_TURBO)[0]

    ticks = [((v - near) / (far - near), v) for v in _nice_ticks(near, far)]
    digits = 2 if far - near < 1 else 1

    def fmt(v):
        return f"{v:.{digits}f}"

    return _bar(width, colours, ticks, fmt, "depth [m]", [(BLACK, "unknown")])


# -- support codes -------------------------------------------------------------------------

# rigkit.fit.base.Support codes (uint8) -> (BGR colour, name); tests check they stay in step
SUPPORT_COLOURS = {
    0: (0, 0, 0),
    1: (80, 200, 80),
    2: (220, 160, 40),
    3: (40, 40, 220),
    4: (110, 110, 110),
}
SUPPORT_NAMES = {0: "unknown", 1: "observed", 2: "filled", 3: "occluded", 4: "outside view"}


def support_image(support: np.ndarray) -> np.ndarray:
    """Colour-code an H x W uint8 support map (codes of ``rigkit.fit.base.Support``) as
    H x W x 3 uint8 BGR; the key is :func:`support_legend`."""
    s = np.asarray(support)
    if s.ndim != 2:
        raise ValueError(f"support must be H x W, got shape {s.shape}")
    lut = np.zeros((256, 3), np.uint8)
    for code, col in SUPPORT_COLOURS.items():
        lut[code] = col
    return lut[s.astype(np.uint8)]


def support_legend(width: int = 480) -> np.ndarray:
    """The key of :func:`support_image`: a swatch and the name of every code (with its
    number, as written in the raw ``--out-support`` PNG). H x width x 3 uint8."""
    items = [(SUPPORT_COLOURS[c], f"{c} {SUPPORT_NAMES[c]}") for c in sorted(SUPPORT_COLOURS)]
    rows, row, x = [], [], 8
    for colour, name in items:  # wrap onto a second line when the picture is narrow
        w = 22 + cv2.getTextSize(name, FONT, 0.4, 1)[0][0] + 14
        if row and x + w > width:
            rows.append(row)
            row, x = [], 8
        row.append((colour, name, x))
        x += w
    rows.append(row)
    out = np.full((20 + 22 * len(rows), width, 3), 255, np.uint8)
    cv2.putText(out, "support (how each pixel got its depth)", (8, 14), FONT, 0.42, BLACK, 1,
                cv2.LINE_AA)  # fmt: skip
    for i, row in enumerate(rows):
        y = 20 + 22 * i
        for colour, name, x in row:
            cv2.rectangle(out, (x, y), (x + 16, y + 16), colour, -1)
            cv2.rectangle(out, (x, y), (x + 16, y + 16), (128, 128, 128), 1)
            cv2.putText(out, name, (x + 20, y + 13), FONT, 0.4, BLACK, 1, cv2.LINE_AA)
    return out


def support_picture(support: np.ndarray) -> np.ndarray:
    """The colour support picture written beside ``--out-support``: codes coloured, legend below."""
    return with_key(support_image(support), [support_legend])


# -- error maps ----------------------------------------------------------------------------

MISSING_COLOUR = (160, 60, 0)  # no prediction (BGR: blue)
NO_TRUTH_COLOUR = (90, 90, 90)  # no ground truth (grey)


def error_map(pred: np.ndarray, gt: np.ndarray, limit: float = 0.10) -> np.ndarray:
    """H x W x 3 uint8 picture of |pred - gt| / gt: black 0, bright up to ``limit`` (10%);
    missing prediction blue, no ground truth grey. The key is :func:`error_colorbar`."""
    pred, gt = np.asarray(pred, np.float32), np.asarray(gt, np.float32)
    if pred.shape != gt.shape or pred.ndim != 2:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} must be one H x W shape")
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(pred - gt) / gt
    img = cv2.applyColorMap(
        np.round(np.clip(np.nan_to_num(rel) / limit, 0, 1) * 255).astype(np.uint8),
        cv2.COLORMAP_INFERNO,
    )
    img[~np.isfinite(pred)] = MISSING_COLOUR
    img[~np.isfinite(gt)] = NO_TRUTH_COLOUR
    return img


def error_colorbar(width: int = 480, limit: float = 0.10) -> np.ndarray:
    """The key of :func:`error_map`: relative error 0..``limit`` in percent, and the swatches
    for a missing prediction and for pixels without ground truth."""

    def colours(u):
        return cv2.applyColorMap(np.round(u * 255).astype(np.uint8)[None], cv2.COLORMAP_INFERNO)[0]

    ticks = [(v / limit, v) for v in _nice_ticks(0, limit)]
    return _bar(
        width,
        colours,
        ticks,
        lambda v: f"{100 * v:.0f}%" + ("+" if abs(v - limit) < 1e-9 else ""),
        "error |pred - gt| / gt",
        [(MISSING_COLOUR, "no depth"), (NO_TRUTH_COLOUR, "no truth")],
    )


# -- layout --------------------------------------------------------------------------------


def side_by_side(images, height: int = 360) -> np.ndarray:
    """Resize each H x W (x 3) uint8 image to ``height`` and concatenate them left to right."""
    tiles = []
    for img in images:
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        w = max(1, round(img.shape[1] * height / img.shape[0]))
        tiles.append(cv2.resize(img, (w, height), interpolation=cv2.INTER_AREA))
    return np.concatenate(tiles, axis=1)


def label(img: np.ndarray, text: str) -> np.ndarray:
    """A copy of ``img`` with a caption bar on top."""
    bar = np.full((28, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (6, 20), FONT, 0.55, BLACK, 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def figure_grid(rows: list[list[tuple[str, np.ndarray]]], tile_height: int = 180) -> np.ndarray:
    """Labelled tiles in rows (each tile resized to ``tile_height``), padded to one width."""
    built = []
    for row in rows:
        tiles = []
        for text, img in row:
            if img.ndim == 2:
                img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
            w = max(1, round(img.shape[1] * tile_height / img.shape[0]))
            tiles.append(
                label(cv2.resize(img, (w, tile_height), interpolation=cv2.INTER_AREA), text)
            )
        built.append(np.concatenate(tiles, axis=1))
    return _stack(built)


def _stack(parts: list[np.ndarray]) -> np.ndarray:
    """Pictures one under the other, padded with white to the widest."""
    width = max(p.shape[1] for p in parts)
    padded = [
        np.pad(p, ((0, 0), (0, width - p.shape[1]), (0, 0)), constant_values=255) for p in parts
    ]
    return np.concatenate(padded, axis=0)


def with_key(img: np.ndarray, keys) -> np.ndarray:
    """``img`` with keys drawn under it, side by side when they fit.

    keys: functions of a width that return a key picture, e.g. ``support_legend`` or
    ``lambda w: depth_colorbar(near, far, w)``."""
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    w = img.shape[1]
    n = len(keys)
    each = w // n if w // n >= 360 else w  # narrow pictures get their keys one under another
    drawn = [k(each) for k in keys]
    if each < w:
        h = max(d.shape[0] for d in drawn)
        drawn = [
            np.pad(d, ((0, h - d.shape[0]), (0, 0), (0, 0)), constant_values=255) for d in drawn
        ]
        strip = np.concatenate(drawn, axis=1)
        return _stack([img, strip])
    return _stack([img, *drawn])


# -- calibration coverage ------------------------------------------------------------------

COVER_BACKGROUND = (30, 30, 30)
CORNER_USED, CORNER_REJECTED, EDGE_BAND = (80, 230, 80), (60, 60, 230), (90, 90, 90)


def cell_colour(count: int) -> tuple[int, int, int]:
    """The shade of a coverage cell with ``count`` corners: brighter green with more corners
    (saturating at 28); cells with none keep the background."""
    tint = min(1.0, 0.3 + count / 40)
    return (40, int(40 + 60 * tint), 40)


def coverage_legend(width: int, edge: float) -> np.ndarray:
    """The key of the calibration report's coverage panels (rigkit.calib.report), drawn on the
    picture: the dots, the cell shading and the grey frame of the edge band (``edge``: the share
    of each side that counts as the edge)."""
    lines = [
        ("dot", CORNER_USED, "corner used by the calibration"),
        ("dot", CORNER_REJECTED, "corner of a rejected view (not used)"),
        ("cells", None, "cells holding corners, brighter = more (1, 10, 28+); dark = none"),
        ("frame", EDGE_BAND, f"grey frame: inner edge of the {edge:.0%} border band; corners "
                             "outside it cover that edge (warned when an edge has none)"),
    ]  # fmt: skip
    out = np.full((10 + 22 * len(lines), width, 3), 255, np.uint8)
    for i, (kind, colour, text) in enumerate(lines):
        y = 6 + 22 * i
        sw = out[y : y + 16, 8:52]
        sw[:] = COVER_BACKGROUND
        if kind == "dot":
            for x in (16, 30, 44):
                cv2.circle(out, (x, y + 8), 2, colour, -1, cv2.LINE_AA)
        elif kind == "cells":
            for j, n in enumerate((1, 10, 28)):
                cv2.rectangle(out, (9 + 14 * j, y + 1), (20 + 14 * j, y + 14), cell_colour(n), -1)
        else:
            cv2.rectangle(out, (13, y + 3), (47, y + 12), colour, 1)
        cv2.putText(out, text, (60, y + 13), FONT, 0.4, BLACK, 1, cv2.LINE_AA)
    return out


# composed pictures (previews, matches, superpixels, calibration coverage), built on the above
from .figures import (  # noqa: E402, F401  (re-exported)
    coverage_image,
    draw_matches,
    draw_superpixels,
    feature_preview,
    fit_preview,
)
