"""rigkit.pipeline.cluster against a real Dask cluster: a ``dask scheduler`` and two ``dask
worker`` processes on 127.0.0.1 (free ports), torn down even when a test fails."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigkit import cli, io
from rigkit import synthetic as syn
from rigkit._atomic import TEMP_MARK
from rigkit.datasets import bundled_scene
from rigkit.errors import RigkitError
from rigkit.pipeline import cluster
from rigkit.pipeline.batch import MANIFEST
from rigkit.rig import Rig

pytest.importorskip("distributed")
DASK = Path(sys.executable).with_name("dask")


def _stop(proc: subprocess.Popen) -> None:
    """Kill a process group we started (dask scheduler / worker), then reap it."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(10)


class Cluster:
    """A scheduler and its workers as subprocesses; ``address`` is tcp://127.0.0.1:PORT."""

    def __init__(self, tmp: Path, n_workers: int = 2):
        self.tmp, self.procs, self.workers = tmp, [], []
        env = {**os.environ, "PYTHONPATH": str(Path(cluster.__file__).parents[2])}
        env["DASK_DISTRIBUTED__WORKER__DAEMON"] = "False"
        self.env = env
        info = tmp / "scheduler.json"
        self.scheduler = self._start(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
            + ["--scheduler-file", str(info)],
            "scheduler",
        )
        deadline = time.monotonic() + 60
        while not info.exists() or not info.read_text().strip():
            if time.monotonic() > deadline or self.scheduler.poll() is not None:
                raise RuntimeError("dask scheduler did not start: " + self.log("scheduler"))
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written in one go, but give the write a moment
        self.address = json.loads(info.read_text())["address"]
        for i in range(n_workers):
            self.add_worker(f"w{i}")
        self.wait(n_workers)

    def _start(self, argv, name) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")  # noqa: SIM115 (closed with the process)
        proc = subprocess.Popen(
            [str(a) for a in argv], stdout=log, stderr=subprocess.STDOUT, env=self.env,
            start_new_session=True, cwd=self.tmp,
        )  # fmt: skip
        self.procs.append(proc)
        return proc

    def add_worker(self, name: str) -> subprocess.Popen:
        # no nanny: a SIGKILLed worker stays dead instead of being restarted
        argv = [DASK, "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
        argv += ["--host", "127.0.0.1", "--name", name, "--memory-limit", "0"]
        proc = self._start(argv, name)
        self.workers.append(proc)
        return proc

    def wait(self, n: int) -> None:
        import distributed

        with distributed.Client(self.address, timeout="30s") as c:
            c.wait_for_workers(n, timeout=90)

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()[-2000:]

    def close(self) -> None:
        for proc in reversed(self.procs):
            _stop(proc)


@pytest.fixture
def dask_cluster(tmp_path):
    d = tmp_path / "dask-cluster"
    d.mkdir()
    c = Cluster(d)
    try:
        yield c
    finally:
        c.close()


# --- the scheduler flag ---------------------------------------------------------------------


def test_parse_scheduler_takes_addresses_and_local_n_and_refuses_the_rest():
    assert cluster.parse_scheduler("tcp://127.0.0.1:8786").address == "tcp://127.0.0.1:8786"
    assert cluster.parse_scheduler("tls://node-3.lab:9000").address == "tls://node-3.lab:9000"
    assert cluster.parse_scheduler("local:3") == cluster.Scheduler(None, 3)
    assert cluster.parse_scheduler("local").workers == (os.cpu_count() or 1)
    for bad in ("127.0.0.1:8786", "tcp://host", "tcp://h:99999", "local:0", "local:x", ""):
        with pytest.raises(RigkitError, match="neither tcp://HOST:PORT|N >= 1"):
            cluster.parse_scheduler(bad)


def test_without_distributed_one_sentence_says_install_rigkit_cluster(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import now raises ImportError
    with pytest.raises(RigkitError, match=r"install it with: pip install 'rigkit\[cluster\]'"):
        cluster.distributed()
    with pytest.raises(RigkitError, match=r"rigkit\[cluster\]"), cluster.connect("local:1"):
        pass


def test_an_unreachable_scheduler_is_one_sentence():
    import socket

    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(
        RigkitError, match=f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}"
    ):
        with cluster.connect(f"tcp://127.0.0.1:{port}", timeout=2):
            pass


def test_chunk_size_aims_at_the_target_and_keeps_every_worker_busy():
    ex = cluster.DaskExecutor(client=None, target_s=1.0, first=2, spread=4)
    assert ex.chunk_size(1000, 2, None) == 2  # nothing measured yet
    assert ex.chunk_size(400, 2, 0.05) == 20  # 1 s of 50 ms frames
    assert ex.chunk_size(120, 2, 0.005) == 15  # 8 chunks over 2 workers = fair share
    # tiny frames: at most 64 a task, so what a task's jobs and rows hold in flight is the
    # same at 1,000 frames (fair share 125) as at 100,000 (1 s of 5 ms frames: 200)
    assert ex.chunk_size(1000, 2, 0.005) == ex.chunk_size(100_000, 2, 0.005) == 64
    assert ex.chunk_size(100_000, 2, 3.0) == 1  # slow frames: one per task
    assert ex.chunk_size(3, 8, 0.001) == 1
    assert cluster.DaskExecutor(None, chunk=7).chunk_size(10**6, 2, 0.001) == 7
    with pytest.raises(RigkitError, match="N >= 1"):
        cluster.DaskExecutor(None, chunk=0)


# --- a real scheduler and two real workers ----------------------------------------------------


def _rows(config, jobs):
    """A chunk's task for the executor tests: one row per job, saying which process ran it."""
    time.sleep(config["sleep"] * len(jobs))
    return [{"job": j, "pid": os.getpid()} for j in jobs]


def _client(c):
    import cloudpickle
    import distributed

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import tests
    return distributed.Client(c.address, timeout="30s")


def test_executor_yields_every_row_once_from_both_workers(dask_cluster):
    with _client(dask_cluster) as client:
        ex = cluster.DaskExecutor(client, target_s=0.2)
        rows = list(ex.map(_rows, {"sleep": 0.01}, list(range(120))))
    assert sorted(r["job"] for r in rows) == list(range(120))
    assert len({r["pid"] for r in rows}) == 2  # both workers took chunks
    assert ex.stats["sizes"][0] == 2 and max(ex.stats["sizes"]) > 2  # sized from the first ones
    assert sum(ex.stats["sizes"]) == 120


def test_a_worker_killed_mid_run_loses_no_row(dask_cluster):
    """SIGKILL one worker after about a third of the rows: its in-flight chunks rerun on the
    other one and every job comes back exactly once."""
    with _client(dask_cluster) as client:
        ex = cluster.DaskExecutor(client, chunk=4)
        rows, killed = [], None
        for row in ex.map(_rows, {"sleep": 0.02}, list(range(150))):
            rows.append(row)
            if killed is None and len(rows) >= 50:
                killed = dask_cluster.workers[0]
                os.kill(killed.pid, signal.SIGKILL)
    assert killed.wait(10) == -signal.SIGKILL
    assert sorted(r["job"] for r in rows) == list(range(150))
    assert {r["pid"] for r in rows[60:]} == {dask_cluster.workers[1].pid}


def test_a_worker_that_cannot_see_the_input_fails_before_any_work(dask_cluster, tmp_path):
    inp, out = tmp_path / "in", tmp_path / "out"
    inp.mkdir()
    with _client(dask_cluster) as client:
        cluster.check_paths(client, [inp], [out / "depth"])  # both seen: no error
        with pytest.raises(RigkitError, match=r"Dask worker tcp://127\.0\.0\.1:\d+ cannot see "
                           rf"the input {tmp_path}/gone \(on host"):  # fmt: skip
            cluster.check_paths(client, [inp, tmp_path / "gone"], [out])
        (out).mkdir()
        out.chmod(0o500)
        try:
            if not os.access(out, os.W_OK):  # root writes anywhere: nothing to test then
                with pytest.raises(RigkitError, match=f"cannot write the output folder {out}"):
                    cluster.check_paths(client, [inp], [out])
        finally:
            out.chmod(0o700)
        with pytest.raises(RigkitError, match="is relative"):
            cluster.check_paths(client, ["in"], [out])


def _write_then_hang(config, jobs):
    from rigkit._atomic import atomic_paths

    with atomic_paths([Path(config["out"]) / f"{j}.png" for j in jobs]) as tmps:
        for t in tmps:
            t.write_bytes(b"x")
        Path(config["flag"]).write_text("ready")
        time.sleep(600)  # killed here, with its temporary files on disk
    return []


def test_sweep_removes_a_killed_workers_temporaries_and_nothing_else(dask_cluster, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".mine.tmp").write_text("not rigkit's")
    flag = tmp_path / "flag"
    with _client(dask_cluster) as client:
        fut = client.submit(_write_then_hang, {"out": str(out), "flag": str(flag)}, [1, 2])
        deadline = time.monotonic() + 60
        while not flag.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len([p for p in out.iterdir() if ".rigkit-" in p.name]) == 2
        who = [w for w, keys in client.processing().items() if fut.key in keys]
        pids = client.run(os.getpid, workers=who)
        fut.cancel()  # else the scheduler reruns it on the other worker, which hangs as well
        for pid in pids.values():
            os.kill(pid, signal.SIGKILL)
        for w in dask_cluster.workers:
            if w.pid in pids.values():
                w.wait(10)
        assert cluster.sweep(client, [out]) == 2
    assert sorted(p.name for p in out.iterdir()) == [".mine.tmp"]


# --- rigkit fit / stereo --scheduler: the same outputs as one machine --------------------------


@functools.cache
def _scene():
    """A small rig (mono 160x120, RealSense 80x60) and its frame, rendered once."""
    rig = syn.example_rig(mono_size=(160, 120), rs_size=(80, 60))
    scene = syn.default_scene()
    mono, _ = syn.render(scene, rig["mono"])
    R, t = rig.poses["realsense"]
    color, depth = syn.render(scene, rig["realsense"], R, t)
    return rig, mono, color, depth


def _frames(d: Path, n: int) -> list[str]:
    """``n`` frames whose depth differs from frame to frame (so a mix-up shows), and the fit
    arguments reading them."""
    rig, mono, color, depth = _scene()
    rig.save(d / "rig.yaml")
    for k in "mcd":
        (d / k).mkdir(parents=True)
    for i in range(n):
        io.write_image(d / "m" / f"{i:03d}.png", mono)
        io.write_image(d / "c" / f"{i:03d}.png", color)
        io.write_depth(d / "d" / f"{i:03d}.png", depth * (1 + 0.002 * i))
    return ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image", str(d / "m"),
            "--depth", str(d / "d")]  # fmt: skip


def _files(folder: Path) -> dict:
    """{name: bytes} of every file in ``folder``, hidden ones (temporaries) included."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != MANIFEST}


def _outputs(folder: Path) -> dict:
    """A run's outputs (``_files``) and its manifest as {frame: row without its timing}."""
    files = _files(folder)
    rows = [json.loads(line) for line in (folder / MANIFEST).read_text().splitlines()]
    for r in rows:
        r.pop("seconds")
        for o in r["outputs"].values():  # the two runs write to two folders
            o["path"] = Path(o["path"]).relative_to(folder.parent).parts[1:]
    return {"files": files, "rows": {r["frame"]: r for r in rows}, "n_rows": len(rows)}


def _same_as_reference(got: dict, ref: dict, n: int) -> None:
    assert got["files"].keys() == ref["files"].keys()
    for name, data in ref["files"].items():
        assert got["files"][name] == data, name
    assert not [k for k in got["files"] if TEMP_MARK in k]
    assert got["n_rows"] == n and got["rows"] == ref["rows"]  # complete, each frame once
    assert all(r["status"] == "ok" for r in got["rows"].values())


def test_fit_through_a_tcp_scheduler_writes_what_one_machine_writes(dask_cluster, tmp_path):
    argv = _frames(tmp_path, 200)
    assert cli.main([*argv, "--out", str(tmp_path / "ref")]) == 0
    rc = cli.main([*argv, "--out", str(tmp_path / "dask"), "--scheduler", dask_cluster.address])
    assert rc == 0
    ref = _outputs(tmp_path / "ref")
    assert len([k for k in ref["files"] if k.endswith(".png")]) == 200
    _same_as_reference(_outputs(tmp_path / "dask"), ref, 200)


def test_a_worker_killed_after_a_third_loses_nothing(dask_cluster, tmp_path):
    """SIGKILL one worker once about a third of the depth maps exist: the run still exits 0,
    with every output identical to one machine's, no temporary file and a complete manifest."""
    argv = _frames(tmp_path, 200)
    argv += ["--preview", str(tmp_path / "ref_p")]
    assert cli.main([*argv, "--out", str(tmp_path / "ref")]) == 0
    out = tmp_path / "dask"
    argv[-1] = str(tmp_path / "dask_p")
    victim = dask_cluster.workers[0]
    seen = []

    def kill_after_a_third():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            n = len(list(out.glob("*.png"))) if out.is_dir() else 0
            if n >= 66:
                os.kill(victim.pid, signal.SIGKILL)
                seen.append(n)
                victim.wait(10)  # reaped, as its parent would: a zombie's pid looks alive
                return
            time.sleep(0.005)

    watcher = threading.Thread(target=kill_after_a_third)
    watcher.start()
    try:
        argv += ["--out", str(out), "--scheduler", dask_cluster.address, "--chunk-frames", "3"]
        rc = cli.main(argv)
    finally:
        watcher.join()
    assert rc == 0
    assert victim.returncode == -signal.SIGKILL and 66 <= seen[0] < 200  # killed mid-run
    _same_as_reference(_outputs(out), _outputs(tmp_path / "ref"), 200)
    assert _files(tmp_path / "dask_p") == _files(tmp_path / "ref_p")


def test_resume_across_cluster_runs_redoes_only_what_is_missing(dask_cluster, tmp_path):
    argv = _frames(tmp_path, 60)
    assert cli.main([*argv, "--out", str(tmp_path / "ref")]) == 0
    argv += ["--out", str(tmp_path / "dask"), "--scheduler", dask_cluster.address]
    assert cli.main(argv) == 0
    gone = [f"{i:03d}" for i in (3, 17, 41, 59)]
    for stem in gone:
        (tmp_path / "dask" / f"{stem}.png").unlink()
    assert cli.main([*argv, "--resume"]) == 0
    lines = (tmp_path / "dask" / MANIFEST).read_text().splitlines()
    assert sorted(json.loads(line)["frame"] for line in lines[60:]) == gone  # only those redone
    got = _outputs(tmp_path / "dask")
    assert got["files"] == _outputs(tmp_path / "ref")["files"]


def test_stereo_through_a_tcp_scheduler_writes_what_one_machine_writes(dask_cluster, tmp_path):
    s = bundled_scene()
    cams = {name: cam.scaled(370, 248) for name, cam in s.rig.cameras.items()}
    Rig(cams, s.rig.poses, reference=s.rig.reference).save(tmp_path / "rig.yaml")
    for k in ("l", "r"):
        (tmp_path / k).mkdir()
    left, right = (
        cv2.resize(im, (370, 248), interpolation=cv2.INTER_AREA) for im in (s.left, s.right)
    )
    for i in range(40):
        shift = i % 5  # pairs that differ, so a mix-up shows
        io.write_image(tmp_path / "l" / f"{i:03d}.png", np.roll(left, shift, axis=0))
        io.write_image(tmp_path / "r" / f"{i:03d}.png", np.roll(right, shift, axis=0))
    argv = ["stereo", "--rig", str(tmp_path / "rig.yaml"), "--left", str(tmp_path / "l"),
            "--right", str(tmp_path / "r"), "--rectified", "--preset", "fast"]  # fmt: skip
    for name, extra in (("ref", []), ("dask", ["--scheduler", dask_cluster.address])):
        outs = ["--out-depth", str(tmp_path / name), "--out-disparity", str(tmp_path / f"{name}_d")]
        assert cli.main([*argv, *outs, *extra]) == 0
    _same_as_reference(_outputs(tmp_path / "dask"), _outputs(tmp_path / "ref"), 40)
    assert _files(tmp_path / "dask_d") == _files(tmp_path / "ref_d")


def _recording(d: Path, n: int):
    """A recording of ``n`` frames at 10 fps whose depth differs from frame to frame, mono
    images named by their time (3 ms off each recorded frame), and the fit arguments."""
    from rigkit.io.realsense_record import write_bag

    rig, mono, color, depth = _scene()
    rig.save(d / "rig.yaml")
    frames = [{"color": color, "depth": depth * (1 + 0.002 * i), "timestamp": 1000.0 + 100 * i}
              for i in range(n)]  # fmt: skip
    frames[7]["depth"] = np.full_like(depth, np.nan)  # no valid depth: skipped, no row
    bag = write_bag(d / "r.db3", frames, rig["realsense"], rig["realsense"], fps=10, pace_s=0.01)
    (d / "m").mkdir()
    for i in range(n):
        io.write_image(d / "m" / f"{1000 + 100 * i + 3}.png", mono)
    return ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image", str(d / "m"),
            "--bag", str(bag)]  # fmt: skip


def test_a_recording_split_by_time_range_writes_what_one_machine_writes(dask_cluster, tmp_path):
    """--bag on a cluster: the client pairs once, each task of 5 frames opens the recording
    and seeks to its range; the outputs (the record with its pairing skews included) are a
    plain run's, byte for byte, through a tcp scheduler and through local:2. The frame whose
    depth holds nothing is skipped as the plain run skips it (no output, no row)."""
    argv = _recording(tmp_path, 40)
    assert cli.main([*argv, "--out", str(tmp_path / "ref")]) == 0
    ref = _outputs(tmp_path / "ref")
    assert len([k for k in ref["files"] if k.endswith(".png")]) == 39 and ref["n_rows"] == 39
    for name, sched in (("tcp", dask_cluster.address), ("local", "local:2")):
        out = ["--out", str(tmp_path / name), "--scheduler", sched, "--chunk-frames", "5"]
        assert cli.main([*argv, *out]) == 0
        _same_as_reference(_outputs(tmp_path / name), ref, 39)


def test_scheduler_flags_refuse_in_one_sentence(tmp_path, capsys, monkeypatch):
    argv = _frames(tmp_path, 2)
    assert cli.main([*argv, "--out", str(tmp_path / "o"), "--chunk-frames", "4"]) == 2
    assert "--chunk-frames needs --scheduler" in capsys.readouterr().err
    assert cli.main([*argv, "--out", str(tmp_path / "o"), "--scheduler", "tcp:/x"]) == 2
    assert "neither tcp://HOST:PORT" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "distributed", None)
    assert cli.main([*argv, "--out", str(tmp_path / "o"), "--scheduler", "local:1"]) == 2
    err = capsys.readouterr().err
    assert "install it with: pip install 'rigkit[cluster]'" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def _environment():
    import os

    import dask

    keys = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    profile = dask.config.get("distributed.worker.profile.enabled")
    return {k: os.environ.get(k) for k in keys}, profile


def test_a_local_clusters_workers_keep_the_plain_environment(monkeypatch):
    # Dask's nanny default MALLOC_TRIM_THRESHOLD_=65536 made feature fits 35-40 % slower
    # than in a plain process, and its thread caps (OMP_NUM_THREADS=1, ...) are not a plain
    # run's either (docs/scale.md): a local cluster's workers get this process's
    # environment, and no sampling profiler
    for k in (
        "MALLOC_TRIM_THRESHOLD_",
        "OMP_NUM_THREADS",
        "OPENBLAS_NUM_THREADS",
        "MKL_NUM_THREADS",
    ):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.delenv("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED", raising=False)
    with cluster.connect("local:1", say=lambda s: None) as client:
        seen = client.run(_environment)
    env, profile = _environment()
    assert list(seen.values()) == [(env, False)] and set(env.values()) == {None}
