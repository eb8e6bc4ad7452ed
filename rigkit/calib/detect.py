"""Board detection in images and videos, and pairing of views across cameras.

A view is identified by a key string: the file stem for images, the frame index for a video
(or the sync index of a timestamps CSV). Views of different cameras with the same pairing key
were taken at the same moment.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .. import _check
from ..errors import RigkitError
from .board import BoardSpec

VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


@dataclass
class Detection:
    """The board corners found in one view.

    ids: (N,) int32 corner ids; corners: (N, 2) float32 pixels; object_points: (N, 3) float32
    board coordinates in metres of the same corners.
    """

    ids: np.ndarray
    corners: np.ndarray
    object_points: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def subset(self, keep: np.ndarray) -> Detection:
        """The corners where the boolean or index array ``keep`` selects."""
        return Detection(self.ids[keep], self.corners[keep], self.object_points[keep])


@dataclass
class CameraViews:
    """Everything detected for one camera: image size (width, height), detections by view key,
    the number of frames read and the keys of frames where the board was not found."""

    name: str
    size: tuple[int, int]
    detections: dict[str, Detection]
    n_frames: int
    missed: list[str] = field(default_factory=list)


class BoardDetector:
    """Finds a board's corners: ChArUco through ``CharucoDetector.detectBoard`` (inverted and
    legacy variants), chessboards through ``findChessboardCornersSB``."""

    def __init__(self, spec: BoardSpec):
        self.spec = spec
        if spec.type == "charuco":
            self._board = spec.cv_board()
            cp = cv2.aruco.CharucoParameters()
            cp.tryRefineMarkers = True
            self._det = cv2.aruco.CharucoDetector(self._board, cp)
        self._points = spec.corner_points()

    def detect(self, image: np.ndarray) -> Detection | None:
        """Corners in an H x W (x 3) uint8 image, or None when the board is not found."""
        _check.image(image, "image")
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if self.spec.inverted:
            grey = 255 - grey
        if self.spec.type == "charuco":
            corners, ids, _, _ = self._det.detectBoard(grey)
            if ids is None or len(ids) == 0:
                return None
            obj, img = self._board.matchImagePoints(corners, ids)
            return Detection(
                ids.ravel().astype(np.int32),
                img.reshape(-1, 2).astype(np.float32),
                obj.reshape(-1, 3).astype(np.float32),
            )
        corners = _find_chessboard(grey, tuple(self.spec.squares))
        if corners is None:
            return None
        n = self.spec.n_corners
        return Detection(
            np.arange(n, dtype=np.int32), corners.reshape(-1, 2).astype(np.float32), self._points
        )


def _find_chessboard(grey: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Inner corners (N, 2) float32 or None.

    The SB detector finds the most boards (exhaustive search first, a plain one next: each finds
    boards the other misses), the classic one is the last resort. SB's own corner positions
    were 0.15-0.3 px off on rendered boards with blur (with or without CALIB_CB_ACCURACY), which
    biased fx by ~0.8% on OpenCV's sample set; cornerSubPix brings them to 0.02-0.04 px.
    """
    norm = cv2.CALIB_CB_NORMALIZE_IMAGE
    corners = None
    for flags in (norm | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY, norm):
        ok, c = cv2.findChessboardCornersSB(grey, pattern, flags=flags)
        if ok:
            corners = c
            break
    if corners is None:
        ok, c = cv2.findChessboardCorners(grey, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | norm)
        if not ok:
            return None
        corners = c
    pts = corners.reshape(pattern[1], pattern[0], 2)
    spacing = float(np.median(np.linalg.norm(np.diff(pts, axis=1), axis=2)))
    half = int(np.clip(0.35 * spacing, 2, 11))  # the window must stay inside one square
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    corners = cv2.cornerSubPix(grey, corners.reshape(-1, 1, 2), (half, half), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(np.float32)


# -- frame sources ----------------------------------------------------------------------------
def is_video(spec: str) -> bool:
    return Path(str(spec)).suffix.lower() in VIDEO_EXTS and Path(str(spec)).is_file()


def frame_source(spec, every: int = 1) -> tuple[int, Iterator[tuple[str, np.ndarray]]]:
    """(number of frames, iterator of (key, BGR image)) for a folder, a glob, one image file,
    or a video file (every ``every``-th frame, keyed by its frame index)."""
    from ..io import list_files, read_image
    from ..io.images import IMAGE_EXTS

    if every < 1:
        raise RigkitError("--every must be at least 1")
    if is_video(spec):
        cap = cv2.VideoCapture(str(spec))
        if not cap.isOpened():
            raise RigkitError(f"cannot open the video {spec} (OpenCV's FFMPEG backend refused it)")
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or 0

        def frames():
            i = 0
            try:
                while True:
                    ok = cap.grab()
                    if not ok:
                        break
                    if i % every == 0:
                        ok, img = cap.retrieve()
                        if ok:
                            yield str(i), img
                    i += 1
            finally:
                cap.release()

        return (total + every - 1) // every, frames()
    files = list_files(spec, IMAGE_EXTS)
    return len(files), ((f.stem, read_image(f)) for f in files)


def detect_views(
    name: str, spec, detector: BoardDetector, every: int = 1, progress=None
) -> CameraViews:
    """Detect the board in every frame of ``spec`` (see :func:`frame_source`)."""
    n, frames = frame_source(spec, every)
    if progress is not None:
        frames = progress(frames, desc=f"detect {name}", total=n)
    dets, missed, size, count = {}, [], None, 0
    samples, stride = [], max(1, n // 12)  # a few frames to diagnose a board never found
    for key, img in frames:
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise RigkitError(
                f"camera {name}: frame {key} is {w}x{h} but the first frame was {size[0]}x{size[1]}"
            )
        count += 1
        d = detector.detect(img)
        if d is None:
            missed.append(key)
            if (count - 1) % stride == 0 and len(samples) < 12:
                samples.append(img)
        else:
            dets[key] = d
    if count == 0:
        raise RigkitError(f"camera {name}: {spec} holds no readable frames")
    if not dets:
        hint = _variant_hint(detector.spec, samples)
        raise RigkitError(
            f"camera {name}: the board ({detector.spec.describe()}) was not found in any of its "
            f"{count} frames; "
            + (hint or "check the board file (type, squares, dictionary) and the images")
        )
    return CameraViews(name, size, dets, count, missed)


def _variant_hint(spec: BoardSpec, samples: list[np.ndarray]) -> str | None:
    """When a board is never found, try the variants people get wrong: the pre-4.6 pattern
    (boards with an even number of rows changed in OpenCV 4.6) and inverted colours."""
    from dataclasses import replace

    variants = []
    if spec.type == "charuco" and spec.squares[1] % 2 == 0:
        variants.append((replace(spec, legacy=not spec.legacy), f"legacy: {not spec.legacy}"))
    variants.append((replace(spec, inverted=not spec.inverted), f"inverted: {not spec.inverted}"))
    for variant, fix in variants:
        det = BoardDetector(variant)
        if any(det.detect(img) is not None for img in samples):
            return f"it is found with '{fix}' in the board file, so set that"
    return None


# -- pairing ----------------------------------------------------------------------------------
def pair_keys(views: dict[str, CameraViews]) -> dict[str, dict[str, str]]:
    """For each camera, a map from its view keys to shared pairing keys.

    Keys that are equal across cameras pair directly (same file stem, same frame index). When no
    key is shared, stems pair by their trailing number (``left01.jpg`` with ``right01.jpg``).
    """
    if len(views) < 2:
        return {n: {k: k for k in v.detections} for n, v in views.items()}
    all_keys = {n: list(v.detections) + v.missed for n, v in views.items()}
    common = set.intersection(*(set(k) for k in all_keys.values()))
    if common:
        return {n: {k: k for k in v.detections} for n, v in views.items()}
    out = {}
    for n, keys in all_keys.items():
        nums = {}
        for k in keys:
            m = re.search(r"(\d+)$", k)
            if m is None or int(m.group(1)) in nums.values():
                raise RigkitError(
                    "no file names match between the cameras, and the names do not end in "
                    "distinct frame numbers; name paired images alike (left/01.png, right/01.png)"
                )
            nums[k] = int(m.group(1))
        out[n] = {k: str(nums[k]) for k in views[n].detections}
    return out


def _video_frame_count(source) -> int | None:
    """Frames in a video file (OpenCV's count), or None when ``source`` is not a video."""
    if not is_video(source):
        return None
    cap = cv2.VideoCapture(str(source))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()
    return n if n > 0 else None


def timestamp_keys(csv_path, views: dict[str, CameraViews], sources: dict[str, str]):
    """Pairing keys from a caliscope-style timestamps CSV (``sync_index, cam_id, frame_index``,
    or caliscope's older ``sync_index, cam_id, frame_time`` without ``frame_index``).

    Each camera's cam_id is the number its video file or its name ends with (``cam_2.mp4``).
    The k-th frame of a video is the k-th row of its cam_id in frame_index order (older files:
    in frame_time order, which needs exactly one row per frame of the video); it gets that
    row's sync_index as its pairing key.
    """
    path = Path(csv_path)
    if not path.is_file():
        raise RigkitError(f"timestamps file {path} does not exist")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    cols = set(rows[0]) if rows else set()
    order_by = "frame_index" if "frame_index" in cols else "frame_time"
    need = {"sync_index", "cam_id", order_by}
    if not rows or not need <= cols:
        raise RigkitError(
            f"timestamps file {path} needs the columns sync_index, cam_id and frame_index (or "
            "caliscope's older frame_time)"
        )
    by_cam: dict[int, list[tuple[float, int]]] = {}
    try:
        for r in rows:
            by_cam.setdefault(int(r["cam_id"]), []).append(
                (float(r[order_by]), int(r["sync_index"]))
            )
    except (TypeError, ValueError):
        raise RigkitError(f"timestamps file {path} has a row that is not numbers") from None
    out = {}
    for name, cv in views.items():
        m = re.search(r"(\d+)$", Path(str(sources[name])).stem) or re.search(r"(\d+)$", name)
        if m is None or int(m.group(1)) not in by_cam:
            raise RigkitError(
                f"camera {name}: cannot tell its cam_id in {path.name}; name the camera or its "
                "video after the id (cam_0.mp4)"
            )
        cam_rows = by_cam[int(m.group(1))]
        if order_by == "frame_time":
            # no frame_index: the k-th frame time is the k-th frame only if every frame is
            # listed once and the times increase
            n_video = _video_frame_count(sources[name])
            times = sorted(t for t, _ in cam_rows)
            if n_video is None or len(cam_rows) != n_video or len(set(times)) != len(times):
                what = f"{n_video} frames" if n_video is not None else "no video frame count"
                raise RigkitError(
                    f"camera {name}: {path.name} lists {len(cam_rows)} frame times for cam_id "
                    f"{m.group(1)} but {Path(str(sources[name])).name} has {what}, so its "
                    "frame times cannot be matched to video frames"
                )
        order = [s for _, s in sorted(cam_rows)]
        out[name] = {k: str(order[int(k)]) for k in cv.detections if int(k) < len(order)}
    return out
