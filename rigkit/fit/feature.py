"""Placeholder: the 'feature' method is being built (see its issue). It registers the name so the
CLI lists it, and says clearly that it is not available yet."""

from ..errors import RigkitError
from . import register


@register("feature")
class _NotYet:
    default_conf: dict = {}

    def __init__(self, **options):
        raise RigkitError("method 'feature' is not yet available in this version of rigkit")
