"""rigkit.options: every option of every method is declared once and checked when the object is
built. Through ``rigkit.cli.main``, every ``--set`` key of every fit method and every stereo
option refuses a wrong type, an unknown choice and an out-of-range value with exit 2 and one
sentence naming the option, before any frame is read."""

from __future__ import annotations

import numpy as np
import pytest

import rigkit.io
from rigkit import io
from rigkit.cli import main
from rigkit.errors import InputError
from rigkit.fit import FITTERS
from rigkit.options import Option, check, resolve
from rigkit.stereo.options import OPTIONS as STEREO_OPTIONS
from rigkit.synthetic import example_rig


def _fmt(v) -> str:
    """A value as ``--set`` writes it (a YAML scalar)."""
    return v if isinstance(v, str) else repr(v)


def bad_values(opt: Option) -> dict[str, object]:
    """For one declaration: a value of the wrong type, one outside its choices and one outside
    its range, where the declaration has choices or a range (or another rule)."""
    wrong = {bool: "maybe", int: "abc", float: "abc", str: 5, dict: "abc"}[opt.kind]
    out: dict[str, object] = {"type": wrong}
    if opt.choices is not None:
        out["choice"] = "zzz"
        return out
    if opt.low is not None:
        out["range"] = opt.low if opt.low_open else opt.low - 1
    elif opt.high is not None:
        out["range"] = opt.high + 1
    elif opt.rule is not None:
        out["range"] = next(v for v in (2, 4, 7, 15, 17, 1, -1) if not opt.valid(v))
    if "range" in out and opt.kind is int:
        out["range"] = int(out["range"])
    return out


def _cases():
    targets = [(f"fit:{name}", cls.options) for name, cls in sorted(FITTERS.items())]
    targets.append(("stereo", STEREO_OPTIONS))
    for target, options in targets:
        assert options, f"{target} declares no options"
        for key, opt in options.items():
            for kind, value in bad_values(opt).items():
                yield pytest.param(target, key, kind, value, id=f"{target}-{key}-{kind}")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    rig = example_rig(mono_size=(64, 48), rs_size=(32, 24))
    rig.save(d / "rig.yaml")
    rng = np.random.default_rng(0)
    io.write_image(d / "mono.png", rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    io.write_image(d / "color.png", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8))
    io.write_depth(d / "depth.png", np.full((24, 32), 2.0, np.float32))
    return d


def _argv(target: str, d, out) -> list[str]:
    if target == "stereo":
        return ["stereo", "--rig", str(d / "rig.yaml"), "--left", str(d / "mono.png"),
                "--right", str(d / "color.png"), "--left-camera", "mono",
                "--right-camera", "realsense", "--out-depth", str(out)]  # fmt: skip
    return ["fit", "--method", target.split(":")[1], "--rig", str(d / "rig.yaml"),
            "--image", str(d / "mono.png"), "--color", str(d / "color.png"),
            "--depth", str(d / "depth.png"), "--out", str(out)]  # fmt: skip


@pytest.mark.parametrize(("target", "key", "kind", "value"), list(_cases()))
def test_every_option_refuses_bad_values_with_one_sentence(
    inputs, tmp_path, capsys, monkeypatch, target, key, kind, value
):
    def no_work(*a, **k):
        raise AssertionError("a frame was read before the options were checked")

    monkeypatch.setattr(rigkit.io, "read_image", no_work)
    out = tmp_path / "out.png"
    rc = main([*_argv(target, inputs, out), "--set", f"{key}={_fmt(value)}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"option {key} must be" in err, err
    assert not out.exists()


# the cases issue 13 names, each with what the message must say it accepts
ISSUE_CASES = [
    ("feature", "upsample=magic", "one of nearest, edge"),
    ("feature", "transfer=xyz", "one of none, projective"),
    ("feature", "hole_fill=zzz", "one of superpixel, nearest, background"),
    ("feature", "superpixels=-5", "an integer >= 1"),
    ("feature", "detector=banana", "one of sift, orb, orb_dense, akaze, sift_default"),
    ("feature", "n_features=abc", "an integer >= 0"),
    ("reproject", "fill_sigma=0", "a number > 0"),
    ("reproject", "fill_reach=-3", "an integer >= 1"),
]


@pytest.mark.parametrize(("method", "setting", "accepts"), ISSUE_CASES)
def test_the_issues_cases_are_refused(inputs, tmp_path, capsys, method, setting, accepts):
    rc = main([*_argv(f"fit:{method}", inputs, tmp_path / "o.png"), "--set", setting])
    err = capsys.readouterr().err
    key, value = setting.split("=")
    assert rc == 2
    assert err.strip() == (
        f"rigkit fit: error: method {method!r} option {key} must be {accepts}, got "
        f"{value if value.lstrip('-').isdigit() else repr(value)}"
    )


def test_good_values_pass_and_python_gets_the_same_check():
    for name, cls in FITTERS.items():
        fitter = cls()  # every default is valid
        check(cls.options, {k: v for k, v in fitter.conf.items() if k != "preset"}, name)
        for preset, values in cls.presets.items():
            check(cls.options, values, f"{name} {preset}")
    with pytest.raises(InputError, match="option superpixels must be an integer >= 1, got 0"):
        FITTERS["feature"](superpixels=0)
    with pytest.raises(InputError, match="option max_jump must be a number > 0"):
        FITTERS["reproject"](max_jump=-1)
    assert FITTERS["reproject"](max_jump=1, fill_sigma=np.float32(3)).conf["max_jump"] == 1


def test_option_words_and_rules():
    assert Option(1, "h", int, low=1).accepts() == "an integer >= 1"
    assert Option(0.5, "h", low=0, high=1, low_open=True).accepts() == "a number in (0, 1]"
    assert Option(None, "h", low=0, low_open=True, none=True).accepts() == "none or a number > 0"
    odd = Option(3, "h", int, low=1, rule=lambda v: v % 2, rule_text="an odd integer")
    assert odd.accepts() == "an odd integer >= 1"
    assert odd.valid(5) and not odd.valid(4) and not odd.valid(5.0) and not odd.valid(True)
    flag = Option(False, "h", bool)
    assert flag.valid(np.bool_(True)) and not flag.valid(1) and not flag.valid("true")
    assert not Option(1.0, "h").valid(float("nan"))
    opts = {"a": Option(1, "h", int, low=0), "b": Option("x", "h", str, ("x", "y"))}
    assert resolve(opts, {"p": {"b": "y"}}, "p", {"a": 3}, "t") == {"a": 3, "b": "y"}
    with pytest.raises(InputError, match="unknown preset 'q' for t; known: p"):
        resolve(opts, {"p": {}}, "q", {}, "t")
    with pytest.raises(InputError, match="unknown option"):
        resolve(opts, {}, None, {"c": 1}, "t")
