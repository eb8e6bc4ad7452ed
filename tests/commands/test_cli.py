"""The command line: fast help, version, one-sentence errors with non-zero exits, libusb."""

import subprocess
import sys

import numpy as np
import pytest

from rigkit.cli import main


def run(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "rigkit", *args], capture_output=True, text=True, timeout=120, **kw
    )


def reproject_args(tmp_path, image="x.png", depth="y.png") -> list[str]:
    """`rigkit fit --method reproject` arguments with the rig and output in tmp_path."""
    rig, out = str(tmp_path / "rig.yaml"), str(tmp_path / "o.png")
    return ["fit", "--method", "reproject", "--rig", rig, "--image", image, "--depth", depth,
            "--out", out]  # fmt: skip


def test_help_lists_every_command_and_imports_no_heavy_module():
    code = (
        "import sys, rigkit.cli as c; c.build_parser();"
        "print(any(m in sys.modules for m in ('open3d', 'pyrealsense2')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "False"
    r = run("--help")
    assert r.returncode == 0
    for cmd in ("calibrate", "fit", "stereo", "eval", "board", "demo"):
        assert cmd in r.stdout


def test_version():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("rigkit 0.")


def test_the_version_is_written_once():
    """pyproject.toml reads the version from rigkit.__version__ instead of repeating it."""
    import tomllib
    from pathlib import Path

    import rigkit

    meta = tomllib.loads((Path(rigkit.__file__).parents[1] / "pyproject.toml").read_text())
    assert "version" not in meta["project"] and "version" in meta["project"]["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "rigkit.__version__"}
    assert run("--version").stdout.strip() == f"rigkit {rigkit.__version__}"


def test_missing_input_file_is_one_sentence_without_traceback(tmp_path):
    r = run(*reproject_args(tmp_path))
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "does not exist" in r.stderr


def test_empty_rig_file_is_refused_clearly(tmp_path, capsys):
    (tmp_path / "rig.yaml").write_text("")
    code = main(reproject_args(tmp_path))
    assert code == 2
    assert "empty" in capsys.readouterr().err
    assert not (tmp_path / "o.png").exists()


def test_debug_flag_shows_the_traceback(tmp_path):
    r = run(
        "fit",
        "--debug",
        "--method",
        "feature",
        "--image",
        str(tmp_path / "none.png"),
        "--depth",
        "d.png",
        "--out",
        "o.png",
    )
    assert r.returncode != 0 and "Traceback" in r.stderr


def test_unknown_option_for_a_method_names_it(tmp_path, capsys):
    import cv2

    cv2.imwrite(str(tmp_path / "m.png"), np.zeros((8, 8, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "d.png"), np.ones((8, 8), np.uint16))
    code = main(
        [
            "fit",
            "--method",
            "feature",
            "--set",
            "bogus=3",
            "--image",
            str(tmp_path / "m.png"),
            "--depth",
            str(tmp_path / "d.png"),
            "--out",
            str(tmp_path / "o.png"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and ("bogus" in err or "not yet available" in err)


@pytest.mark.parametrize("module", ["pyrealsense2", "open3d"])
def test_heavy_dependencies_import_without_a_system_libusb(module):
    # rigkit._deps preloads the libusb-package copy when the system has no libusb-1.0.so.0
    code = f"import rigkit._deps as d; d.ensure_libusb(); import {module}; print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "ok", out.stderr[-500:]


def test_all_zero_depth_is_refused_and_writes_nothing(tmp_path, capsys):
    import cv2

    from rigkit.synthetic import example_rig

    rig = example_rig(mono_size=(64, 48), rs_size=(32, 24))
    rig.save(tmp_path / "rig.yaml")
    cv2.imwrite(str(tmp_path / "m.png"), np.zeros((48, 64, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "d.png"), np.zeros((24, 32), np.uint16))
    out = tmp_path / "o.png"
    assert main(reproject_args(tmp_path, str(tmp_path / "m.png"), str(tmp_path / "d.png"))) == 2
    assert "holds no valid depth" in capsys.readouterr().err
    assert not out.exists()


def test_commands_hold_no_loop_over_frames():
    """The CLI is argument parsing plus one stage call (rigkit.pipeline): no ``for`` statement
    of a command walks frames, pairs, a recording or a progress bar (loops over the given
    arguments are fine)."""
    import ast
    from pathlib import Path

    import rigkit.commands as pkg

    framey = {"frames", "frame", "pairs", "monos", "progress", "rec", "recording", "files"}
    found = []
    for path in sorted(Path(pkg.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.For, ast.While)):
                head = node.iter if isinstance(node, ast.For) else node.test
                names = {n.id for n in ast.walk(head) if isinstance(n, ast.Name)}
                names |= {n.attr for n in ast.walk(head) if isinstance(n, ast.Attribute)}
                if names & framey:
                    found.append(f"{path.name}:{node.lineno}: {ast.unparse(head)}")
    assert not found, found
    # the guard sees a frame loop where one is: the stage it moved to has them
    from rigkit.pipeline import fit as stage

    loops = [
        n for n in ast.walk(ast.parse(Path(stage.__file__).read_text())) if isinstance(n, ast.For)
    ]
    assert any("frames" in ast.unparse(n.iter) for n in loops)
