"""Loaders for the real benchmark sets in ``../shared/data`` (Middlebury 2003, 2005, 2014q)."""

from .middlebury import (
    DEV_SCENES,
    StereoScene,
    bundled_scene,
    find_data_root,
    load_middlebury,
    load_scene,
)

__all__ = [
    "DEV_SCENES",
    "bundled_scene",
    "StereoScene",
    "find_data_root",
    "load_middlebury",
    "load_scene",
]
