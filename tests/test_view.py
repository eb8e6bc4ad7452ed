"""`rigkit view` writes a Rerun recording that Rerun's own reader reads back: the frustums at the
rig's poses, the image, the depth and its point cloud."""

import numpy as np
import pytest

from rigkit import io
from rigkit.cli import main
from rigkit.synthetic import example_rig

rr = pytest.importorskip("rerun", reason="rerun-sdk (the [view] extra) writes the recording")


def _read(path) -> dict:
    """entity path -> {column name: first row's value} of every chunk, via rerun.chunk."""
    from rerun.chunk import RrdReader

    out: dict = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            cols[name] = batch.column(name)[0].as_py()
    return out


def test_view_writes_frustums_image_depth_and_cloud(tmp_path, capsys):
    rig = example_rig(mono_size=(64, 48), rs_size=(32, 24))
    rig.save(tmp_path / "rig.yaml")
    depth = np.full((48, 64), 2.0, np.float32)
    depth[:10] = np.nan  # unknown rows make no points
    io.write_depth(tmp_path / "d.npy", depth, camera=rig)  # recorded on mono, the reference
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    io.write_image(tmp_path / "mono.png", img)
    argv = ["view", "--rig", str(tmp_path / "rig.yaml"), "--depth", str(tmp_path / "d.npy")]
    argv += ["--image", f"mono={tmp_path / 'mono.png'}", "--out", str(tmp_path / "s.rrd")]
    assert main(argv) == 0
    assert "depth on mono" in capsys.readouterr().out
    rec = _read(tmp_path / "s.rrd")
    assert {"/world/mono/image", "/world/realsense/image", "/world/mono/points"} <= set(rec)
    # the RealSense frustum sits where the rig puts it: centre -R^T t in the reference frame
    R, t = rig.poses["realsense"]
    got = np.array(rec["/world/realsense"]["Transform3D:translation"][0])
    assert np.allclose(got, -R.T @ t, atol=1e-6)
    pin = rec["/world/mono/image"]
    assert pin["Pinhole:resolution"] == [[64.0, 48.0]]
    K = np.array(pin["Pinhole:image_from_camera"][0]).reshape(3, 3).T  # stored column-major
    assert np.allclose(K, rig["mono"].K, rtol=1e-6)
    pts = np.array(rec["/world/mono/points"]["Points3D:positions"])
    assert len(pts) == 38 * 64 and np.allclose(pts[:, 2], 2.0)
    first = rig["mono"].backproject(np.array([[0.0, 10.0]]), [2.0])[0]
    assert np.allclose(pts[0], first, atol=1e-5)
    cols = np.array(rec["/world/mono/points"]["Points3D:colors"], np.uint32)
    r, g, b = img[10, 0][::-1]  # RGBA packed in one u32
    assert cols[0] == (int(r) << 24) | (int(g) << 16) | (int(b) << 8) | 255


def test_view_refuses_a_depth_on_another_camera(tmp_path, capsys):
    rig = example_rig(mono_size=(64, 48), rs_size=(32, 24))
    rig.save(tmp_path / "rig.yaml")
    other = rig["mono"].scaled(64, 48)
    other = type(other)(64, 48, other.K * [[1.2], [1.2], [1]], [])
    io.write_depth(tmp_path / "d.npy", np.ones((48, 64), np.float32), camera=other)
    argv = ["view", "--rig", str(tmp_path / "rig.yaml"), "--depth", str(tmp_path / "d.npy")]
    assert main([*argv, "--out", str(tmp_path / "s.rrd")]) == 2
    assert "none of the rig's" in capsys.readouterr().err
    assert not (tmp_path / "s.rrd").exists()
