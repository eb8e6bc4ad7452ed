"""Rig calibration from ChArUco or chessboard views.

``board`` (board files, printable boards), ``detect`` (corners in images and videos, pairing of
views), ``solve`` (intrinsics, outlier rejection, cross-validation), ``extrinsics`` (poses
between cameras), ``pipeline`` (the whole calibration), ``report`` (JSON, text and coverage
PNG), ``views`` (synthetic ChArUco renders with exact ground truth).
"""

from .board import BoardSpec, board_from_dict, load_board, write_board
from .detect import BoardDetector, CameraViews, Detection
from .pipeline import Calibration, calibrate_sources, calibrate_views

__all__ = [
    "BoardDetector",
    "BoardSpec",
    "Calibration",
    "CameraViews",
    "Detection",
    "board_from_dict",
    "calibrate_sources",
    "calibrate_views",
    "load_board",
    "write_board",
]
