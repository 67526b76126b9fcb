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

``displacement``, ``restoring_force`` and ``hysteretic_displacement`` live in
the flat store of :class:`single_support.SingleSlave`; a step is the lane loop
:func:`lanes.specimen_lanes` at L = 1 (:func:`single_steps.specimen_advance`), called by the Python
``do_step`` and, with numba and rths's FMI export layer, by the compiled
``fmi2DoStep`` (:mod:`fast_step_support`).
"""

from __future__ import annotations

import math

from pythonfmu.default_experiment import DefaultExperiment
from rths_specimen_physics import fast_step_support as _fss
from rths_specimen_physics import fmi_support as fs
from rths_specimen_physics import single_steps as steps
from rths_specimen_physics import single_support as ss
from rths_specimen_physics.errors import RthsInputError
from rths_specimen_physics.physics import boucwen, lanes
from rths_specimen_physics.physics.integrators import DEFAULT_DT

_isfinite = math.isfinite
_KIND = boucwen.P_KIND
_SCALE = boucwen.P_SCALE
_SUBSTEP = boucwen.P_SUBSTEP

#: More Runge-Kutta sub-steps than this in one step means the run has diverged
#: (an increment of 2e4 yield displacements): fail instead of computing for hours.
MAX_SUBSTEPS = lanes.MAX_SUBSTEPS


class Specimen(ss.SingleSlave):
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
                boucwen.PARAMETER_DESCRIPTIONS[name] + "; NaN: the preset's value",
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
        self.stored_input("displacement", 0.0, "m", "Displacement x_m imposed on the specimen")
        self.stored_output("restoring_force", "N", "Restoring force r of the specimen")
        self.stored_output(
            "hysteretic_displacement",
            "m",
            "Hysteretic displacement z in physical units (z_model u_y / z_u)",
        )
        fs.output(
            self,
            "hysteretic_energy",
            "J",
            "Energy dissipated and stored by the hysteretic spring",
            getter=self._hysteretic_energy,
        )
        self.finish_variables()
        self._P = None

    # the compiled doStep (fast_step_support): the arrays and offsets of _advance
    fast_arrays = ("_P", "_zs", "_eps", "_xms", "_dead")
    fast_offsets = ("displacement", "restoring_force", "hysteretic_displacement")

    @classmethod
    def _compile_fast_step(cls):
        """The compiled doStep (fast_step_support), cached on disk beside single_steps."""
        return steps.specimen_fast_step()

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
        P = boucwen.pack(
            parameters,
            k,
            omega,
            self.yield_displacement,
            self.energy_normalisation,
            None if substep != substep else substep,
        )
        self._P = _fss.new_table([P]) if _fss.COMPILED else [P]
        # z and eps in model units, and the previous displacement x_m
        self._zs = _fss.new_array([0.0])
        self._eps = _fss.new_array([0.0])
        self._xms = _fss.new_array([0.0])
        self._dead = _fss.new_array([0.0])
        self.restoring_force = 0.0
        self.hysteretic_displacement = 0.0 * P[_SCALE]
        return None  # rate-independent: any communication step

    def step(self, current_time, n):
        xm = self.displacement
        P = self._P[0]
        previous = float(self._xms[0])
        if P[_KIND] != 0.0 and abs(xm - previous) > MAX_SUBSTEPS * P[_SUBSTEP] * P[_SCALE]:
            return fs.fail(
                self,
                current_time,
                f"displacement increment {xm - previous!r} m needs more than {MAX_SUBSTEPS} "
                "Runge-Kutta sub-steps: the run has diverged",
            )
        d, r, h = self.fast_vrs
        if not steps.specimen_advance(
            self._P, self._zs, self._eps, self._xms, self._dead, self._store, d, r, h
        ):
            return fs.fail(self, current_time, "the specimen step diverged")
        return True

    def _hysteretic_energy(self):
        if self._P is None:
            return 0.0
        P = tuple(float(v) for v in self._P[0])
        return boucwen.hysteretic_energy(P, float(self._eps[0]))
