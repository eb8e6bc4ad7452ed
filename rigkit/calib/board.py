"""Calibration boards: the board YAML, OpenCV board objects, and printable images at true scale.

A board file (presets in ``calib/boards/``)::

    type: charuco          # or: chessboard
    squares: [cols, rows]  # squares along x and y (for a chessboard: inner corners)
    square: 0.040          # metres
    marker: 0.030          # metres (charuco only)
    dictionary: DICT_5X5_100
    legacy: false          # OpenCV's pre-4.6 pattern for boards with an even number of rows
    inverted: false        # white markers on black

Board coordinates: x along the columns, y along the rows, z into the board, metres, with the
origin at the board's top-left outer corner (ChArUco) or at the first inner corner (chessboard),
as OpenCV defines them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from ..errors import RigkitError

_KEYS = ("type", "squares", "square", "marker", "dictionary", "legacy", "inverted")
_DICTS = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board. ``squares`` is (cols, rows): squares for ChArUco, inner corners for a
    chessboard; ``square`` and ``marker`` are edge lengths in metres."""

    type: str
    squares: tuple[int, int]
    square: float
    marker: float | None = None
    dictionary: str | None = None
    legacy: bool = False
    inverted: bool = False

    @property
    def n_corners(self) -> int:
        """How many corners the board carries (ChArUco: inner chessboard corners)."""
        c, r = self.squares
        return (c - 1) * (r - 1) if self.type == "charuco" else c * r

    @property
    def size_m(self) -> tuple[float, float]:
        """Printed pattern size (width, height) in metres, without margin."""
        c, r = self.squares
        if self.type == "chessboard":  # inner corners + 1 squares each way
            c, r = c + 1, r + 1
        return (c * self.square, r * self.square)

    def describe(self) -> str:
        """One line with every parameter, as printed in the margin of the board."""
        c, r = self.squares
        if self.type == "chessboard":
            s = f"chessboard {c}x{r} inner corners, square {self.square * 1000:g} mm"
        else:
            s = (
                f"charuco {c}x{r} squares, square {self.square * 1000:g} mm, "
                f"marker {self.marker * 1000:g} mm, {self.dictionary}"
            )
            if self.legacy:
                s += ", legacy pattern"
        if self.inverted:
            s += ", inverted"
        return s

    def to_dict(self) -> dict:
        d = asdict(self)
        d["squares"] = list(self.squares)
        if self.type == "chessboard":
            d.pop("marker")
            d.pop("dictionary")
        return d

    def cv_board(self):
        """The OpenCV ``CharucoBoard`` (ChArUco only)."""
        if self.type != "charuco":
            raise RigkitError("a chessboard has no ChArUco board object")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        b = cv2.aruco.CharucoBoard(tuple(self.squares), self.square, self.marker, d)
        if self.legacy:
            b.setLegacyPattern(True)
        return b

    def corner_points(self) -> np.ndarray:
        """(n_corners, 3) float32 board coordinates of every corner, indexed by corner id."""
        if self.type == "charuco":
            return np.asarray(self.cv_board().getChessboardCorners(), np.float32).reshape(-1, 3)
        c, r = self.squares
        x, y = np.meshgrid(np.arange(c), np.arange(r))  # OpenCV's order: x fastest
        pts = np.stack([x.ravel(), y.ravel(), np.zeros(c * r)], axis=1) * self.square
        return pts.astype(np.float32)


def board_from_dict(data, source: str = "board file") -> BoardSpec:
    """Check a parsed board file and build a BoardSpec; one clear RigkitError per problem."""
    if not isinstance(data, dict):
        raise RigkitError(f"{source} is empty or not a YAML mapping")
    unknown = [k for k in data if k not in _KEYS]
    if unknown:
        raise RigkitError(f"{source}: unknown key {unknown[0]!r} (the keys are {', '.join(_KEYS)})")
    kind = data.get("type", "charuco")
    if kind not in ("charuco", "chessboard"):
        raise RigkitError(f"{source}: type must be 'charuco' or 'chessboard', got {kind!r}")
    sq = data.get("squares")
    if (
        not isinstance(sq, (list, tuple))
        or len(sq) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in sq)
        or min(sq) < (3 if kind == "chessboard" else 2)
    ):
        raise RigkitError(f"{source}: squares must be [cols, rows], two integers of at least 2")
    square = _length(data, "square", source)
    marker = dictionary = None
    if kind == "charuco":
        marker = _length(data, "marker", source)
        if marker >= square:
            raise RigkitError(
                f"{source}: the marker ({marker * 1000:g} mm) must be smaller than the square "
                f"({square * 1000:g} mm)"
            )
        dictionary = data.get("dictionary")
        if dictionary not in _DICTS:
            raise RigkitError(
                f"{source}: unknown dictionary {dictionary!r}; use one of OpenCV's names such "
                "as DICT_4X4_50, DICT_5X5_100 or DICT_6X6_250"
            )
        n_markers = (sq[0] * sq[1]) // 2
        capacity = len(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)).bytesList)
        if n_markers > capacity:
            raise RigkitError(
                f"{source}: a {sq[0]}x{sq[1]} board needs {n_markers} markers but {dictionary} "
                f"holds only {capacity}"
            )
    flags = {}
    for key in ("legacy", "inverted"):
        v = data.get(key, False)
        if not isinstance(v, bool):
            raise RigkitError(f"{source}: {key} must be true or false, got {v!r}")
        flags[key] = v
    return BoardSpec(kind, (sq[0], sq[1]), square, marker, dictionary, **flags)


def _length(data: dict, key: str, source: str) -> float:
    v = data.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
        raise RigkitError(f"{source}: {key} must be a positive length in metres, got {v!r}")
    if v > 1.0:  # nobody prints a 1 m square; this is millimetres written as metres
        raise RigkitError(
            f"{source}: {key} is {v} m; lengths are in metres (did you mean {v / 1000:g}?)"
        )
    return float(v)


def load_board(path) -> BoardSpec:
    """Read and check a board YAML file."""
    path = Path(path)
    if path.is_dir():
        raise RigkitError(f"board file {path} is a folder, not a file")
    if not path.is_file():
        raise RigkitError(f"board file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text(errors="replace"))
    except yaml.YAMLError:
        raise RigkitError(f"board file {path} is not valid YAML") from None
    return board_from_dict(data, source=f"board file {path}")


# -- printable boards -------------------------------------------------------------------------
MAX_DPI = 4800  # beyond any office or photo printer's true resolution
MAX_BOARD_PIXELS = 1_000_000_000  # 1 GB of grey: an A0 board at 1000 dpi fits


def board_image(spec: BoardSpec, dpi: float = 300.0, margin_mm: float = 10.0) -> np.ndarray:
    """The board at true scale for printing at ``dpi``: H x W uint8 grey, white margin of
    ``margin_mm`` around the pattern, the board parameters written in the bottom margin."""
    if not dpi > 0 or margin_mm < 0:
        raise RigkitError("the dpi must be positive and the margin at least 0 mm")
    px_per_m = dpi / 0.0254
    w_m, h_m = spec.size_m
    w, h = round(w_m * px_per_m), round(h_m * px_per_m)
    sq_px = spec.square * px_per_m
    if sq_px < 8:
        raise RigkitError(f"at {dpi:g} dpi a square is only {sq_px:.1f} px; raise --dpi")
    m = round(margin_mm / 25.4 * dpi)
    # the text needs ~4 mm; a smaller margin grows at the bottom only
    bottom = max(m, round(6 / 25.4 * dpi))
    page = (w + 2 * m) * (h + m + bottom)
    if dpi > MAX_DPI or page > MAX_BOARD_PIXELS:
        raise RigkitError(
            f"at {dpi:g} dpi with a {margin_mm:g} mm margin the page would be "
            f"{w + 2 * m}x{h + m + bottom} px ({page / 1e6:.0f} MP); rigkit writes at most "
            f"{MAX_DPI} dpi and {MAX_BOARD_PIXELS / 1e6:.0f} MP, so lower --dpi or --margin-mm"
        )
    if spec.type == "charuco":
        pattern = spec.cv_board().generateImage((w, h), marginSize=0, borderBits=1)
    else:
        c, r = spec.squares[0] + 1, spec.squares[1] + 1
        ys, xs = np.mgrid[0:h, 0:w]
        cell = (np.minimum(xs * c // w, c - 1) + np.minimum(ys * r // h, r - 1)) % 2
        pattern = np.where(cell == 0, 0, 255).astype(np.uint8)
    if spec.inverted:
        pattern = 255 - pattern
    img = np.full((h + m + bottom, w + 2 * m), 255, np.uint8)
    img[m : m + h, m : m + w] = pattern
    text = f"rigkit board: {spec.describe()}; print at {dpi:g} dpi, 100% scale"
    scale_mm = 2.5  # cap height of the text
    font = cv2.FONT_HERSHEY_SIMPLEX
    fs = scale_mm / 25.4 * dpi / 22.0  # Hershey simplex caps are ~22 px at scale 1
    (tw, _), _ = cv2.getTextSize(text, font, fs, 1)
    if tw > img.shape[1] - 2:
        fs *= (img.shape[1] - 2) / tw
    thick = max(1, round(fs * 1.5))
    y = m + h + round(min(bottom * 0.6, 4.5 / 25.4 * dpi))
    cv2.putText(img, text, (max(1, m), y), font, fs, 0, thick, cv2.LINE_AA)
    return img


def write_board(spec: BoardSpec, path, dpi: float = 300.0, margin_mm: float = 10.0) -> Path:
    """Write the printable board: a PNG (or any image cv2 writes) carrying its dpi, or a PDF
    whose page is exactly the board's physical size (by the extension). Atomic. Returns path."""
    from .._atomic import atomic_write

    path = Path(path)
    img = board_image(spec, dpi, margin_mm)
    ext = path.suffix.lower()
    if ext == ".pdf":  # lossless (zlib): Pillow would embed the board as a JPEG
        from ..io.pdf import write_pdf_image

        return write_pdf_image(path, img, dpi)
    if ext in (".png", ".tif", ".tiff"):
        Image = _pillow()  # Pillow records the resolution, so viewers print at true scale
        pil = Image.fromarray(img)
        fmt = "PNG" if ext == ".png" else "TIFF"
        return atomic_write(path, lambda p: pil.save(p, fmt, dpi=(dpi, dpi), resolution=dpi))
    if ext in (".jpg", ".jpeg", ".bmp"):
        return atomic_write(path, lambda p: cv2.imwrite(str(p), img))
    raise RigkitError(
        f"cannot write a board as {ext or 'a file without extension'}; use .png or .pdf"
    )


def _pillow():
    try:
        from PIL import Image
    except ImportError:
        raise RigkitError("writing PDF or PNG boards needs Pillow: pip install pillow") from None
    return Image
