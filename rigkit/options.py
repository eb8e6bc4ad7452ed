"""One configuration system for every method: each option declared once, checked when built.

An :class:`Option` states an option's default, its type, its allowed values (``choices``) or
range (``low``/``high``), whether ``None`` is allowed, and a one-line help. A method keeps a
``dict`` of them (``rigkit.fit.feature_options.OPTIONS``, ``rigkit.fit.reproject.OPTIONS``,
``rigkit.stereo.options.OPTIONS``); :func:`resolve` merges a preset and the user's values over
the defaults and :func:`check` refuses a bad value with one sentence that names the option and
what it accepts, before any work starts. The CLI's ``--list-options`` prints the same
declarations (:func:`describe`).

This module imports only the standard library: the CLI reads the declarations for ``--help``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .errors import InputError

_KINDS = {
    bool: "true or false",
    int: "an integer",
    float: "a number",
    str: "text",
    dict: "a mapping",
}


@dataclass(frozen=True)
class Option:
    """One option of a method.

    default: the value without a preset. kind: bool, int, float (ints are accepted), str or
    dict. choices: the allowed values (a str option with choices). low/high: the range
    (inclusive; ``low_open`` makes ``low`` exclusive). none: ``None`` is allowed too (it means
    "off" or "from elsewhere", as ``help`` says). rule/rule_text: one more condition and the
    words for what it leaves ("an odd integer", "a multiple of 16").
    """

    default: Any
    help: str
    kind: type = float
    choices: tuple | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    none: bool = False
    rule: Callable[[Any], bool] | None = None
    rule_text: str = ""

    def accepts(self) -> str:
        """What the option takes, as words: "an integer >= 1", "one of nearest, edge"."""
        if self.choices is not None:
            text = "one of " + ", ".join(str(c) for c in self.choices)
        else:
            text = self.rule_text or _KINDS[self.kind]
            lo = None if self.low is None else f"{'>' if self.low_open else '>='} {self.low:g}"
            hi = None if self.high is None else f"<= {self.high:g}"
            if lo and hi and not self.low_open:
                text += f" in [{self.low:g}, {self.high:g}]"
            elif lo and hi:
                text += f" in ({self.low:g}, {self.high:g}]"
            elif lo or hi:
                text += f" {lo or hi}"
        return f"none or {text}" if self.none else text

    def valid(self, value: Any) -> bool:
        """Whether ``value`` is of the option's type, among its choices and inside its range."""
        if value is None:
            return self.none
        if self.choices is not None:
            return isinstance(value, self.kind) and value in self.choices
        if self.kind is bool:
            return (
                isinstance(value, bool) or getattr(getattr(value, "dtype", None), "kind", "") == "b"
            )
        if self.kind is int:
            ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        elif self.kind is float:
            ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
            ok = ok and not math.isnan(value)
        else:
            ok = isinstance(value, self.kind)
        if not ok:
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and value > self.high:
            return False
        return self.rule is None or bool(self.rule(value))


def choice(default, choices, help: str, none: bool = False) -> Option:
    """A text option with a fixed set of values."""
    return Option(default, help, str, tuple(choices), none=none)


def defaults(options: Mapping[str, Option]) -> dict:
    """The default value of every option: ``{name: option.default}``."""
    return {name: opt.default for name, opt in options.items()}


def check(options: Mapping[str, Option], conf: Mapping[str, Any], owner: str) -> None:
    """Raise InputError, in one sentence, for the first key of ``conf`` that ``options`` does
    not declare or whose value it does not accept. owner: who owns them ("method 'feature'",
    "stereo"), for the message."""
    unknown = sorted(set(conf) - set(options))
    if unknown:
        raise InputError(
            f"unknown option(s) {', '.join(unknown)} for {owner}; known: {', '.join(options)}"
        )
    for name, value in conf.items():
        opt = options[name]
        if not opt.valid(value):
            raise InputError(f"{owner} option {name} must be {opt.accepts()}, got {value!r}")


def resolve(
    options: Mapping[str, Option],
    presets: Mapping[str, Mapping],
    preset: str | None,
    values: Mapping[str, Any] | None,
    owner: str,
) -> dict:
    """The defaults, then preset ``preset`` (None: none), then ``values``, checked.

    Returns the merged conf (a new dict; ``"preset"`` is not added). Raises InputError for an
    unknown preset, an unknown key or a value the declaration refuses.
    """
    conf = defaults(options)
    if preset is not None:
        if preset not in presets:
            known = ", ".join(presets) or "none"
            raise InputError(f"unknown preset {preset!r} for {owner}; known: {known}")
        conf.update(presets[preset])
    values = dict(values or {})
    check(options, values, owner)
    conf.update(values)
    return conf


def describe(
    title: str,
    options: Mapping[str, Option],
    presets: Mapping[str, Mapping],
    default_preset: str | None = None,
) -> str:
    """The options as a table for ``--list-options``: key, default, the value under each
    preset (a * marks keys the presets differ in), what it accepts, and its help."""

    def show(v):
        return "-" if v is None else str(v)

    names = list(presets)
    base = defaults(options)
    if default_preset is not None:
        base = {**base, **presets[default_preset]}
    head = f"{title}  (--set KEY=VALUE"
    head += f"; --preset {' | '.join(names)}, default {default_preset}" if names else ""
    head += ")"
    cols = ["key", "default", *names, "accepts", "help"]
    rows = []
    for k, opt in options.items():
        vals = [show(base[k])] + [show({**base, **presets[n]}[k]) for n in names]
        mark = "*" if len(set(vals[1:])) > 1 else ""
        rows.append([k + mark, *vals, opt.accepts(), opt.help])
    widths = [max(len(r[i]) for r in [cols, *rows]) for i in range(len(cols) - 1)]

    def line(r):
        return (
            "  " + "  ".join(c.ljust(w) for c, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1]
        )

    lines = [head, line(cols), *(line(r) for r in rows)]
    if names:
        lines.append("  (* the presets differ here)")
    return "\n".join(lines)
