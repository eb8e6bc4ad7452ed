"""Lazy, friendly imports of the heavy optional-at-runtime dependencies.

pyrealsense2 and open3d both dlopen ``libusb-1.0.so.0``. A fresh Debian machine lacks it, so
before their first import we preload the copy shipped by the ``libusb-package`` wheel (a declared
dependency) into the global symbol namespace. The system library wins when it exists. Both modules
are imported only inside the functions that need them, so ``rigkit --help`` stays fast.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib
from types import ModuleType

from .errors import RigkitError

_libusb_done = False


def ensure_libusb() -> None:
    """Make ``libusb-1.0.so.0`` loadable for pyrealsense2 / open3d (idempotent)."""
    global _libusb_done
    if _libusb_done:
        return
    _libusb_done = True
    try:
        ctypes.CDLL("libusb-1.0.so.0", mode=ctypes.RTLD_GLOBAL)
        return
    except OSError:
        pass
    try:
        import libusb_package
    except ImportError:
        return  # the import below will then fail with our "install" message
    path = libusb_package.get_library_path()
    if path is not None:
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)


def _import(name: str, pip_name: str, why: str) -> ModuleType:
    ensure_libusb()
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise RigkitError(
            f"{why} needs the Python package '{pip_name}', which failed to import ({exc}); "
            f"install it with: pip install {pip_name}"
        ) from exc


def open3d(why: str = "this command") -> ModuleType:
    """Import open3d (about 0.7 s and 200 MiB), with a clear message if it is unusable."""
    return _import("open3d", "open3d", why)


def realsense(why: str = "this command") -> ModuleType:
    """Import pyrealsense2, with a clear message if it is unusable."""
    return _import("pyrealsense2", "pyrealsense2", why)
