"""Critical delay: the actuator delay at which the MAX error reaches a target.

For one structure, specimen, motion and actuator model, the critical delay for
a target (default 10 %) is the first crossing of ``MAX error(tau) = target``
as tau grows from 0:

1. the delay is probed on an increasing bracketing grid, stopping at the first
   grid delay whose MAX error exceeds the target (an unstable run counts as
   exceeding);
2. the crossing inside that bracket is refined with Brent's method
   (:func:`scipy.optimize.brentq`) to ``rtol`` relative (default 0.5 %).

MAX error vs delay need not be monotonic; the search reports the first
crossing the grid resolves. A case whose error never exceeds the target up to
``max_delay`` is right-censored: the result carries ``censored=True`` and the
bound as its critical delay, and it is never dropped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

from scipy.optimize import brentq

from ..errors import RthsInputError, require_delay, require_nonnegative, require_positive
from ..physics.actuators import Actuator
from .run import PreparedRun, RunSummary

#: Default bracketing grid [s]: dense where critical delays of 1-5 Hz
#: structures fall, coarser beyond.
DEFAULT_GRID = (
    0.0005, 0.001, 0.0015, 0.002, 0.003, 0.004, 0.005, 0.0065, 0.008, 0.01, 0.0125,
    0.015, 0.02, 0.025, 0.03, 0.04, 0.05, 0.065, 0.08, 0.1,
)  # fmt: skip

#: MAX error [%] standing for an unstable run inside the root finder.
UNSTABLE_ERROR_PCT = 1e6


@dataclass
class CriticalDelayResult:
    """Critical delay for one target.

    Attributes
    ----------
    target_pct : float
        MAX-error target [%].
    critical_delay_s : float
        The critical delay [s]; for censored results, the search bound.
    censored : bool
        True when the MAX error stayed at or below the target up to the bound.
    ductility : float or None
        Ductility demand of the exact run (None without a yield displacement).
    ductility_at_critical : float or None
        Ductility demand of the run at the critical delay.
    max_error_at_critical_pct : float
        MAX error [%] of the run at the critical delay.
    n_runs : int
        Delayed runs the search made for this configuration (all targets).
    """

    target_pct: float
    critical_delay_s: float
    censored: bool
    ductility: float | None
    ductility_at_critical: float | None
    max_error_at_critical_pct: float
    n_runs: int

    def to_dict(self) -> dict:
        return asdict(self)


class _Probe:
    """MAX error as a function of delay, each delay run at most once."""

    def __init__(self, prepared: PreparedRun, actuator: Actuator):
        self.prepared = prepared
        self.actuator = actuator
        self.cache: dict[float, RunSummary] = {}

    def summary(self, delay: float) -> RunSummary:
        if delay not in self.cache:
            summary, _ = self.prepared.run(replace(self.actuator, delay=delay))
            self.cache[delay] = summary
        return self.cache[delay]

    def error(self, delay: float) -> float:
        if delay == 0.0:
            return 0.0
        s = self.summary(delay)
        if not s.stable or not math.isfinite(s.max_error_pct):
            return UNSTABLE_ERROR_PCT
        return s.max_error_pct


def find_critical_delays(
    prepared: PreparedRun,
    actuator: Actuator,
    targets_pct: Sequence[float] = (10.0,),
    max_delay: float = 0.05,
    grid: Sequence[float] | None = None,
    rtol: float = 0.005,
) -> tuple[list[CriticalDelayResult], list[tuple[float, float]]]:
    """Critical delays of one configuration for several MAX-error targets.

    Parameters
    ----------
    prepared : PreparedRun
        Structure, specimen and motion with the exact run done
        (:func:`rths.simulation.run.prepare`).
    actuator : Actuator
        Actuator model and compensation; its ``delay`` is what is searched.
    targets_pct : sequence of float
        MAX-error targets [%].
    max_delay : float
        Upper bound of the search [s]; beyond it results are censored.
    grid : sequence of float, optional
        Bracketing grid [s] (default :data:`DEFAULT_GRID`, cut at ``max_delay``,
        which is always the last grid point).
    rtol : float
        Relative tolerance of the refined critical delay.

    Returns
    -------
    results : list of CriticalDelayResult
        One per target, in the order given.
    probes : list of (delay_s, max_error_pct)
        Every delayed run made, sorted by delay.
    """
    max_delay = require_delay("max delay", max_delay, positive=True)
    require_positive("rtol", rtol)
    targets = [require_positive("target", t) for t in targets_pct]
    if not targets:
        raise RthsInputError("at least one MAX-error target is needed")
    points = sorted({g for g in (grid or DEFAULT_GRID) if 0.0 < g < max_delay} | {max_delay})
    probe = _Probe(prepared, actuator)

    # the first grid delay that exceeds each target (None: censored)
    brackets: dict[float, tuple[float, float] | None] = {}
    lower = 0.0
    pending = sorted(set(targets))
    for g in points:
        if not pending:
            break
        err = probe.error(g)
        while pending and err > pending[0]:
            brackets[pending.pop(0)] = (lower, g)
        lower = g
    for t in pending:
        brackets[t] = None

    found: dict[float, tuple[float, bool]] = {}
    for t, bracket in brackets.items():
        if bracket is None:
            found[t] = (max_delay, True)
            continue
        lo, hi = bracket
        root = brentq(
            lambda d, t=t: probe.error(d) - t,
            lo,
            hi,
            xtol=rtol * lo if lo > 0 else 1e-7,
            rtol=rtol / 4,
            maxiter=60,
        )
        found[t] = (float(root), False)

    exact = prepared.exact.summary
    uy = prepared.yield_displacement
    ductility = None if uy is None else exact["peak_displacement"] / uy
    at_critical = {t: probe.summary(found[t][0]) for t in targets}
    results = [
        CriticalDelayResult(
            target_pct=float(t),
            critical_delay_s=float(found[t][0]),
            censored=found[t][1],
            ductility=ductility,
            ductility_at_critical=at_critical[t].ductility,
            max_error_at_critical_pct=float(at_critical[t].max_error_pct),
            n_runs=len(probe.cache),
        )
        for t in targets
    ]
    probes = sorted((d, probe.error(d)) for d in probe.cache)
    return results, probes


def max_error_curve(prepared: PreparedRun, actuator: Actuator, delays: Sequence[float]):
    """MAX error [%] and stability at each delay [s] (the seed's Fig. 6)."""
    out = []
    for d in delays:
        d = require_delay("delay", d)
        s, _ = prepared.run(replace(actuator, delay=float(d)))
        out.append((float(d), s.max_error_pct, s.stable, s.ductility))
    return out


def stability_limit_delay(natural_frequency: float, damping: float) -> float:
    """Smallest pure delay [s] at which a linear SDOF loses stability.

    A delayed restoring force turns ``x'' + 2 zeta w x' + w**2 x = 0`` into the
    characteristic equation ``s**2 + 2 zeta w s + w**2 exp(-s tau) = 0``. Its
    roots cross the imaginary axis ``s = i W`` first where
    ``W**2 = w**2 (sqrt(1 + 4 zeta**4) - 2 zeta**2)`` and
    ``tau* = atan2(2 zeta w W, W**2) / W``, about ``2 zeta / w`` for light
    damping (the delay's negative damping ``w tau / 2`` cancels ``zeta``).
    Past ``tau*`` the delayed response of the elastic range grows without
    bound; a yielding specimen's hysteresis may still bound it.

    Parameters
    ----------
    natural_frequency : float
        Natural frequency f [Hz], ``w = 2 pi f``.
    damping : float
        Damping ratio zeta [1], >= 0.

    Returns
    -------
    float
        The delay tau* [s] (``inf`` never occurs: even an overdamped SDOF
        loses stability at a finite delay).
    """
    w = 2.0 * math.pi * require_positive("natural frequency", natural_frequency)
    damping = require_nonnegative("damping", damping)
    z2 = damping * damping
    big_w = w * math.sqrt(math.sqrt(1.0 + 4.0 * z2 * z2) - 2.0 * z2)
    return math.atan2(2.0 * damping * w * big_w, big_w * big_w) / big_w
