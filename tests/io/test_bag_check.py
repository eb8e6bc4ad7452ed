"""A damaged .db3 recording is reported as corrupt before it plays, not blamed on timestamps."""

import sqlite3

import pytest

from rigkit import RigkitError
from rigkit.io.bag_check import check_sqlite


def _bag(path, n=400):
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE topics (id INTEGER PRIMARY KEY, name TEXT, type TEXT)")
    con.execute(
        "CREATE TABLE messages "
        "(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, data BLOB)"
    )
    con.execute("CREATE INDEX timestamp_idx ON messages (timestamp ASC)")
    con.executemany(
        "INSERT INTO topics VALUES (?, ?, ?)",
        [
            (1, "/device_0/sensor_1/Color_0/image/data", "sensor_msgs/msg/Image"),
            (2, "/device_0/sensor_0/Depth_0/image/data", "sensor_msgs/msg/Image"),
        ],
    )
    con.executemany(
        "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
        [(1 + i % 2, i * 1000, bytes(range(256)) * 8) for i in range(n)],
    )
    con.commit()
    con.close()
    return path


def test_a_sound_recording_passes(tmp_path):
    check_sqlite(_bag(tmp_path / "ok.db3"))


def test_damaged_page_structure_is_reported_as_corrupt(tmp_path):
    p = _bag(tmp_path / "b.db3")
    data = bytearray(p.read_bytes())
    page = 4096
    for off in (2 * page, 3 * page):  # the b-tree page headers of the messages table
        data[off : off + 12] = b"\xff" * 12
    p.write_bytes(bytes(data))
    with pytest.raises(RigkitError, match=r"recording .*b\.db3 is corrupt: .*cannot be played"):
        check_sqlite(p)


def test_a_damaged_topic_name_is_reported_as_corrupt(tmp_path):
    p = _bag(tmp_path / "t.db3")
    data = p.read_bytes()
    at = data.index(b"sensor_msgs/msg/Image")
    p.write_bytes(data[: at + 12] + b"\x92" + data[at + 13 :])  # 'msg' -> '\x92sg'
    with pytest.raises(
        RigkitError, match=r"is corrupt: topic [12] has a damaged name or type .*\\x92sg"
    ):
        check_sqlite(p)


def test_messages_of_an_undeclared_topic_are_reported(tmp_path):
    p = _bag(tmp_path / "u.db3")
    con = sqlite3.connect(p)
    con.execute("UPDATE messages SET topic_id = 7 WHERE id = 3")
    con.commit()
    con.close()
    with pytest.raises(RigkitError, match="messages name 1 topic"):
        check_sqlite(p)


@pytest.mark.parametrize("keep", [0, 100, 5000])
def test_a_truncated_or_foreign_file_is_reported_as_corrupt(tmp_path, keep):
    p = _bag(tmp_path / "c.db3")
    p.write_bytes(p.read_bytes()[:keep] if keep else b"this is not a database at all")
    with pytest.raises(RigkitError, match="is corrupt"):
        check_sqlite(p)


def test_open_recording_refuses_a_damaged_rosbag2_file(tmp_path):
    from rigkit.io.realsense import open_recording

    p = _bag(tmp_path / "r.db3")
    p.write_bytes(p.read_bytes()[:6000])
    with pytest.raises(RigkitError, match="is corrupt"):
        open_recording(p)
