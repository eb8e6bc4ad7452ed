"""The one exception type whose message is shown to users as it is.

Anything a user can cause (a missing file, a malformed rig file, a board that is not in view)
raises :class:`RigkitError` with one plain sentence. The CLI prints that sentence and exits
non-zero; other exceptions are bugs and get a short "internal error" line instead.
"""

from contextlib import contextmanager


class RigkitError(Exception):
    """A problem with the user's input or environment, described in one sentence."""


class InputError(RigkitError, ValueError):
    """Bad input data (wrong shape, dtype, size or value). Also a ValueError for API callers."""


@contextmanager
def given_by(flag: str):
    """Name the flag that gave an input in any RigkitError raised in the block: "--depth:
    depth file X is cut short ...", so a user with five inputs knows which one to fix. A
    message that already starts with a flag is left as it is."""
    try:
        yield
    except RigkitError as exc:
        msg = str(exc)
        if msg.startswith("--"):
            raise
        raise type(exc)(f"{flag}: {msg}") from None


class DiskFullError(RigkitError):
    """A write failed because the disk (or the user's quota) is full. No later frame can be
    written either, so a batch stops on it even under ``--on-error skip``."""
