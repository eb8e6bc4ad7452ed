"""--help states every default, says what a method ignores, and --list-options lists the keys."""

import argparse

import pytest

from rigkit.cli import build_parser, main
from rigkit.fit import FITTERS
from rigkit.stereo import DEFAULT_CONF


def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_option_with_a_default_states_it_in_help():
    for name, p in _subparsers().items():
        fmt = p._get_formatter()
        for a in p._actions:
            d = a.default
            if not a.option_strings or d is None or d is False or d == [] or a.nargs == 0:
                continue
            if d is argparse.SUPPRESS:
                continue
            text = fmt._expand_help(a) if a.help else ""
            assert "default" in text.lower(), f"rigkit {name} {a.option_strings[0]}: {text!r}"
    capture = _subparsers()["capture"].format_help()
    assert "pairs to record (default 30)" in " ".join(capture.split())


def test_fit_help_says_which_options_a_method_ignores():
    text = " ".join(_subparsers()["fit"].format_help().split())
    assert "feature ignores it" in text  # --fill and --rig
    assert "reproject ignores it" in text  # --color
    assert "(default: robust)" in text and "(default: mono)" in text


def test_list_options_prints_every_key_of_each_method(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fit", "--list-options"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name, cls in FITTERS.items():
        assert f"fit --method {name}" in out
        for key in cls.default_conf:
            if key != "preset":
                assert key in out, key
    assert "paper" in out and "robust" in out
    with pytest.raises(SystemExit) as e:
        main(["fit", "--list-options", "reproject"])
    out = capsys.readouterr().out
    assert "max_jump" in out and "superpixels" not in out
    with pytest.raises(SystemExit) as e:
        main(["fit", "--list-options", "nope"])
    assert e.value.code == 2 and "unknown method 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["stereo", "--list-options"])
    out = capsys.readouterr().out
    assert all(k in out for k in DEFAULT_CONF) and "quality" in out


def test_list_options_after_method_shows_that_methods_declarations(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fit", "--method", "feature", "--list-options"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "fit --method feature" in out and "fit --method reproject" not in out
    for key, opt in FITTERS["feature"].options.items():
        line = next(ln for ln in out.splitlines() if ln.split()[:1] in ([key], [key + "*"]))
        assert opt.accepts() in line and opt.help in line, key
    with pytest.raises(SystemExit):
        main(["stereo", "--list-options"])
    out = capsys.readouterr().out
    assert "one of sgbm_3way, sgbm, hh, hh4" in out and "a multiple of 16" in out


def test_every_cli_choice_comes_from_its_registry():
    """No command keeps a copy of a registry's names: every argparse choice list is a Registry,
    and it holds exactly the names of the registry it names."""
    from rigkit.calib.solve import MODELS
    from rigkit.commands._common import Registry
    from rigkit.io.realsense import ALIGN_MODES
    from rigkit.pipeline.batch import ON_ERROR
    from rigkit.stereo import PRESETS

    expected = {
        "rigkit.fit.FITTERS": sorted(FITTERS),
        "rigkit.fit.FITTERS[*].presets": sorted({p for c in FITTERS.values() for p in c.presets}),
        "rigkit.stereo.PRESETS": list(PRESETS),
        "rigkit.calib.solve.MODELS": list(MODELS),
        "rigkit.io.realsense.ALIGN_MODES": list(ALIGN_MODES),
        "rigkit.pipeline.batch.ON_ERROR": list(ON_ERROR),
    }
    seen = set()
    for name, p in _subparsers().items():
        for action in p._actions:
            if action.choices is None or isinstance(action, argparse._SubParsersAction):
                continue
            where = f"rigkit {name} {action.option_strings}"
            assert isinstance(action.choices, Registry), f"{where}: a static copy of choices"
            assert list(action.choices) == expected[action.choices.source], where
            seen.add(action.choices.source)
    assert seen == set(expected)  # each registry reaches the CLI
    # the prose of --help describes every registered method and stereo preset, none missing
    from rigkit.commands import fit, stereo

    assert all(f"\n  {m} " in fit.DESCRIPTION for m in FITTERS)
    assert all(f"{p} (" in stereo.DESCRIPTION for p in PRESETS)
    # and each name is accepted where it is offered
    for method in FITTERS:
        args = build_parser().parse_args(["fit", "--method", method, "--image", "i", "--out", "o"])
        assert args.method == method
