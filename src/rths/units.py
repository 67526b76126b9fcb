"""Parsing of quantities given on the command line or in study files.

Times accept a unit suffix (``2ms``, ``0.002s``, ``0.002``); a bare number is
in seconds. Ranges are ``start:stop:step`` with the same syntax.
"""

from __future__ import annotations

import math
import re

from .errors import RthsInputError

#: Most values a ``start:stop:step`` range may expand to (a typo such as
#: ``0:20:0.5ms`` for ``0:20ms:0.5ms`` would otherwise fill the memory).
MAX_RANGE_LENGTH = 100_000

_TIME_UNITS = {"": 1.0, "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
_TIME_RE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(ms|us|µs|s)?\s*$")


def parse_time(text: str | float, name: str = "time") -> float:
    """Parse a time such as ``"2ms"``, ``"0.002"`` or ``0.002`` into seconds.

    Parameters
    ----------
    text : str or float
        The value; a bare number is in seconds.
    name : str
        What the value is (e.g. ``"--delay"``), used in error messages.

    Returns
    -------
    float
        The time in seconds (finite; the sign is kept, callers check it).
    """
    if isinstance(text, (int, float)):
        value = float(text)
    else:
        m = _TIME_RE.match(str(text))
        if not m:
            raise RthsInputError(
                f"{name}: cannot read {text!r} as a time (examples: 2ms, 0.002s, 0.002)"
            )
        value = float(m.group(1)) * _TIME_UNITS[m.group(2) or ""]
    if not math.isfinite(value):
        raise RthsInputError(f"{name} must be finite, got {text!r}")
    return value


def _time_range(text: str, name: str) -> tuple[float, float, int]:
    """``start:stop:step`` -> (start [s], step [s], number of values)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise RthsInputError(f"{name}: expected start:stop:step, got {text!r}")
    start, stop, step = (parse_time(p, name) for p in parts)
    if step <= 0:
        raise RthsInputError(f"{name}: step must be > 0, got {parts[2]!r}")
    if stop < start:
        raise RthsInputError(f"{name}: stop {parts[1]!r} is before start {parts[0]!r}")
    return start, step, int(math.floor((stop - start) / step + 1e-9)) + 1


def split_list(text: str, name: str) -> list[str]:
    """The items of a comma-separated list, each stripped; the one list reader.

    An empty item (``1,,2``, a trailing comma) or an empty list is refused
    rather than dropped: it is almost always a typo for a missing value.

    Parameters
    ----------
    text : str
        The list as the user wrote it.
    name : str
        What the list is (``"--freq"``), used in error messages.
    """
    items = [part.strip() for part in str(text).split(",")]
    if items == [""]:
        raise RthsInputError(f"{name}: no values given")
    if "" in items:
        i = items.index("")
        raise RthsInputError(f"{name}: item {i + 1} of {text!r} is empty (a comma too many?)")
    return items


def _refuse_duplicates(values: list[float], items: list[str], name: str) -> list[float]:
    """``values``, or an error naming the first value given twice (a study file refuses them)."""
    seen: dict[float, str] = {}
    for value, item in zip(values, items, strict=True):
        if value in seen:
            also = "" if seen[value] == item else f" (as {seen[value]!r})"
            raise RthsInputError(f"{name}: {item!r} is given twice{also}; give each value once")
        seen[value] = item
    return values


def time_range_count(text: str, name: str = "range") -> int:
    """Number of times :func:`parse_time_range` gives for ``text``, without listing them.

    So that a size can be checked before a range of a billion values is built.
    """
    text = str(text).strip()
    if ":" not in text:
        return len(split_list(text, name))
    return _time_range(text, name)[2]


def parse_time_range(text: str, name: str = "range") -> list[float]:
    """Parse ``start:stop:step`` (each a time) into a list of times, stop included.

    A comma-separated list of times (:func:`split_list`, no value twice) is
    accepted as well.
    """
    text = str(text).strip()
    if ":" not in text:
        items = split_list(text, name)
        return _refuse_duplicates([parse_time(t, name) for t in items], items, name)
    start, step, n = _time_range(text, name)
    if n > MAX_RANGE_LENGTH:
        raise RthsInputError(
            f"{name}: {text!r} has {n} values; at most {MAX_RANGE_LENGTH} (use a larger step)"
        )
    return [start + i * step for i in range(n)]


def parse_float_list(text: str, name: str) -> list[float]:
    """Parse ``1,2,3`` (or a single number) into a list of floats.

    Every item must be a finite number (:func:`split_list`: no empty item) and
    no value may be given twice (a study file refuses duplicates too).
    """
    items = split_list(text, name)
    out = []
    for part in items:
        try:
            value = float(part)
        except ValueError:
            raise RthsInputError(f"{name}: cannot read {part!r} as a number") from None
        if not math.isfinite(value):
            raise RthsInputError(f"{name}: {part!r} is not finite")
        out.append(value)
    return _refuse_duplicates(out, items, name)
