"""Co-simulation master of the RTHS loop (fmpy, FMI 2.0): where the FMUs are stepped.

The master drives Structure.fmu, Actuator.fmu and Specimen.fmu (and
optionally a GroundMotion.fmu) through fmpy's low-level :class:`FMU2Slave`
(:class:`FMU3Slave` for a user's FMI 3.0 FMU, see :mod:`rths.fmi.instance`):
each FMU is extracted once per process and instantiated once; between runs
it is reset (``fmi2Reset``), its parameters are set again and it goes through
initialisation. The hot loop calls the FMI functions directly, with value
reference arrays and one shared value buffer built once, so that the output
buffer of one FMU *is* the input buffer of the next (no copies in Python).

Coupling
--------
``gauss-seidel`` (default), one communication step t_i -> t_{i+1}::

    Structure  (inputs r_i, a_g,i)   -> x_{i+1}
    Actuator   (command x_{i+1})     -> x_m,{i+1}
    Specimen   (displacement x_m,{i+1}) -> r_{i+1}
    a_g,{i+1} from the motion array (or GroundMotion.fmu)

This is the native engine's step order: with zero actuator delay the
co-simulation is the monolithic solution and equals :class:`rths.simulation.engine.NativeEngine`
to round-off; the only delay in the loop is the actuator's.

An actuator FMU with an input ``restoring_force`` (the servo-hydraulic plant)
gets the specimen's force r_i before its step, in both couplings.

``jacobi``: every FMU reads the outputs of the others at t_i, then all step
(what fixed-step masters such as libcosim do). The actuator then receives
x_i as the command for t_{i+1} (one step late) and the specimen x_m,i (one
more): the structure -> actuator -> specimen loop gains exactly two
communication steps of pure delay. Because the delay is an integer number of
samples and the specimen is rate-independent, Jacobi with actuator delay
``tau - 2 dt`` reproduces Gauss-Seidel with ``tau`` (compensators set to
assume ``tau``): :func:`jacobi_actuator` does that accounting.

The FMU instances are :class:`rths.fmi.instance.FmuInstance`; the engine
behind ``engine="fmu"`` is :class:`rths.fmi.engine.FmuEngine`.
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from ..errors import RthsInputError
from ..physics import integrators
from ..physics.actuators import Actuator
from .instance import CosimError, FmuInstance

_F64 = ctypes.c_double

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"
COUPLINGS = (GAUSS_SEIDEL, JACOBI)

#: Communication steps of artificial delay Jacobi adds around the loop.
JACOBI_LOOP_STEPS = 2


def coupling_name(name: str) -> str:
    """Canonical coupling name (``gauss-seidel``/``gs``, ``jacobi``)."""
    key = str(name).strip().lower().replace("_", "-")
    if key in ("gauss-seidel", "gs", "seidel"):
        return GAUSS_SEIDEL
    if key == "jacobi":
        return JACOBI
    raise RthsInputError(f"unknown coupling {name!r}; known: {', '.join(COUPLINGS)}")


def jacobi_loop_delay(dt: float) -> float:
    """Artificial delay [s] a Jacobi master adds around structure -> actuator -> specimen."""
    return JACOBI_LOOP_STEPS * float(dt)


def jacobi_actuator(actuator: Actuator, dt: float) -> Actuator:
    """The actuator a Jacobi master needs to reproduce ``actuator`` under Gauss-Seidel.

    Its delay is reduced by the loop delay :func:`jacobi_loop_delay`, and its
    compensator is told the full delay (it must compensate the loop delay
    too). Exact for the pure-delay model: the loop delay is two whole
    samples, and shifting the command history by whole samples commutes with
    the (linear, time-invariant) compensators and with the rate-independent
    specimen.

    Parameters
    ----------
    actuator : Actuator
        The actuator of the Gauss-Seidel (or native) run, delay tau [s].
    dt : float
        Communication step [s].

    Raises
    ------
    RthsInputError
        If tau < 2 dt (a Jacobi loop cannot be faster than two steps) or the
        model is the first-order lag (its lag cannot absorb a pure delay).
    """
    actuator.validate()
    loop = jacobi_loop_delay(dt)
    if actuator.model != "pure-delay":
        # servo-hydraulic: the plant is linear in the command but the specimen's force
        # reaches it one step stale, so the loop delay is not a pure shift either
        raise RthsInputError(
            f"the Jacobi loop delay ({loop:g} s) is a pure delay; it cannot be accounted for "
            f"in a {actuator.model} actuator"
        )
    if actuator.delay < loop * (1.0 - 1e-12):
        raise RthsInputError(
            f"a Jacobi master cannot run an actuator delay of {actuator.delay:g} s: the loop "
            f"alone delays by {loop:g} s (2 communication steps)"
        )
    tau_c = actuator.delay if actuator.compensation_delay is None else actuator.compensation_delay
    compensation_delay = None if actuator.compensation == "none" else tau_c
    return replace(
        actuator, delay=max(actuator.delay - loop, 0.0), compensation_delay=compensation_delay
    )


def _compiled_default() -> bool:
    """Whether :meth:`CosimSystem.run` uses the compiled loop unless told otherwise."""
    from ..physics import _kernel

    if _kernel.PURE_PYTHON:
        return False
    from . import compiled

    return compiled.AVAILABLE


# ----------------------------------------------------------------------------- system
@dataclass
class CosimRun:
    """What :meth:`CosimSystem.run` returns (physical units).

    Attributes
    ----------
    steps : int
        Communication points computed, t_0 included.
    stable : bool
    peak_displacement, peak_measured_displacement : float
        [m]
    peak_restoring_force : float
        [N]
    peak_hysteretic_displacement : float or None
        max |z| in physical units [m] (None: the specimen FMU has no
        ``hysteretic_displacement``).
    max_abs_error, sum_sq_error, sum_sq_exact : float
        Against ``x_exact`` [m], [m2], [m2] (0 without it).
    hysteretic_energy : float or None
        At the end [J] (None: the specimen FMU has no ``hysteretic_energy``).
    history : dict of numpy.ndarray or None
        ``displacement``, ``measured_displacement``, ``restoring_force``,
        ``velocity``, ``acceleration`` at t_i = i dt.
    """

    steps: int
    stable: bool
    peak_displacement: float
    peak_measured_displacement: float
    peak_restoring_force: float
    peak_hysteretic_displacement: float | None
    max_abs_error: float
    sum_sq_error: float
    sum_sq_exact: float
    hysteretic_energy: float | None
    history: dict | None


class CosimSystem:
    """The RTHS loop of FMU instances, configured and run by the master.

    Parameters
    ----------
    fmus : mapping
        ``{"Structure": path, "Actuator": path, "Specimen": path}`` (rths's
        FMUs or a user's, see :mod:`rths.fmi.userfmu`).
    groundmotion : path, optional
        A GroundMotion.fmu; then :meth:`run` takes the motion from it.
    names : mapping, optional
        ``{role: {rths name: FMU variable name}}``: the value references
        come from these names (unmapped names are used as they are).
        Optional variables: the structure's ``velocity`` (NaN in a recorded
        history without it), the specimen's ``hysteretic_displacement`` and
        ``hysteretic_energy`` (None in the run), the actuator's input
        ``restoring_force`` (set to the specimen force at the start of each
        step, before the actuator's doStep, when the FMU has it).
    labels : mapping, optional
        ``{role: how error messages name the FMU}``.
    """

    def __init__(
        self,
        fmus: Mapping[str, str | os.PathLike],
        groundmotion=None,
        names: Mapping[str, Mapping[str, str]] | None = None,
        labels: Mapping[str, str] | None = None,
    ):
        names = names or {}
        labels = labels or {}

        def n(role: str, name: str) -> str:
            return names.get(role, {}).get(name, name)

        self.names = {
            role: dict(names.get(role, {})) for role in ("structure", "actuator", "specimen")
        }
        self.structure = FmuInstance(fmus["Structure"], "structure", labels.get("structure"))
        self.actuator = FmuInstance(fmus["Actuator"], "actuator", labels.get("actuator"))
        self.specimen = FmuInstance(fmus["Specimen"], "specimen", labels.get("specimen"))
        self.groundmotion = (
            None if groundmotion is None else FmuInstance(groundmotion, "groundmotion")
        )
        self.lock = threading.RLock()
        self.dt = None
        # value references from the (mapped) names, built once
        s, a, p = self.structure, self.actuator, self.specimen
        self._vr_s_in = s.refs(
            n("structure", "ground_acceleration"), n("structure", "restoring_force")
        )
        self._vr_s_x = s.refs(n("structure", "displacement"))
        # velocity is optional (a user's structure): without it only a is read, into slot 6
        self.has_velocity = n("structure", "velocity") in s.variables
        if self.has_velocity:
            self._vr_s_va = s.refs(n("structure", "velocity"), n("structure", "acceleration"))
        else:
            self._vr_s_va = s.refs(n("structure", "acceleration"))
        self._p_va = 5 if self.has_velocity else 6
        self._vr_s_a = s.refs(n("structure", "acceleration"))
        self._vr_a_in = a.refs(n("actuator", "command"))
        self._vr_a_out = a.refs(n("actuator", "measured_displacement"))
        # optional actuator input: the specimen force at the start of the step (slot 1)
        force = n("actuator", "restoring_force")
        self._vr_a_r = (
            a.refs(force)
            if force in a.variables and a.variables[force].causality == "input"
            else None
        )
        self._vr_p_in = p.refs(n("specimen", "displacement"))
        # hysteretic_* are optional (a user's specimen): None in the run's summary then
        self.has_hysteretic = n("specimen", "hysteretic_displacement") in p.variables
        self.has_energy = n("specimen", "hysteretic_energy") in p.variables
        if self.has_hysteretic:
            self._vr_p_out = p.refs(
                n("specimen", "restoring_force"), n("specimen", "hysteretic_displacement")
            )
        else:
            self._vr_p_out = p.refs(n("specimen", "restoring_force"))
        self._energy_name = n("specimen", "hysteretic_energy")
        if self.groundmotion is not None:
            self._vr_g = self.groundmotion.refs("ground_acceleration")
        # The shared buffer. Slots: 0 a_g | 1 r | 2 z | 3 x | 4 x_m | 5 v | 6 a.
        # Structure inputs (a_g, r) are slots 0-1, the specimen writes (r, z) into
        # slots 1-2, the structure x into 3 which the actuator reads, the actuator
        # x_m into 4 which the specimen reads.
        self.buffer = (_F64 * 8)()
        base = ctypes.addressof(self.buffer)
        self._ptr = [ctypes.cast(base + 8 * k, ctypes.POINTER(_F64)) for k in range(8)]
        #: run() steps with the compiled loop by default (see rths.fmi.compiled)
        self.compiled = _compiled_default()
        self._plan = None

    @property
    def instances(self) -> list[FmuInstance]:
        items = [self.structure, self.actuator, self.specimen]
        return items + ([self.groundmotion] if self.groundmotion is not None else [])

    @property
    def failed(self) -> bool:
        return any(inst.failed for inst in self.instances)

    def configure(
        self, parameters: Mapping[str, Mapping[str, float | str]], dt: float | None = None
    ) -> None:
        """Reset every instance and initialise it with ``parameters`` (by component).

        ``dt`` is the communication step [s] (default: the structure's
        ``step_size`` parameter). A failed instance is replaced, never reused.
        """
        if dt is None:
            dt = parameters["structure"].get("step_size", integrators.DEFAULT_DT)
        self.dt = float(dt)
        for inst, role in (
            (self.structure, "structure"),
            (self.actuator, "actuator"),
            (self.specimen, "specimen"),
        ):
            inst.initialize(parameters.get(role, {}))
        if self.groundmotion is not None:
            self.groundmotion.initialize(parameters.get("groundmotion", {}))

    # -- the run
    def run(
        self,
        ag: np.ndarray | None = None,
        coupling: str = GAUSS_SEIDEL,
        x_exact: np.ndarray | None = None,
        record: bool = False,
        limit: float = math.inf,
        steps: int | None = None,
        compiled: bool | None = None,
    ) -> CosimRun:
        """Run the configured system over a motion.

        Parameters
        ----------
        ag : numpy.ndarray, optional
            Ground acceleration [m/s2] at t_i = i dt; None with a GroundMotion FMU.
        coupling : {"gauss-seidel", "jacobi"}
        x_exact : numpy.ndarray, optional
            Reference displacement [m] for the error sums.
        record : bool
            Keep the histories.
        limit : float
            |x| beyond which the run is declared unstable and stopped [m].
        steps : int, optional
            Number of communication points (default: ``len(ag)``, or the
            GroundMotion FMU's record length).
        compiled : bool, optional
            Step with the numba-compiled loop of :mod:`rths.fmi.compiled` (same
            results bit for bit) instead of the Python loop; default
            :attr:`compiled` (True when numba is importable and
            ``RTHS_PURE_PYTHON`` is unset).
        """
        coupling = coupling_name(coupling)
        gm = self.groundmotion
        if ag is None:
            if gm is None:
                raise RthsInputError("a run needs a ground motion (array or GroundMotion FMU)")
            agl = None
            if steps is None:
                exp = gm.model_description.defaultExperiment
                steps = int(round(float(exp.stopTime) / float(exp.stepSize))) + 1
        else:
            agl = np.ascontiguousarray(ag, dtype=np.float64)
            if steps is None:
                steps = len(agl)
            elif steps > len(agl):
                raise RthsInputError(f"{steps} steps requested from a motion of {len(agl)} samples")
        if steps < 2:
            raise RthsInputError("a run needs at least two samples")
        if (self.compiled if compiled is None else compiled) and self._loop_plan() is not None:
            with self.lock:
                return self._compiled_loop(agl, steps, coupling == JACOBI, x_exact, record, limit)
        if agl is not None:
            agl = agl.tolist()
        exact = None
        if x_exact is not None and len(x_exact) == steps:
            exact = np.ascontiguousarray(x_exact, dtype=np.float64).tolist()
        with self.lock:
            return self._loop(agl, steps, coupling == JACOBI, exact, record, float(limit))

    def _loop_plan(self):
        """The compiled loop's :class:`rths.fmi.compiled.LoopPlan`, or None if the
        instances' FMI functions are not C functions it can call (then ``_loop`` runs)."""
        if self._plan is None:
            from . import compiled

            try:
                self._plan = compiled.LoopPlan(self)
            except (TypeError, ctypes.ArgumentError):
                self._plan = False
        return self._plan or None

    def _compiled_loop(self, ag, n, jacobi, x_exact, record, limit) -> CosimRun:
        """:meth:`_loop` compiled (:func:`rths.fmi.compiled.compiled_loop`)."""
        from . import compiled

        if self.failed:
            raise CosimError("configure() the system again after a failure")
        exact = x_exact if x_exact is not None and len(x_exact) == n else None
        # as _loop: NaN velocities without a velocity output, z = 0 without hysteretic_displacement
        self.buffer[5] = 0.0 if self.has_velocity else math.nan
        self.buffer[2] = 0.0
        out = compiled.compiled_loop(self._plan, ag, n, jacobi, exact, record, limit, self.dt)
        energy = self.specimen.get(self._energy_name)[0] if self.has_energy else None
        peak_x, peak_xm, peak_r, peak_z = (float(v) for v in out.peaks)
        return CosimRun(
            steps=out.steps,
            stable=out.stable,
            peak_displacement=peak_x,
            peak_measured_displacement=peak_xm,
            peak_restoring_force=peak_r,
            peak_hysteretic_displacement=peak_z if self.has_hysteretic else None,
            max_abs_error=out.max_abs_error,
            sum_sq_error=out.sum_sq_error,
            sum_sq_exact=out.sum_sq_exact,
            hysteretic_energy=energy,
            history=out.history,
        )

    def _loop(self, agl, n, jacobi, exact, record, limit) -> CosimRun:
        S, A, P, G = self.structure, self.actuator, self.specimen, self.groundmotion
        if self.failed:
            raise CosimError("configure() the system again after a failure")
        buf = self.buffer
        p0, p1, p3, p4, p5, p6 = (self._ptr[k] for k in (0, 1, 3, 4, 5, 6))
        cS, cA, cP = S.component, A.component, P.component
        sS, dS, gS = S.set_real, S.do_step, S.get_real
        sA, dA, gA = A.set_real, A.do_step, A.get_real
        sP, dP, gP = P.set_real, P.do_step, P.get_real
        vSin, nSin = self._vr_s_in
        vSx, nSx = self._vr_s_x
        vSva, nSva = self._vr_s_va
        vAin, nAin = self._vr_a_in
        vAout, nAout = self._vr_a_out
        force = self._vr_a_r is not None
        if force:
            vAr, nAr = self._vr_a_r
        pva = self._ptr[self._p_va]
        buf[5] = 0.0 if self.has_velocity else math.nan
        buf[2] = 0.0  # stays 0 without hysteretic_displacement (reported as None)
        vPin, nPin = self._vr_p_in
        vPout, nPout = self._vr_p_out
        h = self.dt
        inf = math.inf
        isfinite = math.isfinite

        # t_0: the outputs after initialisation
        if (s := gS(cS, vSx, nSx, p3)) > 1:
            raise S.fail("fmi2GetReal", s, 0.0)
        if (s := gA(cA, vAout, nAout, p4)) > 1:
            raise A.fail("fmi2GetReal", s, 0.0)
        if (s := gP(cP, vPout, nPout, p1)) > 1:
            raise P.fail("fmi2GetReal", s, 0.0)
        if G is not None:
            cG, dG, gG = G.component, G.do_step, G.get_real
            vG, nG = self._vr_g
            if (s := gG(cG, vG, nG, p0)) > 1:
                raise G.fail("fmi2GetReal", s, 0.0)
        else:
            buf[0] = agl[0]
        if record:
            hx, hxm, hr, hv, ha = [buf[3]], [buf[4]], [0.0], [], []
        peak_x = peak_xm = peak_r = peak_z = 0.0
        max_err = sum_e2 = sum_x2 = 0.0
        # values of the previous step, committed once its acceleration is known finite
        cx = cxm = cr = cz = ce = cex = 0.0
        stable = True
        steps = n
        compare = exact is not None
        i = 1
        for i in range(1, n):
            t = (i - 1) * h
            if record:
                # v, a at t_{i-1} from the inputs just placed: the native engine's state
                if sS(cS, vSin, nSin, p0) > 1 or gS(cS, vSva, nSva, pva) > 1:
                    raise S.fail("fmi2SetReal/fmi2GetReal", 2, t)
                hv.append(buf[5])
                ha.append(buf[6])
            if jacobi:
                # every FMU reads the others' outputs at t_{i-1}, then all step
                if (s := sS(cS, vSin, nSin, p0)) > 1:
                    raise S.fail("fmi2SetReal", s, t)
                if (s := sA(cA, vAin, nAin, p3)) > 1:
                    raise A.fail("fmi2SetReal", s, t)
                # r at t_{i-1} as the specimen output it, like every Jacobi input
                if force and (s := sA(cA, vAr, nAr, p1)) > 1:
                    raise A.fail("fmi2SetReal", s, t)
                if (s := sP(cP, vPin, nPin, p4)) > 1:
                    raise P.fail("fmi2SetReal", s, t)
                if (s := dS(cS, t, h, 1)) > 1:
                    if self._diverged(t):
                        stable, steps = False, i
                        break
                    raise S.fail("fmi2DoStep", s, t)
                if (s := dA(cA, t, h, 1)) > 1:
                    raise A.fail("fmi2DoStep", s, t)
                if (s := dP(cP, t, h, 1)) > 1:
                    raise P.fail("fmi2DoStep", s, t)
                if (s := gS(cS, vSx, nSx, p3)) > 1:
                    raise S.fail("fmi2GetReal", s, t)
                if (s := gA(cA, vAout, nAout, p4)) > 1:
                    raise A.fail("fmi2GetReal", s, t)
                if (s := gP(cP, vPout, nPout, p1)) > 1:
                    raise P.fail("fmi2GetReal", s, t)
            else:
                # Gauss-Seidel: structure -> actuator -> specimen within the step
                if (s := sS(cS, vSin, nSin, p0)) > 1:
                    raise S.fail("fmi2SetReal", s, t)
                if (s := dS(cS, t, h, 1)) > 1:
                    if self._diverged(t):
                        stable, steps = False, i
                        break
                    raise S.fail("fmi2DoStep", s, t)
                if (s := gS(cS, vSx, nSx, p3)) > 1:
                    raise S.fail("fmi2GetReal", s, t)
                if (s := sA(cA, vAin, nAin, p3)) > 1:
                    raise A.fail("fmi2SetReal", s, t)
                # slot 1 still holds r_{i-1}: the specimen's force at the start of the step
                if force and (s := sA(cA, vAr, nAr, p1)) > 1:
                    raise A.fail("fmi2SetReal", s, t)
                if (s := dA(cA, t, h, 1)) > 1:
                    raise A.fail("fmi2DoStep", s, t)
                if (s := gA(cA, vAout, nAout, p4)) > 1:
                    raise A.fail("fmi2GetReal", s, t)
                if (s := sP(cP, vPin, nPin, p4)) > 1:
                    raise P.fail("fmi2SetReal", s, t)
                if (s := dP(cP, t, h, 1)) > 1:
                    raise P.fail("fmi2DoStep", s, t)
                if (s := gP(cP, vPout, nPout, p1)) > 1:
                    raise P.fail("fmi2GetReal", s, t)
            # the structure stepped: the acceleration at t_{i-1} was finite, so step
            # i-1 counts (the native engine's order of checks)
            if cx > peak_x:
                peak_x = cx
            if cxm > peak_xm:
                peak_xm = cxm
            if cr > peak_r:
                peak_r = cr
            if cz > peak_z:
                peak_z = cz
            if ce > max_err:
                max_err = ce
            sum_e2 += ce * ce
            sum_x2 += cex
            x = buf[3]
            xm = buf[4]
            r = buf[1]
            if record:
                hx.append(x)
                hxm.append(xm)
                hr.append(r)
            if not (abs(x) <= limit and abs(r) < inf):
                stable, steps = False, i + 1
                if record:
                    # v, a of the failed step, as the native engine records them
                    if G is None:
                        buf[0] = agl[i]
                    elif dG(cG, t, h, 1) > 1 or gG(cG, vG, nG, p0) > 1:
                        raise G.fail("fmi2DoStep/fmi2GetReal", 2, t)
                    if sS(cS, vSin, nSin, p0) <= 1 and gS(cS, vSva, nSva, pva) <= 1:
                        hv.append(buf[5])
                        ha.append(buf[6])
                break
            cx = abs(x)
            cxm = abs(xm)
            cr = abs(r)
            cz = abs(buf[2])
            if compare:
                xe = exact[i]
                ce = abs(x - xe)
                cex = xe * xe
            # a_g at t_i for the structure's next step
            if G is None:
                buf[0] = agl[i]
            else:
                if (s := dG(cG, t, h, 1)) > 1:
                    raise G.fail("fmi2DoStep", s, t)
                if (s := gG(cG, vG, nG, p0)) > 1:
                    raise G.fail("fmi2GetReal", s, t)
        else:
            # the last step's acceleration (the native engine checks it too)
            t = (n - 1) * h
            if sS(cS, vSin, nSin, p0) > 1 or gS(cS, vSva, nSva, pva) > 1:
                raise S.fail("fmi2SetReal/fmi2GetReal", 2, t)
            if record:
                hv.append(buf[5])
                ha.append(buf[6])
            if isfinite(buf[6]):
                peak_x = max(peak_x, cx)
                peak_xm = max(peak_xm, cxm)
                peak_r = max(peak_r, cr)
                peak_z = max(peak_z, cz)
                max_err = max(max_err, ce)
                sum_e2 += ce * ce
                sum_x2 += cex
            else:
                stable = False
        if not stable and record:
            k = steps
            hx, hxm, hr = hx[:k], hxm[:k], hr[:k]
            while len(hv) < k:  # a run stopped by a diverged structure step
                hv.append(math.nan)
                ha.append(math.nan)
            hv, ha = hv[:k], ha[:k]
        energy = P.get(self._energy_name)[0] if self.has_energy else None
        history = None
        if record:
            history = {
                "displacement": np.asarray(hx),
                "measured_displacement": np.asarray(hxm),
                "restoring_force": np.asarray(hr),
                "velocity": np.asarray(hv),
                "acceleration": np.asarray(ha),
            }
        return CosimRun(
            steps=int(steps),
            stable=bool(stable),
            peak_displacement=peak_x,
            peak_measured_displacement=peak_xm,
            peak_restoring_force=peak_r,
            peak_hysteretic_displacement=peak_z if self.has_hysteretic else None,
            max_abs_error=max_err,
            sum_sq_error=sum_e2,
            sum_sq_exact=sum_x2,
            hysteretic_energy=energy,
            history=history,
        )

    def _diverged(self, t: float) -> bool:
        """Did the structure refuse the step because its acceleration diverged?

        The Structure FMU completes the state at t_{i-1} with the inputs before
        predicting; a non-finite acceleration there is the native engine's
        instability at step i-1, not an error.
        """
        S = self.structure
        if not (math.isfinite(self.buffer[0]) and math.isfinite(self.buffer[1])):
            return False  # a non-finite input: the FMU's error, reported as such
        vrs, n = self._vr_s_a
        value = (_F64 * 1)()
        if S.get_real(S.component, vrs, n, value) > 1 or math.isfinite(value[0]):
            return False
        S.failed = True  # it refuses further steps: replace it before the next run
        S.log.clear()
        return True


__all__ = [
    "COUPLINGS",
    "CosimRun",
    "CosimSystem",
    "GAUSS_SEIDEL",
    "JACOBI",
    "coupling_name",
    "jacobi_actuator",
    "jacobi_loop_delay",
]
