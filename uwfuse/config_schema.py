"""The valid range of every config number: one declarative interval per key.

Each config dataclass may declare ``RANGES: ClassVar = {"key": "[0, 1)", ...}``: one interval
(written as in mathematics, ``inf`` allowed as a bound) for a number or for every element of
an array, or a tuple of intervals, one per element. Every number must also be finite.
:func:`check_numbers` is applied to each key where the TOML is parsed
(:func:`uwfuse.config.from_mapping`); :func:`check_tree` checks a built config (after
command-line overrides).
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

from uwfuse.errors import ConfigError

_INTERVAL = re.compile(r"^\s*([\[(])\s*([^,\s]+)\s*,\s*([^\])\s]+)\s*([\])])\s*$")


@dataclasses.dataclass(frozen=True)
class Interval:
    """A closed, open or half-open interval of the real line, written as in mathematics."""

    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    text: str

    @classmethod
    def parse(cls, text: str) -> Interval:
        """``"[0, 1)"``, ``"(0, inf)"``, ``"[-90, 90]"`` → Interval (bounds as Python floats)."""
        m = _INTERVAL.match(text)
        if m is None:
            raise ValueError(f"not an interval: {text!r}")
        return cls(float(m[2]), float(m[3]), m[1] == "(", m[4] == ")", text.strip())

    def __contains__(self, v: float) -> bool:
        lo_ok = v > self.lo if self.lo_open else v >= self.lo
        hi_ok = v < self.hi if self.hi_open else v <= self.hi
        return lo_ok and hi_ok


def ranges(cls: type) -> dict[str, tuple[Interval, ...]]:
    """The ``RANGES`` of config class ``cls``, parsed: key → one interval (for every element)
    or one per element."""
    out = {}
    for key, spec in getattr(cls, "RANGES", {}).items():
        specs = (spec,) if isinstance(spec, str) else tuple(spec)
        out[key] = tuple(Interval.parse(t) for t in specs)
    return out


def check_numbers(name: str, value: Any, spec: tuple[Interval, ...] | None) -> None:
    """ConfigError unless every number in ``value`` (a number, an array, an array of arrays)
    is finite and in its interval of ``spec``; other values (strings, tables) pass."""
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            sub = spec if spec is None or len(spec) == 1 else (spec[min(i, len(spec) - 1)],)
            check_numbers(f"{name}[{i}]", v, sub)
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    if not math.isfinite(value):
        raise ConfigError(f"config key '{name}' = {value!r} must be a finite number")
    if spec is not None and value not in spec[0]:
        raise ConfigError(
            f"config key '{name}' = {value!r} is out of range: must be in {spec[0].text}"
        )


def check_tree(obj: Any, prefix: str) -> None:
    """ConfigError naming the first number of config ``obj`` (a dataclass, its nested tables
    included; keys named ``prefix.key``) that is not finite or not in its ``RANGES``."""
    valid = ranges(type(obj))
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            check_tree(v, f"{prefix}.{f.name}")
        else:
            check_numbers(f"{prefix}.{f.name}", v, valid.get(f.name))
