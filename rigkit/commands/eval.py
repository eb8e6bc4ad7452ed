"""`rigkit eval` (being built; see its issue)."""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("rest", nargs="*", help="(not yet available)")


def run(args) -> int:
    from ..errors import RigkitError

    raise RigkitError("'rigkit eval' is not yet available in this version of rigkit")
