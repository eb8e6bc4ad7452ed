"""rigkit: depth maps for any monocular camera mounted beside an Intel RealSense.

The public classes ``Camera`` and ``Rig`` are importable from here; everything heavy
(open3d, pyrealsense2) is imported lazily by the modules that need it.
"""

from .camera import Camera
from .errors import InputError, RigkitError
from .rig import Rig

__version__ = "0.1.0"  # the only place the version is written (pyproject.toml reads it)
__all__ = ["Camera", "Rig", "RigkitError", "InputError", "__version__"]
