"""Lane co-simulation: L independent RTHS systems through one set of lane FMUs.

The lane FMUs (``Structure-L<L>.fmu``, ``Actuator-L<L>.fmu``,
``Specimen-L<L>.fmu``, :mod:`rths.fmi.lanes_build`) each carry L
independent substructures; one FMI call moves the values of every lane. The
master :class:`LaneCosim` runs L :class:`~rths.simulation.system.System` s
(different motions, record lengths, structures, specimens, actuators) in
the Gauss-Seidel order of :meth:`rths.fmi.master.CosimSystem._loop`::

    Structure-L (r_i, a_g,i of every lane)  -> x_{i+1}
    Actuator-L  (x_{i+1})                   -> x_m,{i+1}
    Specimen-L  (x_m,{i+1})                 -> r_{i+1}, z_{i+1}

nine FMI calls per communication step whatever L. The summaries and the
stability rule are the single master's, lane by lane, so every lane equals
the native engine's run bit for bit. Their per-step bookkeeping (peaks,
error sums, the stability checks) is two compiled functions over the lanes
(:func:`_after_structure`, :func:`_after_specimen`), not a Python loop.

A lane whose record is shorter than the longest one is finished at its own
length: its summary (and hysteretic energy) is frozen there, and the FMUs go
on stepping it with the ground at rest until every lane is done. A lane
that became unstable is finished the same way. Idle lanes (fewer systems
than L) run lane 0's parameters and are never read.

Only Gauss-Seidel, and summaries only (no histories): what the batch and the
critical-delay search need.
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import RthsInputError
from ..physics._kernel import kernel
from ..simulation.engine import SUMMARY_FIELDS, RawRun
from ..simulation.system import System
from . import compiled as _compiled
from .engine import fmu_parameters
from .instance import CosimError, FmuInstance
from .lanes_build import ensure_lane_fmus, require_lanes

_F64 = ctypes.c_double

# columns of the per-lane accumulator table
(
    _PEAK_X, _PEAK_XM, _PEAK_R, _PEAK_Z, _MAX_ERR, _SUM_E2, _SUM_X2,
    _CX, _CXM, _CR, _CZ, _CE, _CEX, _STABLE, _STEPS, _ACTIVE, _FLAG,
) = range(17)  # fmt: skip
_COLUMNS = 17
#: _FLAG values: the lane needs the Python side at this step
_NAN_X, _FINISHED = 1.0, 2.0


@kernel
def _commit(acc, lane):
    """The structure stepped: the acceleration at t_{i-1} was finite, step i-1 counts."""
    if acc[lane, _CX] > acc[lane, _PEAK_X]:
        acc[lane, _PEAK_X] = acc[lane, _CX]
    if acc[lane, _CXM] > acc[lane, _PEAK_XM]:
        acc[lane, _PEAK_XM] = acc[lane, _CXM]
    if acc[lane, _CR] > acc[lane, _PEAK_R]:
        acc[lane, _PEAK_R] = acc[lane, _CR]
    if acc[lane, _CZ] > acc[lane, _PEAK_Z]:
        acc[lane, _PEAK_Z] = acc[lane, _CZ]
    ce = acc[lane, _CE]
    if ce > acc[lane, _MAX_ERR]:
        acc[lane, _MAX_ERR] = ce
    acc[lane, _SUM_E2] += ce * ce
    acc[lane, _SUM_X2] += acc[lane, _CEX]


@kernel
def _after_structure(buf, acc, lengths, starts, rec, row, i, lanes):
    """After the structure's step t_{i-1} -> t_i: commit step i-1, finish lanes at their end.

    Every active lane's x goes into column ``row`` of ``rec`` (the block's recorded
    displacements, kept for the lanes whose job records).

    Returns the number of lanes flagged for the Python side (a NaN
    displacement: a diverged structure; a lane finished: read its energy).
    """
    attention = 0
    x0 = 3 * lanes
    for lane in range(lanes):
        if acc[lane, _ACTIVE] == 0.0:
            continue
        x = buf[x0 + lane]
        rec[lane, row] = x
        if x != x:
            acc[lane, _FLAG] = _NAN_X
            attention += 1
            continue
        _commit(acc, lane)
        if i - starts[lane] == lengths[lane]:
            # the last step's acceleration (at t_{n-1}) was finite: done, stable
            acc[lane, _ACTIVE] = 0.0
            acc[lane, _STEPS] = lengths[lane]
            acc[lane, _FLAG] = _FINISHED
            attention += 1
    return attention


@kernel
def _after_specimen(buf, acc, exact, row, compare, limits, starts, i, lanes):
    """After the specimen's step: the stability check of step i, its values pending."""
    attention = 0
    for lane in range(lanes):
        if acc[lane, _ACTIVE] == 0.0:
            continue
        x = buf[3 * lanes + lane]
        xm = buf[4 * lanes + lane]
        r = buf[lanes + lane]
        if not (abs(x) <= limits[lane] and abs(r) < math.inf):
            acc[lane, _STABLE] = 0.0
            acc[lane, _STEPS] = i - starts[lane] + 1
            acc[lane, _ACTIVE] = 0.0
            acc[lane, _FLAG] = _FINISHED
            attention += 1
            continue
        acc[lane, _CX] = abs(x)
        acc[lane, _CXM] = abs(xm)
        acc[lane, _CR] = abs(r)
        acc[lane, _CZ] = abs(buf[2 * lanes + lane])
        if compare[lane] != 0.0:
            xe = exact[lane, row]
            acc[lane, _CE] = abs(x - xe)
            acc[lane, _CEX] = xe * xe
    return attention


# ----------------------------------------------------------------------------- compiled loop
# How a call of the compiled step loop ended: a motion block is used up (the
# master refills it), runs ended at this step (the master hands them back and
# restarts lanes), an FMI call failed.
_STOP_BLOCK, _STOP_FINISHED, _STOP_FAILED = 0, 1, 2
# the integer results: the last completed step, finished lanes, a pending
# restart, the failure's role, function and status
_R_I, _R_NFIN, _R_RESTARTING, _R_ROLE, _R_FUNC, _R_STATUS = range(6)
_ROLES = ("structure", "actuator", "specimen")
_FUNCS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
_SET, _STEP, _GET = range(3)


def _compiled_default() -> bool:
    """Whether :class:`LaneCosim` steps with the compiled loop unless told otherwise."""
    from ..physics import _kernel

    return _compiled.AVAILABLE and not _kernel.PURE_PYTHON


def _get_lane_steps():
    """The compiled step loop (compiled on first use, cached on disk)."""
    if _lane_steps is None:
        raise ImportError("numba is not available")
    return _lane_steps


_lane_steps = None
if _compiled.AVAILABLE:
    # module-level functions: numba's on-disk cache finds them in every process
    # (a closure would be compiled again by each)
    from numba import njit

    from .compiled import _fmi2_do_step, _fmi2_real

    @njit(cache=True)
    def _attend_compiled(
        acc, energy, lengths, starts, i, fin, nfin, gS, cS, gP, cP, vr_acc, vr_en, out
    ):
        """:meth:`LaneCosim._attend` compiled; returns the new ``nfin`` or -1 - status."""
        p_out = out.ctypes.data
        for lane in range(acc.shape[0]):
            flag = acc[lane, _FLAG]
            if flag == 0.0:
                continue
            acc[lane, _FLAG] = 0.0
            local = i - int(starts[lane])
            if flag == _NAN_X:
                s = _fmi2_real(gS, cS, vr_acc.ctypes.data + 4 * lane, 1, p_out)
                if s > 1:
                    out[1] = 0.0  # the structure failed
                    return -1 - s
                if not abs(out[0]) < math.inf:
                    acc[lane, _STABLE] = 0.0
                    acc[lane, _STEPS] = local
                    acc[lane, _ACTIVE] = 0.0
                else:
                    _commit(acc, lane)
                    if local == lengths[lane]:
                        acc[lane, _STEPS] = lengths[lane]
                        acc[lane, _ACTIVE] = 0.0
                    else:
                        continue
            s = _fmi2_real(gP, cP, vr_en.ctypes.data + 4 * lane, 1, p_out)
            if s > 1:
                out[1] = 2.0  # the specimen failed
                return -1 - s
            energy[lane] = out[0]
            fin[nfin] = lane
            nfin += 1
        return nfin

    @njit(cache=True)
    def _lane_steps(
        fn, comp, vr, nvr, buf, flags, acc, energy, lengths, starts, compare, lim,
        AG, EX, REC, base, i, h, restarting, fin, res, vr_acc, vr_en, out, lanes,
    ):  # fmt: skip
        """Steps i + 1, i + 2, ... of :meth:`LaneCosim._loop_python`, until a block is used up,
        runs ended at a step, or an FMI call failed (see :func:`_loop_compiled`).

        fn[3, 3] int64   set/doStep/get addresses of Structure, Actuator, Specimen
        comp[3] int64    their component pointers
        vr[9], nvr[9]    value-reference arrays (addresses) and lengths: S in, S x,
                         A in, A out, P in, P out, then the three restart blocks
        """
        L = lanes
        b = buf.ctypes.data
        p0, p1, p3, p4 = b, b + 8 * L, b + 24 * L, b + 32 * L
        pf = flags.ctypes.data
        sS, dS, gS = fn[0, 0], fn[0, 1], fn[0, 2]
        sA, dA, gA = fn[1, 0], fn[1, 1], fn[1, 2]
        sP, dP, gP = fn[2, 0], fn[2, 1], fn[2, 2]
        cS, cA, cP = comp[0], comp[1], comp[2]
        size = AG.shape[1]
        nfin = 0
        role, func, status = -1, 0, 0
        while True:
            if i + 1 - base >= size:
                break
            i += 1
            t = (i - 1) * h
            s = _fmi2_real(sS, cS, vr[0], nvr[0], p0)
            if s > 1:
                role, func, status = 0, _SET, s
                break
            s = _fmi2_do_step(dS, cS, t, h, 1)
            if s > 1:
                role, func, status = 0, _STEP, s
                break
            s = _fmi2_real(gS, cS, vr[1], nvr[1], p3)
            if s > 1:
                role, func, status = 0, _GET, s
                break
            if _after_structure(buf, acc, lengths, starts, REC, i - base, i, L):
                nfin = _attend_compiled(acc, energy, lengths, starts, i, fin, nfin, gS, cS, gP, cP,
                              vr_acc, vr_en, out)  # fmt: skip
                if nfin < 0:
                    role, func, status = int(out[1]), _GET, -1 - nfin
                    break
            s = _fmi2_real(sA, cA, vr[2], nvr[2], p3)
            if s > 1:
                role, func, status = 1, _SET, s
                break
            s = _fmi2_do_step(dA, cA, t, h, 1)
            if s > 1:
                role, func, status = 1, _STEP, s
                break
            s = _fmi2_real(gA, cA, vr[3], nvr[3], p4)
            if s > 1:
                role, func, status = 1, _GET, s
                break
            s = _fmi2_real(sP, cP, vr[4], nvr[4], p4)
            if s > 1:
                role, func, status = 2, _SET, s
                break
            s = _fmi2_do_step(dP, cP, t, h, 1)
            if s > 1:
                role, func, status = 2, _STEP, s
                break
            s = _fmi2_real(gP, cP, vr[5], nvr[5], p1)
            if s > 1:
                role, func, status = 2, _GET, s
                break
            if restarting:
                # every FMU restarted its lanes at this step: back to 0
                flags[:] = 0.0
                for k in range(3):
                    s = _fmi2_real(fn[k, 0], comp[k], vr[6 + k], nvr[6 + k], pf)
                    if s > 1:
                        role, func, status = k, _SET, s
                        break
                if role >= 0:
                    break
                restarting = False
            if _after_specimen(buf, acc, EX, i - base, compare, lim, starts, i, L):
                nfin = _attend_compiled(acc, energy, lengths, starts, i, fin, nfin, gS, cS, gP, cP,
                              vr_acc, vr_en, out)  # fmt: skip
                if nfin < 0:
                    role, func, status = int(out[1]), _GET, -1 - nfin
                    break
            if nfin > 0:
                break
            row = i - base
            for lane in range(L):
                buf[lane] = AG[lane, row]
        res[_R_I] = i
        res[_R_NFIN] = nfin if nfin > 0 else 0
        res[_R_RESTARTING] = 1 if restarting else 0
        res[_R_ROLE] = role
        res[_R_FUNC] = func
        res[_R_STATUS] = status
        if role >= 0:
            return _STOP_FAILED
        if nfin > 0:
            return _STOP_FINISHED
        return _STOP_BLOCK


class LaneCosim:
    """The RTHS loop of lane FMU instances (L systems), configured and run by the master.

    Parameters
    ----------
    fmus : mapping
        ``{"Structure": path, "Actuator": path, "Specimen": path}`` of lane FMUs.
    lanes : int
        L of these FMUs.
    """

    #: True: step with the numba-compiled loop (:func:`_lane_steps`) when the
    #: instances' FMI functions are C functions; False: the Python loop; None: the
    #: compiled loop when numba is there (and ``RTHS_PURE_PYTHON`` is not set)
    compiled: bool | None = None

    def __init__(self, fmus: Mapping[str, str | os.PathLike], lanes: int):
        L = self.lanes = require_lanes(lanes)
        self.structure = FmuInstance(fmus["Structure"], "structure")
        self.actuator = FmuInstance(fmus["Actuator"], "actuator")
        self.specimen = FmuInstance(fmus["Specimen"], "specimen")
        self.lock = threading.RLock()
        self.dt = None
        s, a, p = self.structure, self.actuator, self.specimen

        def names(*bases):
            return [f"{b}_{lane}" for b in bases for lane in range(L)]

        self._vr_s_in = s.refs(*names("ground_acceleration", "restoring_force"))
        self._vr_s_x = s.refs(*names("displacement"))
        self._vr_a_in = a.refs(*names("command"))
        self._vr_a_out = a.refs(*names("measured_displacement"))
        self._vr_p_in = p.refs(*names("displacement"))
        self._vr_p_out = p.refs(*names("restoring_force", "hysteretic_state"))
        # the shared buffer, L values per slot: 0 a_g | 1 r | 2 z | 3 x | 4 x_m; the
        # structure reads slots 0-1, the specimen writes 1-2, the actuator reads 3
        self.buffer = np.zeros(5 * L)
        base = self.buffer.ctypes.data
        self._ptr = [ctypes.cast(base + 8 * k * L, ctypes.POINTER(_F64)) for k in range(5)]
        # per-lane restarts: the restart_<l> block of every FMU, the values to set
        self._vr_restart = [inst.refs(*names("restart")) for inst in (s, a, p)]
        self._flags = np.zeros(L)
        self._p_flags = self._flags.ctypes.data_as(ctypes.POINTER(_F64))
        # what the compiled loop reads for a lane that needs attention
        self._vr_acc = np.array(
            [s.variables[f"acceleration_{lane}"].valueReference for lane in range(L)], np.uint32
        )
        self._vr_energy = np.array(
            [p.variables[f"energy_state_{lane}"].valueReference for lane in range(L)], np.uint32
        )
        self._params: list[dict] = [{} for _ in range(L)]
        self._state = None
        self._done: list = [None] * L
        self._finished: list[int] = []

    @property
    def instances(self) -> list[FmuInstance]:
        return [self.structure, self.actuator, self.specimen]

    def configure(self, systems: Sequence[System]) -> None:
        """Reset every instance and initialise lane l with ``systems[l]``.

        Lanes beyond ``len(systems)`` get the last system's parameters (idle).
        """
        L = self.lanes
        if not 1 <= len(systems) <= L:
            raise RthsInputError(f"{len(systems)} systems for {L} lanes (need 1 to {L})")
        for s in systems:
            if s.actuator.model == "servo-hydraulic":
                raise RthsInputError(
                    "the servo-hydraulic actuator has no lane FMU (its plant needs the "
                    "specimen's force): run it on the fmu engine without lanes"
                )
        per_lane = [fmu_parameters(s) for s in systems]
        per_lane += [per_lane[-1]] * (L - len(per_lane))
        dts = {p["structure"]["step_size"] for p in per_lane}
        if len(dts) != 1:
            raise RthsInputError(
                f"lanes run with one time step; these systems have {sorted(dts)} s"
            )
        self.dt = float(dts.pop())
        for inst, role in (
            (self.structure, "structure"),
            (self.actuator, "actuator"),
            (self.specimen, "specimen"),
        ):
            parameters = {}
            for lane, p in enumerate(per_lane):
                # a lane FMU's parameter of lane l is the single FMU's name + _l
                parameters.update({f"{k}_{lane}": v for k, v in p[role].items()})
            inst.initialize(parameters)
        self._params = per_lane[:L]
        self._state = None

    def run(
        self,
        motions: Sequence[np.ndarray],
        x_exacts: Sequence[np.ndarray | None] | None = None,
        limits: Sequence[float] | None = None,
    ) -> list[dict]:
        """Run the configured lanes over their motions; one summary per motion.

        Parameters
        ----------
        motions : sequence of numpy.ndarray
            Ground acceleration [m/s2] of lane l at t_i = i dt (the first
            ``len(motions)`` lanes run).
        x_exacts : sequence of numpy.ndarray or None, optional
            Reference displacements [m] for the error sums (used when as long
            as the motion, as the single master does).
        limits : sequence of float, optional
            |x| [m] beyond which lane l is unstable and stopped (default inf).

        Returns
        -------
        list of dict
            Per lane, the native engine's summary fields
            (:data:`rths.simulation.engine.SUMMARY_FIELDS`): peaks [m], [N],
            error sums [m], [m2]; ``peak_hysteretic`` and ``energy_state`` in
            the kernels' model units, read as such from the lane Specimen
            (``hysteretic_state_l``, ``energy_state_l``), so no unit round trip
            changes a bit.
        """
        m = len(motions)
        if not 1 <= m <= self.lanes:
            raise RthsInputError(f"{m} motions for {self.lanes} lanes")
        out: list[dict | None] = [None] * m
        self._state = None
        for lane, ag in enumerate(motions):
            job = LaneJob(
                None,
                None if x_exacts is None else x_exacts[lane],
                math.inf if limits is None else float(limits[lane]),
                partial(out.__setitem__, lane),
            )
            self._assign(lane, job, 0, ag)
        with self.lock:
            for _ in self._loop(lambda: None, []):
                pass
        return out

    def run_jobs(self, next_job: Callable[[], LaneJob | None]) -> None:
        """Keep every lane busy with the jobs ``next_job()`` gives (a lane pool).

        Each lane runs its job with a clock of its own: when its run ends (its
        record ended, or it became unstable), its ``job.done(summary)`` is
        called and the lane restarts at once with the next job
        (``restart_<l>`` of the lane FMUs), while the other lanes go on. A job
        whose ``done`` submits further work (the next delay of a search) is
        picked up by the next ``next_job()``. The loop ends when no lane runs
        and ``next_job()`` gives None.

        Parameters
        ----------
        next_job : callable
            Returns the next :class:`LaneJob`, or None when there is none now.
            Every job's system must have the first job's dt.
        """
        for _ in self.iter_jobs(next_job, []):
            pass

    def iter_jobs(self, next_job: Callable[[], LaneJob | None], outbox: list) -> Iterator:
        """:meth:`run_jobs` as a generator: yields what the jobs' ``done`` put in ``outbox``.

        After every step at which runs ended, the items their ``done``
        appended to ``outbox`` are yielded one by one (e.g. a task whose last
        run ended, to be committed at once), while the lanes wait.
        """
        with self.lock:
            first = []
            while len(first) < self.lanes and (job := next_job()) is not None:
                first.append(job)
            if first:
                self.configure([job.system for job in first])
                for lane, job in enumerate(first):
                    self._assign(lane, job, 0)
                yield from self._loop(next_job, outbox)
            while outbox:
                yield outbox.pop(0)

    # -- per-lane runs
    def _assign(self, lane, job, start, ag=None) -> None:
        """Lane ``lane`` runs ``job`` from global step ``start`` on (its local step 0)."""
        if self._state is None:
            self._new_state()
        lengths, starts, compare, lim, acc, energy, blocks = self._state
        if ag is None:
            ag = job.system.ground_acceleration
        x_exact, limit = job.x_exact, job.limit
        if ag is None or len(ag) < 2:
            raise RthsInputError("a run needs at least two samples")
        ag = np.asarray(ag, dtype=np.float64)
        xe = None
        if x_exact is not None and len(x_exact) == len(ag):
            xe = np.asarray(x_exact, dtype=np.float64)
        lengths[lane] = len(ag)
        starts[lane] = start
        compare[lane] = 0.0 if xe is None else 1.0
        lim[lane] = float(limit)
        acc[lane] = 0.0
        acc[lane, _STABLE] = 1.0
        acc[lane, _ACTIVE] = 1.0
        energy[lane] = 0.0
        blocks.set_lane(lane, ag, xe, start, job.record)
        self._done[lane] = job.done

    def _new_state(self) -> None:
        L = self.lanes
        self._state = (
            np.zeros(L),  # lengths (local steps)
            np.zeros(L),  # starts: the global step of each lane's local step 0
            np.zeros(L),  # compare
            np.full(L, math.inf),  # limits
            np.zeros((L, _COLUMNS)),
            np.zeros(L),  # energy
        )
        self._state += (_Blocks(L, self._state[1]),)
        self._done = [None] * L

    def _summary(self, lane) -> dict:
        _, _, _, _, acc, energy, _ = self._state
        row = acc[lane]
        return {
            "steps": int(row[_STEPS]),
            "stable": bool(row[_STABLE]),
            "peak_displacement": float(row[_PEAK_X]),
            "peak_measured_displacement": float(row[_PEAK_XM]),
            "peak_restoring_force": float(row[_PEAK_R]),
            "peak_hysteretic": float(row[_PEAK_Z]),
            "max_abs_error": float(row[_MAX_ERR]),
            "sum_sq_error": float(row[_SUM_E2]),
            "sum_sq_exact": float(row[_SUM_X2]),
            "energy_state": float(energy[lane]),
        }

    def _set_lane_parameters(self, lane: int, system: System) -> None:
        """Lane ``lane``'s parameters for ``system`` (only those that changed)."""
        if system.actuator.model == "servo-hydraulic":
            raise RthsInputError(
                "the servo-hydraulic actuator has no lane FMU (its plant needs the "
                "specimen's force): run it on the fmu engine without lanes"
            )
        new = fmu_parameters(system)
        if new["structure"]["step_size"] != self.dt:
            raise RthsInputError(
                f"lanes run with one time step; a lane has {self.dt} s, the next run "
                f"{new['structure']['step_size']} s"
            )
        old = self._params[lane]
        for inst, role in (
            (self.structure, "structure"),
            (self.actuator, "actuator"),
            (self.specimen, "specimen"),
        ):
            reals, real_vrs, strings, string_vrs = [], [], [], []
            # a parameter the new run leaves out (a Bouc-Wen override, the sub-step)
            # goes back to the FMU's default, not the lane's previous run's value
            values = {k: inst.variables[f"{k}_{lane}"].start for k in old[role].keys() - new[role]}
            for k, v in {**values, **new[role]}.items():
                if old[role].get(k) == v:
                    continue
                var = inst.variables[f"{k}_{lane}"]
                if var.type == "String":
                    string_vrs.append(var.valueReference)
                    strings.append(str(v))
                else:
                    real_vrs.append(var.valueReference)
                    reals.append(float(v))
            try:
                if real_vrs:
                    inst.fmu.setReal(real_vrs, reals)
                if string_vrs:
                    inst.fmu.setString(string_vrs, strings)
            except Exception as exc:
                inst.failed = True
                raise CosimError(
                    f"{inst.model} FMU refused lane {lane}'s parameters: {exc}"
                ) from None
        self._params[lane] = new

    def _loop(self, next_job, outbox):
        """The step loop: compiled when it can be (:attr:`compiled`), else in Python."""
        compiled = _compiled_default() if self.compiled is None else self.compiled
        plan = self._compiled_plan() if compiled else None
        if plan is None:
            return self._loop_python(next_job, outbox)
        return self._loop_compiled(next_job, outbox, plan)

    def _compiled_plan(self):
        """The compiled loop's fixed arguments, or None when an instance's FMI functions
        are not C functions (e.g. replaced by Python ones) or numba is missing."""
        if not _compiled_default():
            return None
        try:
            fn = np.array(
                [
                    [ctypes.cast(f, ctypes.c_void_p).value or 0 for f in
                     (inst.set_real, inst.do_step, inst.get_real)]
                    for inst in self.instances
                ],
                np.int64,
            )  # fmt: skip
            steps = _get_lane_steps()
        except (TypeError, ctypes.ArgumentError, ImportError):
            return None
        if not fn.all():
            return None
        refs = [self._vr_s_in, self._vr_s_x, self._vr_a_in, self._vr_a_out,
                self._vr_p_in, self._vr_p_out, *self._vr_restart]  # fmt: skip
        vr = np.array([ctypes.addressof(array) for array, _ in refs], np.int64)
        nvr = np.array([size.value for _, size in refs], np.int64)
        return steps, fn, vr, nvr

    def _start(self):
        """What both loops do first: refuse failed instances, read the outputs after
        initialisation (t_0), load the first motion block and a_g(t_0).

        Returns the block's ``(AG, EX, base)``.
        """
        if any(inst.failed for inst in self.instances):
            raise CosimError("configure() the lanes again after a failure")
        self._finished.clear()
        for inst, (vrs, n), slot in (
            (self.structure, self._vr_s_x, 3),
            (self.actuator, self._vr_a_out, 4),
            (self.specimen, self._vr_p_out, 1),
        ):
            if (s := inst.get_real(inst.component, vrs, n, self._ptr[slot])) > 1:
                raise inst.fail("fmi2GetReal", s, 0.0)
        AG, EX, base = self._state[-1].fill(0)
        self.buffer[: self.lanes] = AG[:, 0]
        return AG, EX, base

    def _loop_compiled(self, next_job, outbox, plan):
        """:meth:`_loop_python` with its steps compiled (:func:`_lane_steps`).

        The compiled function makes the steps, with the same calls, bookkeeping
        and attention to flagged lanes in the same order, until runs end at a
        step (then this method hands them back and restarts lanes, as the
        Python loop does), a motion block is used up, or an FMI call fails.
        """
        lane_steps, fn, vr, nvr = plan
        L = self.lanes
        buf = self.buffer
        lengths, starts, compare, lim, acc, energy, blocks = self._state
        flags = self._flags
        h = self.dt
        finished = self._finished
        AG, EX, base = self._start()
        REC = blocks.rec
        comp = np.array([int(inst.component.value or 0) for inst in self.instances], np.int64)
        fin = np.zeros(L, np.int64)
        res = np.zeros(6, np.int64)
        out = np.zeros(2)
        ag_slot = buf[:L]
        restarting = False
        i = 0
        while True:
            stop = lane_steps(
                fn, comp, vr, nvr, buf, flags, acc, energy, lengths, starts, compare, lim,
                AG, EX, REC, base, i, h, restarting, fin, res, self._vr_acc, self._vr_energy,
                out, L,
            )  # fmt: skip
            i = int(res[_R_I])
            restarting = bool(res[_R_RESTARTING])
            if stop == _STOP_FAILED:
                inst = self.instances[int(res[_R_ROLE])]
                raise inst.fail(_FUNCS[int(res[_R_FUNC])], int(res[_R_STATUS]), (i - 1) * h)
            if stop == _STOP_BLOCK:
                AG, EX, base = blocks.fill(i + 1)
                continue
            finished.extend(int(lane) for lane in fin[: int(res[_R_NFIN])])
            restarting = self._next_runs(next_job, i, base)
            while outbox:
                yield outbox.pop(0)
            if not restarting and not acc[:, _ACTIVE].any():
                self.global_steps = i  # what a benchmark reads: steps of the loop
                break
            ag_slot[:] = AG[:, i - base]

    def _loop_python(self, next_job, outbox):
        S, A, P = self.structure, self.actuator, self.specimen
        L = self.lanes
        buf = self.buffer
        lengths, starts, compare, lim, acc, energy, blocks = self._state
        p0, p1, _, p3, p4 = self._ptr
        cS, cA, cP = S.component, A.component, P.component
        sS, dS, gS = S.set_real, S.do_step, S.get_real
        sA, dA, gA = A.set_real, A.do_step, A.get_real
        sP, dP, gP = P.set_real, P.do_step, P.get_real
        vSin, nSin = self._vr_s_in
        vSx, nSx = self._vr_s_x
        vAin, nAin = self._vr_a_in
        vAout, nAout = self._vr_a_out
        vPin, nPin = self._vr_p_in
        vPout, nPout = self._vr_p_out
        restarts = [(inst, *self._vr_restart[k]) for k, inst in enumerate(self.instances)]
        flags, p_flags = self._flags, self._p_flags
        h = self.dt
        after_structure, after_specimen = _after_structure, _after_specimen
        finished = self._finished
        AG, EX, base = self._start()
        REC = blocks.rec
        ag_slot = buf[:L]
        size = blocks.size
        restarting = False
        i = 0
        while True:
            i += 1
            t = (i - 1) * h
            if i - base >= size:
                AG, EX, base = blocks.fill(i)
            if (s := sS(cS, vSin, nSin, p0)) > 1:
                raise S.fail("fmi2SetReal", s, t)
            if (s := dS(cS, t, h, 1)) > 1:
                raise S.fail("fmi2DoStep", s, t)
            if (s := gS(cS, vSx, nSx, p3)) > 1:
                raise S.fail("fmi2GetReal", s, t)
            if after_structure(buf, acc, lengths, starts, REC, i - base, i, L):
                self._attend(acc, energy, lengths, starts, i)
            if (s := sA(cA, vAin, nAin, p3)) > 1:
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
            if restarting:
                # every FMU restarted its lanes at this step: back to 0
                flags[:] = 0.0
                for inst, vr, n in restarts:
                    if (s := inst.set_real(inst.component, vr, n, p_flags)) > 1:
                        raise inst.fail("fmi2SetReal", s, t)
                restarting = False
            if after_specimen(buf, acc, EX, i - base, compare, lim, starts, i, L):
                self._attend(acc, energy, lengths, starts, i)
            if finished:
                restarting = self._next_runs(next_job, i, base)
                while outbox:
                    yield outbox.pop(0)
                if not restarting and not acc[:, _ACTIVE].any():
                    self.global_steps = i  # what a benchmark reads: steps of the loop
                    break
            ag_slot[:] = AG[:, i - base]

    def _next_runs(self, next_job, i, base) -> bool:
        """Hand the runs finished at global step ``i`` back; restart their lanes with new jobs.

        Returns True when a lane restarts at the next step (``restart_<l>`` of every
        FMU set to the flags, 1 for those lanes).
        """
        lengths, starts, compare, lim, acc, energy, blocks = self._state
        L = self.lanes
        buf = self.buffer
        flags = self._flags
        finished = self._finished
        restarting = False
        free = []
        while finished:
            lane = finished.pop(0)
            done, self._done[lane] = self._done[lane], None
            summary = self._summary(lane)
            history = blocks.history(lane, i, summary["steps"])
            blocks.set_lane(lane, None, None, i)  # idle until a job comes: the ground at rest
            if history is None:
                done(summary)
            else:
                done(summary, history)
            free.append(lane)
        # also lanes left idle before (a job's done() may have queued new work)
        free += [lane for lane in range(L) if self._done[lane] is None and lane not in free]
        for lane in free:
            job = next_job()
            if job is None:
                break
            self._set_lane_parameters(lane, job.system)
            self._assign(lane, job, i)
            # the restarted specimen is at rest: r_0 = z_0 = 0 feed the structure's
            # first step of the lane's new run
            buf[L + lane] = 0.0
            buf[2 * L + lane] = 0.0
            flags[lane] = 1.0
            restarting = True
        if restarting:
            t = (i - 1) * self.dt
            for inst, (vrs, n) in zip(self.instances, self._vr_restart, strict=True):
                if (s := inst.set_real(inst.component, vrs, n, self._p_flags)) > 1:
                    raise inst.fail("fmi2SetReal", s, t)
        return restarting

    def _attend(self, acc, energy, lengths, starts, i) -> None:
        """The rare per-lane events the compiled bookkeeping flagged."""
        for lane in np.flatnonzero(acc[:, _FLAG]):
            flag = acc[lane, _FLAG]
            acc[lane, _FLAG] = 0.0
            local = i - int(starts[lane])
            if flag == _NAN_X:
                (a,) = self.structure.get(f"acceleration_{lane}")
                if not math.isfinite(a):
                    # the structure diverged completing t_{i-1}: the native engine's
                    # instability at step i-1, whose peaks are left out
                    acc[lane, _STABLE] = 0.0
                    acc[lane, _STEPS] = local
                    acc[lane, _ACTIVE] = 0.0
                else:
                    # a finite state predicted a NaN x: step i-1 counts, and the
                    # specimen-side check then stops the lane at step i
                    _commit(acc, lane)
                    if local == lengths[lane]:
                        acc[lane, _STEPS] = lengths[lane]
                        acc[lane, _ACTIVE] = 0.0
                    else:
                        continue
            # finished now: its specimen's energy at this point is the run's
            (energy[lane],) = self.specimen.get(f"energy_state_{lane}")
            self._finished.append(int(lane))


class LaneJob(NamedTuple):
    """One run for a lane pool (:meth:`LaneCosim.run_jobs`).

    Attributes
    ----------
    system : System
        With its ground motion.
    x_exact : numpy.ndarray or None
        Reference displacement [m] for the error sums.
    limit : float
        |x| [m] beyond which the run is unstable and stopped.
    done : callable
        Called with the run's summary (the native engine's fields) when it ends;
        with ``record``, as ``done(summary, x)`` with x [m] the displacement
        history x_0 … x_{steps-1} (the native engine's ``history[0]``).
    record : bool
        Keep the displacement history (the exact run of a search needs it).
    """

    system: System
    x_exact: np.ndarray | None
    limit: float
    done: Callable[..., None]
    record: bool = False


class _Blocks:
    """The lanes' motions and reference displacements, a block of steps at a time.

    Column k of a block (``ag[:, k]``) is global step ``start + k``; lane l's
    row holds its own run's local step ``start + k - starts[l]`` (0 outside its
    run: the ground at rest), so memory stays at ``3 size L`` values whatever
    the record lengths and however many runs pass through a lane.
    """

    size = 4096

    def __init__(self, lanes, starts):
        self.motions = [None] * lanes
        self.exacts = [None] * lanes
        self.records = [None] * lanes  # per lane: its displacement history, if kept
        # lane-major: a lane's column of a block is contiguous (a fill is L copies, not
        # L strided writes); a step reads one value per lane, each lane's line stays cached
        self.ag = np.zeros((lanes, self.size))
        self.ex = np.zeros((lanes, self.size))
        self.rec = np.zeros((lanes, self.size))
        self.start = 0
        self.starts = starts  # the lane master's array, shared

    def fill(self, start: int):
        for lane, history in enumerate(self.records):
            if history is not None:
                self._keep(lane, history, self.size)
        self.start = start
        for lane in range(len(self.motions)):
            self._column(lane)
        return self.ag, self.ex, start

    def set_lane(self, lane: int, motion, exact, start: int, record: bool = False) -> None:
        """Lane ``lane`` runs ``motion`` with its local step 0 at global step ``start``."""
        self.motions[lane] = motion
        self.exacts[lane] = exact
        self.starts[lane] = start
        self.records[lane] = np.zeros(len(motion)) if record else None  # x_0 = 0: at rest
        self._column(lane)

    def _keep(self, lane, history, rows):
        """Steps [0, rows) of the block's recorded x into lane ``lane``'s history."""
        offset = self.start - int(self.starts[lane])
        lo = max(offset, 1)  # local step 0 is the rest state, not recorded
        hi = min(offset + rows, len(history))
        if lo < hi:
            history[lo:hi] = self.rec[lane, lo - offset : hi - offset]

    def history(self, lane: int, i: int, steps: int):
        """Lane ``lane``'s recorded x_0 … x_{steps-1} at global step ``i``, or None."""
        history = self.records[lane]
        if history is None:
            return None
        self._keep(lane, history, i - self.start + 1)
        return history[:steps]

    def _column(self, lane):
        offset = self.start - int(self.starts[lane])  # local step of row 0
        for target, values in ((self.ag, self.motions[lane]), (self.ex, self.exacts[lane])):
            target[lane] = 0.0
            if values is None:
                continue
            lo = max(offset, 0)
            hi = min(offset + self.size, len(values))
            if lo < hi:
                target[lane, lo - offset : hi - offset] = values[lo:hi]


# ----------------------------------------------------------------------------- engine
_SYSTEMS: dict[tuple, LaneCosim] = {}
_SYSTEMS_LOCK = threading.Lock()


def get_lane_system(lanes: int, fmus: Mapping[str, str | os.PathLike] | None = None) -> LaneCosim:
    """The process's cached :class:`LaneCosim` with ``lanes`` lanes (FMUs built if needed)."""
    lanes = require_lanes(lanes)
    if fmus is None:
        fmus = ensure_lane_fmus(lanes)
    key = (
        os.getpid(),
        lanes,
        tuple(str(Path(fmus[m]).resolve()) for m in ("Structure", "Actuator", "Specimen")),
    )
    with _SYSTEMS_LOCK:
        system = _SYSTEMS.get(key)
        if system is None:
            system = LaneCosim(fmus, lanes)
            _SYSTEMS[key] = system
    return system


class LaneEngine:
    """Runs up to L systems at once through the lane FMUs.

    Parameters
    ----------
    lanes : int
        L, the systems per FMU call. A batch of more systems runs in chunks of L.
    fmus : mapping, optional
        Lane FMU files by model name (default: the cached build for ``lanes``).
    """

    name = "fmu-lanes"

    def __init__(self, lanes: int, fmus: Mapping[str, str | os.PathLike] | None = None):
        self.lanes = require_lanes(lanes)
        self.fmus = fmus

    def system(self) -> LaneCosim:
        """The cached lane instances this engine runs."""
        return get_lane_system(self.lanes, self.fmus)

    #: what :meth:`run_jobs` runs (``job(system, x_exact, limit, done)``)
    job = LaneJob

    def run_jobs(self, next_job: Callable[[], LaneJob | None]) -> None:
        """A lane pool over these lanes (:meth:`LaneCosim.run_jobs`)."""
        self.system().run_jobs(next_job)

    def run_many(
        self,
        systems: Sequence[System],
        x_exacts: Sequence[np.ndarray | None] | None = None,
        limits: Sequence[float] | None = None,
    ) -> list[RawRun]:
        """Run every system (in chunks of L lanes); summaries as the native engine's.

        Parameters
        ----------
        systems : sequence of System
            With their ground motions; all with the same dt.
        x_exacts : sequence, optional
            Per system, the reference displacement [m] (or None).
        limits : sequence of float, optional
            Per system, the divergence limit |x| [m] (default inf).
        """
        systems = list(systems)
        for s in systems:
            if s.ground_acceleration is None:
                raise RthsInputError("the system has no ground motion to run")
        out: list[RawRun | None] = [None] * len(systems)
        # a lane pool: every lane restarts with the next system as soon as its run
        # ends; the longest records first, so the last ones to finish are short
        order = sorted(range(len(systems)), key=lambda k: -len(systems[k].ground_acceleration))
        queue = iter(order)

        def keep(k, summary):
            out[k] = RawRun({name: summary[name] for name in SUMMARY_FIELDS}, None)

        def next_job():
            k = next(queue, None)
            if k is None:
                return None
            return LaneJob(
                systems[k],
                None if x_exacts is None else x_exacts[k],
                math.inf if limits is None else float(limits[k]),
                partial(keep, k),
            )

        self.system().run_jobs(next_job)
        return out


__all__ = ["LaneCosim", "LaneEngine", "LaneJob", "get_lane_system"]
