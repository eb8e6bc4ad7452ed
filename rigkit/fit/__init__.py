"""Depth-fitting methods, registered by name so ``--method`` maps to them.

``FITTERS[name](**options)`` builds a fitter; ``fitter.fit(mono, rs_color, rs_depth, rig)``
returns a :class:`DepthResult`. A method registers itself with ``@register("name")``.
"""

from __future__ import annotations

from .base import DepthFitter, DepthResult, Support, merge_conf

FITTERS: dict[str, type] = {}


def register(name: str):
    """Class decorator: add a DepthFitter class to ``FITTERS`` under ``name``."""

    def deco(cls):
        cls.name = name
        FITTERS[name] = cls
        return cls

    return deco


def fit(method: str, mono, rs_color, rs_depth, rig=None, **options) -> DepthResult:
    """Build ``FITTERS[method](**options)`` and run it once."""
    if method not in FITTERS:
        from ..errors import InputError

        raise InputError(f"unknown method {method!r}; choose one of {', '.join(sorted(FITTERS))}")
    return FITTERS[method](**options).fit(mono, rs_color, rs_depth, rig)


# Importing the method modules registers them (after FITTERS exists).
from . import auto, feature, reproject  # noqa: E402, F401

__all__ = ["FITTERS", "DepthFitter", "DepthResult", "Support", "fit", "merge_conf", "register"]
