"""The FMI types of the parameters rths sets: how a value is read, and the fmpy call that sets it.

One table, :data:`TYPES`, maps each FMI 2.0 and FMI 3.0 type name to its
parser and its fmpy setter. The parser takes what a user wrote, the text of
``--*-fmu-param NAME=VALUE`` or a study file's TOML value (int, float, bool
or str), and returns the Python value the setter takes, or raises
:class:`ValueRefused` saying why it does not fit:

- Real, Float64, Float32: a finite number (an int, a float, or the text of
  one); Float32 also within its range (|x| <= 3.4028235e38). A bool is no number.
- Integer (FMI 2.0, 32 bits), Int8 ... Int64, UInt8 ... UInt64: an integer
  written as one (``3``, ``-12``; not ``3.5`` nor ``3.0``) within the type's range.
- Boolean: ``true``/``false``/``1``/``0`` (any case), a TOML bool, or the int 1 or 0.
- Enumeration: an item's name or its number, as the FMU declares them.
- String: any text without a NUL character (a TOML number is refused: quote it).

:func:`parse` is the one way in; :class:`rths.fmi.userfmu.UserFmu` names
the FMU, the parameter and its type around the reason, and
:meth:`rths.fmi.instance.FmuInstance.initialize` sets each value with its
type's setter (rths's own Real and String values go through the same table).
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

_INTEGER_RE = re.compile(r"^[+-]?[0-9]+$")
FLOAT32_MAX = 3.4028234663852886e38
_TRUE, _FALSE = ("true", "1"), ("false", "0")


class ValueRefused(ValueError):
    """A value does not fit the parameter's type; the message says why (``is not an integer``)."""


def _number(value: Any) -> float:
    # numbers.Real: also numpy's scalars, as rths's own values may be
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, str)):
        raise ValueRefused("is not a number")
    try:
        x = float(value)
    except (ValueError, OverflowError):
        raise ValueRefused("is not a number") from None
    if not math.isfinite(x):
        raise ValueRefused("is not a finite number")
    return x


def _real(value: Any, variable: Any) -> float:
    return _number(value)


def _float32(value: Any, variable: Any) -> float:
    x = _number(value)
    if abs(x) > FLOAT32_MAX:
        raise ValueRefused(f"is out of the Float32 range (|x| <= {FLOAT32_MAX:.8g})")
    return x


def _whole(value: Any) -> int:
    if isinstance(value, bool):
        raise ValueRefused("is not an integer")
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, str) and _INTEGER_RE.match(value.strip()):
        return int(value.strip())
    raise ValueRefused("is not an integer")


def _integer(bits: int, signed: bool) -> Callable[[Any, Any], int]:
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)

    def parse(value: Any, variable: Any) -> int:
        n = _whole(value)
        if not lo <= n <= hi:
            raise ValueRefused(f"is out of range ({lo} to {hi})")
        return n

    return parse


def _boolean(value: Any, variable: Any) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    if isinstance(value, str) and value.strip().lower() in _TRUE + _FALSE:
        return value.strip().lower() in _TRUE
    raise ValueRefused("is not a Boolean (true, false, 1 or 0)")


def _items(variable: Any) -> dict[str, int]:
    declared = getattr(variable, "declaredType", None)
    return {item.name: int(item.value) for item in getattr(declared, "items", None) or ()}


def _enumeration(value: Any, variable: Any) -> int:
    items = _items(variable)
    known = ", ".join(f"{name}={number}" for name, number in items.items()) or "none declared"
    if isinstance(value, str) and value.strip() in items:
        return items[value.strip()]
    try:
        number = _whole(value)
    except ValueRefused:
        raise ValueRefused(f"is not one of its items ({known})") from None
    if number not in items.values():
        raise ValueRefused(f"is not the number of one of its items ({known})")
    return number


def _string(value: Any, variable: Any) -> str:
    if not isinstance(value, str):
        raise ValueRefused("is not a string (quote it)")
    if "\0" in value:
        raise ValueRefused("holds a NUL character")
    return value


@dataclass(frozen=True)
class FmiType:
    """One FMI type rths can set.

    Attributes
    ----------
    parse : callable
        ``parse(value, variable) -> value to set``; raises :class:`ValueRefused`.
        ``variable`` is fmpy's model variable (an Enumeration reads its items).
    setter2, setter3 : str or None
        The fmpy ``FMU2Slave`` / ``FMU3Slave`` method that sets it (None: not
        a type of that FMI version).
    """

    parse: Callable[[Any, Any], Any]
    setter2: str | None
    setter3: str | None

    def setter(self, fmi3: bool) -> str | None:
        """The fmpy method of this FMI version (None: no such type in it)."""
        return self.setter3 if fmi3 else self.setter2


#: Every FMI type rths sets, in the order rths sets them (Real first, as always).
TYPES: dict[str, FmiType] = {
    "Real": FmiType(_real, "setReal", None),
    "Float64": FmiType(_real, None, "setFloat64"),
    "Float32": FmiType(_float32, None, "setFloat32"),
    "Integer": FmiType(_integer(32, True), "setInteger", None),
    **{
        f"{'' if signed else 'U'}Int{bits}": FmiType(
            _integer(bits, signed), None, f"set{'' if signed else 'U'}Int{bits}"
        )
        for bits in (8, 16, 32, 64)
        for signed in (True, False)
    },
    "Boolean": FmiType(_boolean, "setBoolean", "setBoolean"),
    "Enumeration": FmiType(_enumeration, "setInteger", "setInt64"),
    "String": FmiType(_string, "setString", "setString"),
}


def fmi_type(variable: Any, fmi3: bool) -> FmiType:
    """The table's entry of ``variable``'s type.

    Raises
    ------
    ValueRefused
        A type rths does not set (Binary, Clock) or not of this FMI version.
    """
    entry = TYPES.get(variable.type)
    if entry is None or entry.setter(fmi3) is None:
        raise ValueRefused(f"rths does not set {variable.type} parameters")
    return entry


def parse(value: Any, variable: Any, fmi3: bool) -> Any:
    """``value`` (text, or a TOML int/float/bool/str) as ``variable``'s FMI type takes it.

    Raises
    ------
    ValueRefused
        Why the value does not fit (see the module doc); the caller names the
        FMU, the parameter, its type and the value.
    """
    return fmi_type(variable, fmi3).parse(value, variable)


__all__ = ["FLOAT32_MAX", "TYPES", "FmiType", "ValueRefused", "fmi_type", "parse"]
