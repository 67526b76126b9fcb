"""Specimen.fmu: the experimental substructure, a generalized Bouc-Wen spring.

rths's :func:`boucwen.specimen_step` (bundled as ``rths_specimen_physics``):
doStep moves the specimen linearly from the previous ``displacement`` to the
one set for this step and returns the ``restoring_force``. The model is
rate-independent (the displacement path matters, not the time it takes), so
any communication step size works.

Parameters: ``preset`` is one of the degradation cases of rths
(:data:`boucwen.PRESETS`; ``linear`` is the elastic spring k x_m); any of the
13 Bouc-Wen parameters set to a finite value overrides the preset's (NaN, the
default, means "use the preset"). ``omega`` is the circular frequency in the
degradation energy; left NaN it is sqrt(stiffness / mass). rths's master sets
``omega`` itself (the structure's 2 pi f), so the FMU packs exactly the
native engine's coefficients.
"""

from __future__ import annotations

import math

from pythonfmu.default_experiment import DefaultExperiment
from rths_specimen_physics import fmi_support as fs
from rths_specimen_physics.errors import RthsInputError
from rths_specimen_physics.physics import boucwen
from rths_specimen_physics.physics.integrators import DEFAULT_DT

_isfinite = math.isfinite
_step = boucwen.specimen_step
_KIND = boucwen.P_KIND
_SCALE = boucwen.P_SCALE
_SUBSTEP = boucwen.P_SUBSTEP

#: More Runge-Kutta sub-steps than this in one step means the run has diverged
#: (an increment of 2e4 yield displacements): fail instead of computing for hours.
MAX_SUBSTEPS = 1_000_000

_DESCRIPTIONS = {
    "alpha": "Post-yield to elastic stiffness ratio",
    "A": "Hysteresis amplitude (initial tangent of z(x))",
    "beta": "Hysteresis shape parameter beta (model units)",
    "gamma": "Hysteresis shape parameter gamma (model units)",
    "n": "Sharpness of yield",
    "delta_nu": "Strength degradation rate per unit energy",
    "delta_eta": "Stiffness degradation rate per unit energy",
    "p": "Pinching: growth rate of the slip with energy",
    "q": "Pinching: fraction of z_u at which pinching is centred",
    "zeta_s": "Pinching: total slip (0 turns pinching off)",
    "psi": "Pinching spread",
    "delta_psi": "Growth rate of the pinching spread with energy",
    "lambda_": "Coupling of the pinching spread to the slip",
}


class Specimen(fs.RthsSlave):
    """Generalized Bouc-Wen specimen of a real-time hybrid simulation (rths)."""

    model_name = "Specimen"
    checked_inputs = ("displacement",)
    author = "rths"
    description = (
        "Experimental substructure of a real-time hybrid simulation: generalized Bouc-Wen "
        "spring with stiffness and strength degradation and pinching (or a linear spring), "
        "loaded by the measured actuator displacement."
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=DEFAULT_DT)
        fs.parameter(
            self,
            "stiffness",
            (2.0 * math.pi) ** 2,
            "N/m",
            "Initial (elastic) stiffness k",
        )
        fs.parameter(
            self,
            "mass",
            1.0,
            "kg",
            "Mass of the structure; omega = sqrt(k / m) when omega is NaN",
        )
        fs.parameter(
            self,
            "omega",
            math.nan,
            "rad/s",
            "Circular frequency entering the degradation energy (energy_normalisation = model); "
            "NaN: sqrt(stiffness / mass)",
        )
        fs.parameter(
            self,
            "yield_displacement",
            0.01,
            "m",
            "Physical yield displacement u_y, mapped onto the model's z_u (unused by linear)",
        )
        fs.string_parameter(
            self,
            "preset",
            "none",
            "Degradation case: " + ", ".join(boucwen.PRESETS),
        )
        for name in boucwen.PARAMETER_NAMES:
            fs.parameter(
                self,
                name,
                math.nan,
                "1",
                _DESCRIPTIONS[name] + "; NaN: the preset's value",
            )
        fs.string_parameter(
            self,
            "energy_normalisation",
            "model",
            "Normalisation of the degradation energy: model or dimensionless",
        )
        fs.parameter(
            self,
            "substep",
            math.nan,
            "1",
            "Longest Runge-Kutta sub-step of the hysteresis, in model units; NaN: z_u / 100",
        )
        fs.input(self, "displacement", 0.0, "m", "Displacement x_m imposed on the specimen")
        fs.output(self, "restoring_force", "N", "Restoring force r of the specimen")
        fs.output(
            self,
            "hysteretic_displacement",
            "m",
            "Hysteretic displacement z in physical units (z_model u_y / z_u)",
            getter=self._hysteretic_displacement,
        )
        fs.output(
            self,
            "hysteretic_energy",
            "J",
            "Energy dissipated and stored by the hysteretic spring",
            getter=self._hysteretic_energy,
        )
        self._P = None
        self._z = 0.0
        self._eps = 0.0
        self._xm = 0.0

    # -- the physics (the FMI life cycle is fs.RthsSlave's)
    def initialise(self):
        overrides = {}
        for name in boucwen.PARAMETER_NAMES:
            value = getattr(self, name)
            if value == value:  # NaN: keep the preset's value
                overrides[name] = value
        parameters = boucwen.preset_parameters(self.preset, overrides)
        k = self.stiffness
        omega = self.omega
        if omega != omega:  # NaN: from the structure's mass
            mass = self.mass
            if not (mass > 0.0 and _isfinite(mass)):
                raise RthsInputError(f"mass must be finite and > 0, got {mass!r}")
            omega = math.sqrt(k / mass) if k > 0.0 else k
        substep = self.substep
        self._P = boucwen.pack(
            parameters,
            k,
            omega,
            self.yield_displacement,
            self.energy_normalisation,
            None if substep != substep else substep,
        )
        self._z = 0.0
        self._eps = 0.0
        self._xm = 0.0
        self.restoring_force = 0.0
        return None  # rate-independent: any communication step

    def step(self, current_time, n):
        xm = self.displacement
        P = self._P
        if P[_KIND] != 0.0 and abs(xm - self._xm) > MAX_SUBSTEPS * P[_SUBSTEP] * P[_SCALE]:
            return fs.fail(
                self,
                current_time,
                f"displacement increment {xm - self._xm!r} m needs more than {MAX_SUBSTEPS} "
                "Runge-Kutta sub-steps: the run has diverged",
            )
        r, self._z, self._eps = _step(P, self._z, self._eps, self._xm, xm)
        self._xm = xm
        self.restoring_force = r
        return True

    def _hysteretic_displacement(self):
        P = self._P
        return 0.0 if P is None else self._z * P[_SCALE]

    def _hysteretic_energy(self):
        P = self._P
        return 0.0 if P is None else boucwen.hysteretic_energy(P, self._eps)
