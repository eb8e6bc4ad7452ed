"""Support codes: how a pixel of a fitted depth map got its value.

They sit below every method and below ``rigkit.densify`` (which marks filled pixels), so both
reach them without an import loop (``rigkit.fit.base`` re-exports them).
"""

from __future__ import annotations

from enum import IntEnum


class Support(IntEnum):
    """How a pixel of ``DepthResult.depth`` got its value (stored as uint8 in ``support``)."""

    UNKNOWN = 0  # no depth
    OBSERVED = 1  # measured: reprojected from the RealSense, or a feature match
    FILLED = 2  # inferred: hole filling, superpixel fill, interpolation
    OCCLUDED = 3  # seen by the mono camera, hidden from the RealSense (no depth)
    OUTSIDE = 4  # outside the RealSense field of view (no depth)
