"""Servo-hydraulic actuator models: what the specimen really feels.

Models
------
``pure-delay`` (the seed's model)
    x_m(t) = x_c(t - tau). The command history is kept in a ring buffer and
    read by linear interpolation between the two samples around t - tau, so
    tau is any real value >= 0, not only a multiple of dt. Before t = 0 the
    command is 0 (the structure starts at rest). tau = 0 gives x_m = x_c
    exactly.
``first-order-lag``
    T dx_m/dt + x_m = x_c with time constant T = ``delay`` (at low frequency
    its phase lag is omega T, like a pure delay of T), discretised exactly for
    a command that varies linearly over a step (first-order hold).

Compensation (applied to the command before the actuator)
----------------------------------------------------------
``none``
``polynomial-N`` (N = 0..3)
    Lagrange extrapolation of the last N + 1 commands to t + tau_c
    (polynomial-0 sends the command as it is).
``inverse`` (Chen & Ricles 2009)
    x_sent,{i+1} = a x_c,{i+1} - (a - 1) x_c,i with a = 1 + tau_c / dt:
    the inverse of the discrete first-order actuator model that reaches a
    ramp command a - 1 = tau_c / dt steps late.

tau_c is the delay the compensator assumes: by default the actuator's delay.

This module is bundled into the FMUs: standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import RthsInputError, require_delay, require_positive
from ._kernel import kernel

PURE_DELAY = 0
FIRST_ORDER_LAG = 1
MODELS = {"pure-delay": PURE_DELAY, "first-order-lag": FIRST_ORDER_LAG}

COMP_NONE = 0
COMP_POLYNOMIAL = 1
COMP_INVERSE = 2
COMPENSATIONS = ("none", "polynomial-0", "polynomial-1", "polynomial-2", "polynomial-3", "inverse")

#: Length of the ring buffer of raw commands read by the compensators.
RAW_LENGTH = 4

# Indices into the packed tuple (see :func:`pack`); numba reads these
# module-level ints as compile-time constants. A_W0 .. A_W0 + 3 hold the
# extrapolation weights.
A_MODEL, A_TAU, A_DT, A_COMP, A_ORDER, A_INV_A, A_LAG_A, A_LAG_B0, A_LAG_B1, A_W0 = range(10)
PACKED_SIZE = 14


@dataclass(frozen=True)
class Actuator:
    """An actuator: how the measured displacement follows the command.

    Attributes
    ----------
    delay : float
        tau [s] >= 0: the pure delay, or the first-order lag's time constant.
    model : {"pure-delay", "first-order-lag"}
    compensation : {"none", "polynomial-0".."polynomial-3", "inverse"}
    compensation_delay : float or None
        tau_c [s] the compensator assumes; None means ``delay``.
    """

    delay: float = 0.0
    model: str = "pure-delay"
    compensation: str = "none"
    compensation_delay: float | None = None

    def validate(self) -> Actuator:
        """Raise :class:`RthsInputError` naming what is wrong."""
        require_delay("delay", self.delay)
        if self.model not in MODELS:
            raise RthsInputError(
                f"unknown actuator model {self.model!r}; known: {', '.join(MODELS)}"
            )
        if self.compensation not in COMPENSATIONS:
            raise RthsInputError(
                f"unknown compensation {self.compensation!r}; known: {', '.join(COMPENSATIONS)}"
            )
        if self.compensation_delay is not None:
            require_delay("compensation delay", self.compensation_delay)
        return self

    @property
    def label(self) -> str:
        """Short description, e.g. ``pure-delay`` or ``pure-delay+inverse``."""
        return self.model if self.compensation == "none" else f"{self.model}+{self.compensation}"


def extrapolation_weights(order: int, steps_ahead: float) -> list[float]:
    """Lagrange weights of samples at offsets 0, -1, ..., -order evaluated at +steps_ahead."""
    weights = []
    for j in range(order + 1):
        w = 1.0
        for m in range(order + 1):
            if m != j:
                w *= (steps_ahead + m) / (m - j)
        weights.append(w)
    return weights


def pack(actuator: Actuator, dt: float) -> tuple:
    """Pack an actuator for time step ``dt`` [s] into the tuple the kernels read."""
    actuator.validate()
    dt = require_positive("dt", dt)
    tau = float(actuator.delay)
    tau_c = tau if actuator.compensation_delay is None else float(actuator.compensation_delay)
    values = [0.0] * PACKED_SIZE
    values[A_MODEL] = float(MODELS[actuator.model])
    values[A_TAU] = tau
    values[A_DT] = dt
    comp = actuator.compensation
    if comp.startswith("polynomial-"):
        order = int(comp.split("-")[1])
        values[A_COMP] = float(COMP_POLYNOMIAL)
        values[A_ORDER] = float(order)
        for j, w in enumerate(extrapolation_weights(order, tau_c / dt)):
            values[A_W0 + j] = w
    elif comp == "inverse":
        values[A_COMP] = float(COMP_INVERSE)
        values[A_INV_A] = 1.0 + tau_c / dt
    # first-order lag, exact first-order-hold discretisation
    if tau > 0.0:
        a = math.exp(-dt / tau)
        b = tau * (1.0 - a) / dt
        values[A_LAG_A], values[A_LAG_B0], values[A_LAG_B1] = a, 1.0 - b, b - a
    else:
        values[A_LAG_A], values[A_LAG_B0], values[A_LAG_B1] = 0.0, 1.0, 0.0
    return tuple(values)


def history_length(packed: tuple) -> int:
    """Ring-buffer length needed for the sent-command history."""
    return int(math.floor(packed[A_TAU] / packed[A_DT])) + 3


@kernel
def actuator_step(A, sent, raw, count, lag_state, command):
    """Send the command x_c,{i+1} and return the measured displacement x_m,{i+1}.

    Parameters
    ----------
    A : sequence of float
        Packed parameters from :func:`pack`.
    sent : mutable float sequence
        Ring buffer (length :func:`history_length`) of commands sent so far,
        updated in place.
    raw : mutable float sequence
        Ring buffer (length :data:`RAW_LENGTH`) of uncompensated commands,
        updated in place.
    count : int
        Number of commands sent so far (the sample index of this one).
    lag_state : float
        Measured displacement of the first-order lag at the previous step [m].
    command : float
        The command displacement x_c,{i+1} [m].

    Returns
    -------
    measured, count, lag_state
    """
    raw[count % 4] = command
    comp = A[A_COMP]
    if comp == 1.0:
        order = int(A[A_ORDER])
        out = 0.0
        for j in range(order + 1):
            if count - j >= 0:
                out += A[A_W0 + j] * raw[(count - j) % 4]
        value = out
    elif comp == 2.0:
        previous = raw[(count - 1) % 4] if count >= 1 else 0.0
        value = A[A_INV_A] * command - (A[A_INV_A] - 1.0) * previous
    else:
        value = command
    length = len(sent)
    sent[count % length] = value
    newest = count
    count += 1
    if A[A_MODEL] == 1.0:  # first-order lag
        previous_sent = sent[(newest - 1) % length] if newest >= 1 else 0.0
        lag_state = A[A_LAG_A] * lag_state + A[A_LAG_B0] * value + A[A_LAG_B1] * previous_sent
        return lag_state, count, lag_state
    # pure delay: linear interpolation of the sent history at t - tau
    s = A[A_TAU] / A[A_DT]
    k = int(math.floor(s))
    frac = s - k
    j = newest - k
    x1 = sent[j % length] if j >= 0 else 0.0
    if frac == 0.0:
        return x1, count, lag_state
    x0 = sent[(j - 1) % length] if j - 1 >= 0 else 0.0
    return (1.0 - frac) * x1 + frac * x0, count, lag_state
