"""Compact columns of file stems and indices, for listings of hundreds of thousands of files.

Issue 16 (docs/scale.md, "The client's memory"): the client of a 100,000-frame batch must not
grow with the frame count. Recordings and image folders are nearly always numbered
(``000123``, ``frame_000123``, ``cam0_000123_left``, a timestamp ``1700000000.123456``), so a
listing keeps its stems as one :class:`Template` (the text around the last number) plus an
integer per file, and an integer column that is an arithmetic run (the frames' indices when
every input has every frame, a folder index that is the same for every file) as
:class:`Arith`: three integers however many files. Names that fit no template are kept as
bytes (``others``), and a listing whose names are mostly such is kept as a numpy ``S`` array,
as before.

Every column gives the same stems, in the same order, as a numpy array of the names would:
only the storage differs (tests/io/test_pairing.py compares them with a plain reference).
"""

from __future__ import annotations

import re

import numpy as np

# the last run of digits of a stem, with an optional fraction (a timestamp "1700000000.123456");
# nothing after it may hold a digit, so "cam0_000123" is "cam0_" + 000123
_FIELD = re.compile(rb"^(.*?)(\d+)(?:\.(\d+))?(\D*)$", re.S)
_MAX_DIGITS = 19  # an int64 holds up to 2**63 - 1 (19 digits): nanosecond timestamps


class Arith:
    """The integers ``start + step * k`` for ``k < n`` (``step`` may be 0): an integer column
    that costs three integers. Indexing gives Python ints; numpy sees an ``arange``."""

    __slots__ = ("start", "step", "n")

    def __init__(self, start: int, step: int, n: int):
        self.start, self.step, self.n = int(start), int(step), int(n)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):
        if isinstance(i, slice):
            k = range(self.n)[i]
            return Arith(self.start + self.step * k.start, self.step * k.step, len(k))
        if isinstance(i, np.ndarray):
            return self.start + self.step * i.astype(np.int64)
        i = int(i)
        if i < 0:
            i += self.n
        if not 0 <= i < self.n:
            raise IndexError(i)
        return self.start + self.step * i

    def __array__(self, dtype=None, copy=None):
        a = self.start + self.step * np.arange(self.n, dtype=np.int64)
        return a if dtype is None else a.astype(dtype)

    def __iter__(self):
        return (self.start + self.step * k for k in range(self.n))

    def __eq__(self, other) -> bool:
        return np.array_equal(np.asarray(self), np.asarray(other))

    def __repr__(self) -> str:
        return f"Arith({self.start}, {self.step}, {self.n})"

    def index(self, value: int) -> int:
        """k with ``self[k] == value``, or -1."""
        if not self.n:
            return -1
        if self.step == 0:
            return 0 if value == self.start else -1
        k, r = divmod(value - self.start, self.step)
        return k if r == 0 and 0 <= k < self.n else -1


def bounds(a) -> tuple[int, int]:
    """(min, max) of a non-empty integer column, without building an ``Arith``'s array."""
    if isinstance(a, Arith):
        ends = (a.start, a.start + a.step * (a.n - 1))
        return min(ends), max(ends)
    return int(a.min()), int(a.max())


def ints(a) -> np.ndarray | Arith:
    """A 1-D integer column as an :class:`Arith` when it is an arithmetic run, else as a numpy
    array in the smallest of int32 / int64 that holds it."""
    if isinstance(a, Arith):
        return a
    a = np.asarray(a, dtype=np.int64)
    n = len(a)
    if n == 0:
        return Arith(0, 0, 0)
    step = int(a[1] - a[0]) if n > 1 else 0
    if n < 3 or (np.diff(a) == step).all():
        return Arith(int(a[0]), step, n)
    if a.min() >= -(2**31) and a.max() < 2**31:
        return a.astype(np.int32)
    return a


class Template:
    """Stems ``prefix + number + suffix``: the number zero-padded to ``width`` digits (1: as
    written) and, with ``frac`` > 0, a fraction of exactly ``frac`` digits (a timestamp
    ``1700000000.123456`` is the integer 1700000000123456). A stem fits when formatting its
    number gives it back byte for byte (``parse``), so no two stems share a number."""

    __slots__ = ("prefix", "width", "frac", "suffix")

    def __init__(self, prefix: bytes, width: int, frac: int, suffix: bytes):
        self.prefix, self.width, self.frac, self.suffix = prefix, width, frac, suffix

    @classmethod
    def of(cls, stem: bytes) -> Template | None:
        """The template of one stem (its last number), or None when it holds no digit."""
        m = _FIELD.match(stem)
        if m is None:
            return None
        digits, frac = m[2], m[3] or b""
        width = len(digits) if digits[:1] == b"0" else 1
        return cls(m[1], width, len(frac), m[4])

    def __eq__(self, other) -> bool:
        return isinstance(other, Template) and all(
            getattr(self, k) == getattr(other, k) for k in self.__slots__
        )

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, k) for k in self.__slots__))

    def parse(self, stem: bytes) -> int | None:
        """The number of a stem that fits this template, else None."""
        p, s = self.prefix, self.suffix
        if not (stem.startswith(p) and stem.endswith(s)) or len(stem) < len(p) + len(s) + 1:
            return None
        body = stem[len(p) : len(stem) - len(s)]
        if self.frac:
            whole, dot, part = body.rpartition(b".")
            if not dot or len(part) != self.frac or not part.isdigit():
                return None
        else:
            whole, part = body, b""
        if not whole.isdigit() or len(whole) + len(part) > _MAX_DIGITS:
            return None
        n = int(whole + part)
        return n if n < 2**63 and self.format(n) == stem else None

    def format(self, n: int) -> bytes:
        """The stem of number ``n``."""
        if self.frac:
            whole, part = divmod(int(n), 10**self.frac)
            body = b"%0*d.%0*d" % (self.width, whole, self.frac, part)
        else:
            body = b"%0*d" % (self.width, int(n))
        return self.prefix + body + self.suffix

    def same_length(self, lo: int, hi: int) -> bool:
        """Whether every stem of a number in [lo, hi] has one length, so that their byte
        order is their numeric order (the pairing's order, and the frames')."""
        return len(self.format(lo)) == len(self.format(hi))


class Numbered:
    """A column of stems (bytes): ``template.format(nums[k])``, except at the sorted positions
    ``other_pos``, which hold ``other`` (names that fit no template, kept whole)."""

    def __init__(self, template: Template, nums, other_pos=None, other=None):
        self.template, self.nums = template, ints(nums)
        self.other_pos = np.zeros(0, np.int64) if other_pos is None else np.asarray(other_pos)
        self.other = np.zeros(0, "S1") if other is None else np.asarray(other)

    def __len__(self) -> int:
        return len(self.nums) + len(self.other_pos)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return np.array([self[k] for k in range(*i.indices(len(self)))], "S")
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        if len(self.other_pos):
            k = int(np.searchsorted(self.other_pos, i))
            if k < len(self.other_pos) and self.other_pos[k] == i:
                return bytes(self.other[k])
            i -= k
        return self.template.format(self.nums[i])

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def array(self) -> np.ndarray:
        """Every stem as a numpy ``S`` array (for a sort: free it after)."""
        return np.array(list(self), "S") if len(self) else np.zeros(0, "S1")

    def sorted_keys(self) -> bool:
        """Whether the numbers alone order the stems as their bytes do (no other names, every
        stem of one length): then the pairing runs on the integers."""
        if len(self.other_pos) or not len(self.nums):
            return False
        return self.template.same_length(*bounds(self.nums))

    def index(self, stem: bytes) -> int:
        """A position holding ``stem`` when the numbers ascend (a frame list's stems), or -1."""
        n = self.template.parse(stem)
        if n is not None and not len(self.other_pos):
            if isinstance(self.nums, Arith):
                return self.nums.index(n)
            k = int(np.searchsorted(self.nums, n))
            return k if k < len(self.nums) and self.nums[k] == n else -1
        for k in range(len(self)):  # a mixed column: only in messages and small listings
            if self[k] == stem:
                return k
        return -1


class StemColumn:
    """Builds a listing's stems one at a time, in the order given, into the most compact
    column that holds them exactly: a :class:`Numbered` (with the few names that fit no
    template kept whole), or a numpy ``S`` array when most names fit none."""

    MOSTLY = 4  # more than one name in 4 fitting no template: keep the names

    def __init__(self):
        from array import array

        self.template: Template | None = None
        self.nums, self.other_pos = array("q"), array("q")
        self.other: list[bytes] = []
        self.n = 0

    def add(self, stem: bytes) -> None:
        if self.template is None:
            self.template = Template.of(stem)
        n = None if self.template is None else self.template.parse(stem)
        if n is None:
            self.other_pos.append(self.n)
            self.other.append(stem)
        else:
            self.nums.append(n)
        self.n += 1

    def column(self, order: np.ndarray | None = None):
        """The column, its entries taken in ``order`` (indices into the order they were
        added), or as added."""
        nums = np.frombuffer(self.nums, np.int64) if len(self.nums) else np.zeros(0, np.int64)
        if self.template is None or self.MOSTLY * len(self.other) > self.n:
            names = self.names()
            return names if order is None else names[order]
        if order is None:
            return Numbered(self.template, nums, np.array(self.other_pos, np.int64),
                            np.array(self.other, "S") if self.other else None)  # fmt: skip
        if not self.other:  # the common case: a numbered folder, reordered
            return Numbered(self.template, nums[order])
        # the entries in their new order: which are others, and the numbers' new order
        is_other = np.zeros(self.n, bool)
        is_other[np.frombuffer(self.other_pos, np.int64)] = True
        slot = np.cumsum(~is_other) - 1  # an added entry's index into nums
        oslot = np.cumsum(is_other) - 1  # ... into others
        mask = is_other[order]
        new_nums = nums[slot[order[~mask]]]
        pos = np.flatnonzero(mask)
        other = [self.other[k] for k in oslot[order[mask]]]
        return Numbered(self.template, new_nums, pos, np.array(other, "S") if other else None)

    def names(self) -> np.ndarray:
        """Every stem, as added, as a numpy ``S`` array."""
        if not self.n:
            return np.zeros(0, "S1")
        out, o, k = [], 0, 0
        other_pos = self.other_pos
        for i in range(self.n):
            if o < len(other_pos) and other_pos[o] == i:
                out.append(self.other[o])
                o += 1
            else:
                out.append(self.template.format(self.nums[k]))
                k += 1
        return np.array(out, "S")

    def ascending(self) -> bool:
        """Whether the numbers alone give the byte order of the names (no others, one length)."""
        if self.other or not self.nums:
            return False
        a = np.frombuffer(self.nums, np.int64)
        return self.template.same_length(int(a.min()), int(a.max()))

    def sorted_column(self) -> Numbered:
        """The column in the numbers' order, sorted in place (no copy, no permutation: the
        numbers of a folder whose names all fit, with one extension, are unique)."""
        nums = np.frombuffer(self.nums, np.int64)
        nums.sort()
        n = len(nums)
        if n > 1 and nums[-1] - nums[0] == n - 1:  # unique and sorted: a run of consecutive
            return Numbered(self.template, Arith(int(nums[0]), 1, n))
        return Numbered(self.template, nums.copy())


def stems_array(column) -> np.ndarray:
    """Any stem column as a numpy ``S`` array (a copy for a :class:`Numbered`)."""
    return column.array() if isinstance(column, Numbered) else column
