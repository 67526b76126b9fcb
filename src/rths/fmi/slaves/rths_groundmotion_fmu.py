"""GroundMotion.fmu: one recorded ground motion as a source FMU.

The motion is the CSV file ``ground_motion.csv`` in the FMU's resources
(``time [s], ground_acceleration [m/s2]``, uniformly sampled, comment lines
starting with ``#``; the first comment is the motion's description). The
communication step must be a whole multiple N of the sampling interval; after
steps totalling k intervals the output is the k-th sample, exactly (no interpolation, so a master whose clock
rounds times, such as libcosim's integer nanoseconds, still gets the samples
themselves). Past the end of the record the ground is at rest (0).
"""

from __future__ import annotations

import math
import os

from pythonfmu.default_experiment import DefaultExperiment
from rths_groundmotion_physics import fmi_support as fs
from rths_groundmotion_physics.errors import RthsInputError

CSV_NAME = "ground_motion.csv"


def read_motion(path: str) -> tuple[str, float, list[float]]:
    """Description, sampling interval [s] and samples [m/s2] of a motion CSV."""
    description = ""
    times = []
    values = []
    with open(path, encoding="utf-8") as f:
        header_seen = False
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text:
                continue
            if text.startswith("#"):
                if not description:
                    description = text.lstrip("#").strip()
                continue
            if not header_seen:
                header_seen = True
                continue
            parts = text.split(",")
            try:
                t, a = float(parts[0]), float(parts[1])
            except (IndexError, ValueError):
                raise RthsInputError(f"{path}:{lineno}: expected 'time,acceleration'") from None
            if not (math.isfinite(t) and math.isfinite(a)):
                raise RthsInputError(f"{path}:{lineno}: non-finite value")
            times.append(t)
            values.append(a)
    if len(values) < 2:
        raise RthsInputError(f"{path}: a motion needs at least two samples")
    dt = (times[-1] - times[0]) / (len(times) - 1)
    for k, t in enumerate(times):
        if abs(t - times[0] - k * dt) > 1e-6 * dt:
            raise RthsInputError(f"{path}: sample {k} at t = {t!r} s breaks the uniform step")
    if not dt > 0.0:
        raise RthsInputError(f"{path}: time must increase")
    return description, dt, values


class GroundMotion(fs.RthsSlave):
    """Ground acceleration record of a real-time hybrid simulation (rths)."""

    model_name = "GroundMotion"
    author = "rths"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        description, dt, values = read_motion(os.path.join(self.resources, CSV_NAME))
        self._dt = dt
        self._values = values
        self._k = 0
        self.description = (
            f"Ground motion {description}: {len(values)} samples at {dt!r} s"
            if description
            else f"Ground motion: {len(values)} samples at {dt!r} s"
        )
        self.default_experiment = DefaultExperiment(
            start_time=0.0, stop_time=(len(values) - 1) * dt, step_size=dt
        )
        fs.output(
            self,
            "ground_acceleration",
            "m/s2",
            "Ground acceleration at the end of the step (the record's sample; 0 after its end)",
        )
        self.ground_acceleration = values[0]
        self._clock.dt = dt

    # -- the physics (the FMI life cycle is fs.RthsSlave's)
    def initialise(self):
        self._k = 0
        self.ground_acceleration = self._values[0]
        return self._dt

    def step(self, current_time, n):
        # N samples on: the output is the record's sample at the new point, exactly
        k = self._k + n
        self._k = k
        values = self._values
        self.ground_acceleration = values[k] if k < len(values) else 0.0
        return True
