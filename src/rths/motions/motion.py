"""The :class:`Motion` record, its units and limits (m/s², g = :data:`G`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import RthsInputError, require_finite, require_positive
from .spectra import STANDARD_GRAVITY

#: Standard gravity [m/s²].
G = STANDARD_GRAVITY

#: Largest peak ground acceleration rths accepts [g], after any scaling. The
#: strongest recorded motions peak at 3-4 g; 100 g leaves room for any
#: incremental dynamic analysis and catches unit mistakes (a record in cm/s²
#: read as g) and absurd scale factors.
MAX_PGA_G = 100.0

#: A simulation step may be at most this many times the record's own step.
#: Linear interpolation onto a coarser grid skips record samples; at 2x the
#: grid still resolves half the record's Nyquist band, beyond it the run no
#: longer sees the motion that was asked for (docs/physics.md, Limits).
MAX_UNDERSAMPLING = 2.0

#: Most time steps one run may take: the bound on ``duration / dt``, checked
#: before the motion is resampled, the first allocation of that size (its
#: arrays and the run's histories are 8 bytes a step each). 10 million is a
#: 100 s record at 10 us; ``--dt 1e-9`` on a 30 s record (3e10 steps, 240 GB
#: a column) is a unit mistake. The one rule for every command, study file and
#: API call: :meth:`Motion.resampled` checks it (:func:`check_steps`).
MAX_STEPS = 10_000_000


#: Acceleration units accepted by the readers, with their size in m/s².
UNITS: dict[str, float] = {"g": G, "m/s2": 1.0, "cm/s2": 0.01}
# Spellings people type for the same units.
_UNIT_ALIASES = {
    "g": "g",
    "m/s2": "m/s2",
    "m/s^2": "m/s2",
    "m/s/s": "m/s2",
    "m/s**2": "m/s2",
    "cm/s2": "cm/s2",
    "cm/s^2": "cm/s2",
    "cm/s/s": "cm/s2",
    "cm/s**2": "cm/s2",
    "gal": "cm/s2",
}


# --------------------------------------------------------------------------
# Motion
# --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)  # eq=False: numpy arrays have no truth value
class Motion:
    """A uniformly sampled ground-acceleration record.

    Parameters
    ----------
    id : str
        Built-in ID (``"farfield/2/a"``) or the file path it was read from.
    dt : float
        Sampling step [s], > 0.
    acceleration : numpy.ndarray, shape (n,)
        Ground acceleration [m/s²], float64, read-only, first sample at t = 0.
    metadata : dict
        Descriptive fields: ``rsn``, ``event``, ``year``, ``magnitude``,
        ``station``, ``component``, ``pga_g`` (PGA of the record as loaded,
        before any scaling [g]), ``fema_factor`` (FEMA P695 normalisation
        factor, None for files), ``scale`` (product of all scale factors
        applied since loading), ``source``, ... Missing values are None.
    """

    id: str
    dt: float
    acceleration: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        dt = require_positive(f"{self.id}: dt", self.dt)
        acc = np.asarray(self.acceleration)
        if acc.dtype != np.float64 or acc.flags.writeable:
            # Our own read-only copy, so that no caller can change a motion
            # (nor a cached built-in record) behind another's back.
            acc = np.array(acc, dtype=np.float64)
            acc.setflags(write=False)
        if acc.ndim != 1 or acc.size == 0:
            raise RthsInputError(f"{self.id}: acceleration must be a non-empty 1-D array")
        if not np.all(np.isfinite(acc)):
            i = int(np.flatnonzero(~np.isfinite(acc))[0])
            raise RthsInputError(f"{self.id}: acceleration is not finite at sample {i}")
        pga_g = float(np.max(np.abs(acc))) / G
        if pga_g > MAX_PGA_G:
            scale = self.metadata.get("scale", 1.0)
            scaled = f" (scale factor {scale:g})" if scale not in (None, 1.0) else ""
            raise RthsInputError(
                f"{self.id}: peak ground acceleration {pga_g:.3g} g{scaled} is above the "
                f"{MAX_PGA_G:g} g rths accepts: check the units and the scale factor"
            )
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "acceleration", acc)
        object.__setattr__(self, "metadata", dict(self.metadata))

    def __repr__(self) -> str:
        return (
            f"Motion(id={self.id!r}, dt={self.dt:g}, npts={self.npts}, "
            f"duration={self.duration:g} s, pga={self.pga / G:.4g} g)"
        )

    @property
    def npts(self) -> int:
        """Number of samples."""
        return int(self.acceleration.size)

    @property
    def time(self) -> np.ndarray:
        """Sample times [s], ``k * dt`` for k = 0 .. npts-1."""
        return np.arange(self.npts) * self.dt

    @property
    def duration(self) -> float:
        """Time of the last sample [s], ``(npts - 1) * dt``."""
        return (self.npts - 1) * self.dt

    @property
    def pga(self) -> float:
        """Peak ground acceleration, max |a| [m/s²]."""
        return float(np.max(np.abs(self.acceleration)))

    def scaled(self, factor: float) -> Motion:
        """Return the motion with its acceleration multiplied by ``factor``.

        Parameters
        ----------
        factor : float
            Scale factor [-], finite and non-zero (negative reverses polarity).

        Returns
        -------
        Motion
            Same ``id`` and ``dt``; ``metadata["scale"]`` is multiplied by
            ``factor`` (the other metadata still describe the record as loaded).
        """
        factor = require_finite(f"{self.id}: scale factor", factor)
        if factor == 0.0:
            raise RthsInputError(f"{self.id}: scale factor must be non-zero")
        if self.pga * abs(factor) > MAX_PGA_G * G:  # before multiplying: it may overflow
            raise RthsInputError(
                f"{self.id}: scale factor {factor:g} gives a peak ground acceleration of "
                f"{self.pga * abs(factor) / G:.3g} g, above the {MAX_PGA_G:g} g rths accepts"
            )
        meta = dict(self.metadata)
        meta["scale"] = float(meta.get("scale", 1.0)) * factor
        return Motion(self.id, self.dt, self.acceleration * factor, meta)

    def resampled(self, dt: float) -> Motion:
        """Return the motion linearly interpolated onto a uniform grid of step ``dt``.

        Parameters
        ----------
        dt : float
            New step [s], > 0. The grid runs from 0 to the last sample time
            (included when it falls on the grid, within 1e-9 of a step).

        Returns
        -------
        Motion
            Same ``id``; ``metadata["resampled_from_dt"]`` records the original step.
        """
        dt = require_positive(f"{self.id}: resampling dt", dt)
        check_sampling(self, dt)
        n = step_count(self.duration, dt)
        t_new = np.arange(n) * dt
        acc = np.interp(t_new, self.time, self.acceleration)
        meta = dict(self.metadata)
        meta.setdefault("resampled_from_dt", self.dt)
        meta["dt"] = dt
        meta["npts"] = n
        meta["duration"] = (n - 1) * dt
        return Motion(self.id, dt, acc, meta)


def step_count(duration: float, dt: float) -> int:
    """Samples of the grid of step ``dt`` [s] from 0 to ``duration`` [s], end within 1e-9 step."""
    return int(math.floor(duration / dt + 1e-9)) + 1


def check_steps(duration: float, dt: float, name: str = "dt", what: str = "the motion") -> int:
    """The run's number of samples, or an error if it is more than :data:`MAX_STEPS`.

    Parameters
    ----------
    duration : float
        The motion's duration [s].
    dt : float
        The simulation step [s], > 0.
    name : str
        How the message names ``dt`` (``"--dt"``, ``"dt"``).
    what : str
        The motion, for the message (its id).
    """
    n = step_count(duration, dt)
    if n > MAX_STEPS:
        raise RthsInputError(
            f"{name} = {dt:g} s gives {n:,} steps over the {duration:g} s of {what}: at most "
            f"{MAX_STEPS:,} steps (a step of at least {duration / (MAX_STEPS - 1):.2g} s)"
        )
    return n


def check_sampling(motion: Motion, dt: float, name: str = "dt") -> None:
    """Refuse a step ``dt`` [s] coarser than :data:`MAX_UNDERSAMPLING` record steps,
    or so fine that the run would take more than :data:`MAX_STEPS` steps.

    Parameters
    ----------
    motion : Motion
        The record (its own step ``motion.dt``).
    dt : float
        The simulation step [s].
    name : str
        How the message names ``dt`` (``"--dt"``, ``"dt"``).
    """
    if dt > MAX_UNDERSAMPLING * motion.dt * (1 + 1e-9):
        raise RthsInputError(
            f"{name} = {dt:g} s under-samples {motion.id} (record step {motion.dt:g} s) "
            f"{dt / motion.dt:.3g} times: rths accepts a step of at most "
            f"{MAX_UNDERSAMPLING:g} record steps ({MAX_UNDERSAMPLING * motion.dt:g} s)"
        )
    check_steps(motion.duration, dt, name, motion.id)


# --------------------------------------------------------------------------
# Units
# --------------------------------------------------------------------------
def _unit_factor(units: str) -> tuple[str, float]:
    """Canonical unit name and its size in m/s²."""
    key = _UNIT_ALIASES.get(str(units).strip().lower().replace(" ", ""))
    if key is None:
        raise RthsInputError(f"unknown acceleration units {units!r}; use one of {', '.join(UNITS)}")
    return key, UNITS[key]


__all__ = [
    "G",
    "MAX_PGA_G",
    "MAX_UNDERSAMPLING",
    "Motion",
    "UNITS",
    "check_sampling",
]
