"""A recording's container checked before it is played, so damage is reported as damage.

A rosbag2 ``.db3`` is an SQLite database. With bytes flipped in its page structure, pyrealsense2
and rosbags play none or part of it without an error, and the user is told that the mono frames
had no recorded frame within 50 ms. SQLite's own ``PRAGMA quick_check`` reads every page's
structure (not the frame data inside the rows) and says exactly what is broken. Bytes flipped
inside a row leave the structure whole, so the small ``topics`` table is read too: every topic
name and type must be clean UTF-8 of the shape ROS gives them, and every message must name a
topic the file declares. The check is read-only and needs no lock (``immutable=1``), so it works
on read-only shares too.
"""

from __future__ import annotations

import re
import sqlite3
import threading
from pathlib import Path

from ..errors import RigkitError

_TOPIC = re.compile(r"^/[A-Za-z0-9_/~]*$")
_TYPE = re.compile(r"^[A-Za-z0-9_]+/(msg/)?[A-Za-z0-9_]+$")
_MMAP_BYTES = 1 << 40  # as much as SQLite allows (its build caps it; the rest is read)


def check_sqlite(path) -> dict | None:
    """Raise RigkitError, in one sentence, when the ``.db3`` file ``path`` is not a sound SQLite
    database. When SQLite finds its structure whole, return {topic name: message count} of a
    rosbag2 file (the frames it holds, for the playback's own count to be held against), or
    None for a database without rosbag2's tables."""
    p = Path(path)
    uri = f"{p.resolve().as_uri()}?mode=ro&immutable=1"
    try:
        con = sqlite3.connect(uri, uri=True, check_same_thread=False)  # closed in a thread
        con.text_factory = bytes  # damaged text must not raise inside sqlite3
        # The check reads every page: through a memory map instead of a read() per page it
        # takes a third of the time (a 471 MB recording, warm: 27 against 89 ms, measured),
        # and opening a recording then costs less than pyrealsense2's pipeline start.
        con.execute(f"PRAGMA mmap_size={_MMAP_BYTES}")
        try:
            rows = con.execute("PRAGMA quick_check").fetchall()
            topics = _tables(con)
        finally:
            # unmapping the pages the check read takes a while (8 ms for 471 MB): not on the
            # way to the first frame
            threading.Thread(target=con.close, name="rigkit-sqlite-close", daemon=True).start()
    except UnicodeDecodeError:  # the check's own report holds damaged names
        raise RigkitError(
            f"recording {p} is corrupt: SQLite's structure check reports damaged text in it; "
            "it cannot be played"
        ) from None
    except sqlite3.DatabaseError as exc:
        raise RigkitError(
            f"recording {p} is corrupt: SQLite cannot read it ({exc}); it cannot be played"
        ) from None
    report = [r[0].decode(errors="replace") for r in rows]
    if report != ["ok"]:
        first = report[0].replace("*** in database main ***", "").strip().splitlines()[0]
        raise RigkitError(
            f"recording {p} is corrupt: SQLite finds {len(report)} problem(s) in its structure, "
            f"the first: {first}; it cannot be played"
        )
    if topics is None:
        return None
    bad = _bad_topic(topics[0], list(topics[1]))
    if bad:
        raise RigkitError(f"recording {p} is corrupt: {bad}; it cannot be played")
    names = {tid: name.decode() for tid, name, _ in topics[0]}
    return {names[tid]: n for tid, n in topics[1].items()}


def _tables(con):
    """(topic rows, {topic id: message count}) of a rosbag2 file, or None when it has no such
    tables."""
    names = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if not {b"topics", b"messages"} <= names:
        return None
    topics = con.execute("SELECT id, name, type FROM topics").fetchall()
    used = dict(con.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id"))
    return topics, used


def _bad_topic(topics, used) -> str | None:
    ids = set()
    for tid, name, kind in topics:
        try:
            name_s, kind_s = name.decode(), kind.decode()
        except (UnicodeDecodeError, AttributeError):
            return f"topic {tid} has a damaged name or type ({name!r}, {kind!r})"
        if not _TOPIC.match(name_s) or not _TYPE.match(kind_s):
            return f"topic {tid} has a damaged name or type ({name_s!r}, {kind_s!r})"
        ids.add(tid)
    stray = [u for u in used if u not in ids]
    if stray:
        return f"messages name {len(stray)} topic(s) the file does not declare"
    return None
