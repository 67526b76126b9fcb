"""Exceptions that rths raises for bad input.

This module is bundled into the FMUs, so it depends on nothing but the standard
library.
"""


class RthsInputError(ValueError):
    """Bad user input: a parameter, a file or an option that rths cannot use.

    The message names what is wrong (the parameter, file and line, or option)
    so that the command-line interface can print it as it is and exit with
    code 2, without a traceback.
    """


def require_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise if it is not a finite number.

    Parameters
    ----------
    name : str
        Name of the parameter, used in the error message.
    value : float
        The value to check.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise RthsInputError(f"{name} must be a number, got {value!r}") from None
    if x != x or x in (float("inf"), float("-inf")):
        raise RthsInputError(f"{name} must be finite, got {value!r}")
    return x


def require_positive(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise if it is not finite and > 0."""
    x = require_finite(name, value)
    if x <= 0.0:
        raise RthsInputError(f"{name} must be > 0, got {value!r}")
    return x


def require_nonnegative(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise if it is not finite and >= 0."""
    x = require_finite(name, value)
    if x < 0.0:
        raise RthsInputError(f"{name} must be >= 0, got {value!r}")
    return x


#: Longest actuator delay rths accepts [s]. Servo-hydraulic delays are
#: milliseconds; a delay of seconds is a unit mistake (``--delay 4`` for 4 ms),
#: and the delay's history buffer would grow with it. One rule for every delay
#: rths reads: the actuator's, the compensator's, a critical-delay search bound,
#: probe delays, a sweep, an observed delay to assess.
MAX_DELAY = 1.0


def require_delay(name: str, value: float, *, positive: bool = False) -> float:
    """Return the delay ``value`` [s] as a float, or raise naming ``name``.

    A delay must be finite, >= 0 (> 0 with ``positive``) and at most
    :data:`MAX_DELAY` = 1 s.

    Parameters
    ----------
    name : str
        What the value is (``"--delay"``, ``"max_delay"``, ...), used in the message.
    value : float
        The delay [s].
    positive : bool
        Refuse 0 too (a search bound, a delay whose logarithm is taken).
    """
    x = require_positive(name, value) if positive else require_nonnegative(name, value)
    if x > MAX_DELAY:
        raise RthsInputError(
            f"{name} = {x:g} s is longer than {MAX_DELAY:g} s: actuator delays are "
            "milliseconds (write 2ms or 0.002)"
        )
    return x
