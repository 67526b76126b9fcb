"""Lane co-simulation: L independent RTHS systems through one set of lane FMUs.

The lane FMUs (``Structure-L<L>.fmu``, ``Actuator-L<L>.fmu``,
``Specimen-L<L>.fmu``, :mod:`rths.fmi.lanefmus`) each carry L
independent substructures; one FMI call moves the values of every lane. The
master :class:`LaneCosim` runs L :class:`~rths.simulation.system.System` s
(different motions, record lengths, structures, specimens, actuators) in
the Gauss-Seidel order of the single master::

    Structure-L (r_i, a_g,i of every lane)  -> x_{i+1}
    Actuator-L  (x_{i+1}, r_i)              -> x_m,{i+1}
    Specimen-L  (x_m,{i+1})                 -> r_{i+1}, z_{i+1}

ten FMI calls per communication step whatever L (the actuator's ``r_i``,
``restoring_force_<l>``, is what a servo-hydraulic lane's plant is loaded by;
the other actuator models ignore it). The steps are the shared
step of :mod:`rths.fmi.steploop` (:func:`~rths.fmi.steploop.run_lanes`, compiled
or interpreted, the same calls and the same commit and stability rule as one
system's :func:`~rths.fmi.steploop.run_system`, lane by lane), so every lane
equals the native engine's run bit for bit; this module keeps the lanes busy
(jobs, restarts, motion blocks) between the step's returns.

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

import numpy as np

from ..errors import RthsInputError
from ..physics import _kernel
from ..simulation.jobs import Job, JobQueue, drain
from ..simulation.native import SUMMARY_FIELDS, RawRun
from ..simulation.system import System
from . import steploop
from .instance import CosimError, FmuInstance
from .lanefmus import ensure_lane_fmus, require_lanes
from .parameters import fmu_parameters

_F64 = ctypes.c_double


def _compiled_default() -> bool:
    """Whether :class:`LaneCosim` steps with the compiled step unless told otherwise."""
    # PURE_PYTHON read now: a test may set it after the import
    return steploop.COMPILED and not _kernel.PURE_PYTHON


class LaneCosim:
    """The RTHS loop of lane FMU instances (L systems), configured and run by the master.

    Parameters
    ----------
    fmus : mapping
        ``{"Structure": path, "Actuator": path, "Specimen": path}`` of lane FMUs.
    lanes : int
        L of these FMUs.
    """

    #: True: step with the numba-compiled :func:`rths.fmi.steploop.run_lanes` when the
    #: instances' FMI functions are C functions; False: its interpreted twin; None:
    #: compiled when numba is there (and ``RTHS_PURE_PYTHON`` is not set)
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
        # the specimen's force at the start of the step (slot 1), read by servo-hydraulic
        # lanes only: set for every lane, as the single master sets it (one table row)
        self._vr_a_force = a.refs(*names("restoring_force"))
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
            (:data:`rths.simulation.native.SUMMARY_FIELDS`): peaks [m], [N],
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
        acc[lane, steploop.STABLE] = 1.0
        acc[lane, steploop.ACTIVE] = 1.0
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
            np.zeros((L, steploop.COLUMNS)),
            np.zeros(L),  # energy
        )
        self._state += (_Blocks(L, self._state[1]),)
        self._done = [None] * L

    def _summary(self, lane) -> dict:
        _, _, _, _, acc, energy, _ = self._state
        row = acc[lane]
        return {
            "steps": int(row[steploop.STEPS]),
            "stable": bool(row[steploop.STABLE]),
            "peak_displacement": float(row[steploop.PEAK_X]),
            "peak_measured_displacement": float(row[steploop.PEAK_XM]),
            "peak_restoring_force": float(row[steploop.PEAK_R]),
            "peak_hysteretic": float(row[steploop.PEAK_Z]),
            "max_abs_error": float(row[steploop.MAX_ERR]),
            "sum_sq_error": float(row[steploop.SUM_E2]),
            "sum_sq_exact": float(row[steploop.SUM_X2]),
            "energy_state": float(energy[lane]),
        }

    def _set_lane_parameters(self, lane: int, system: System) -> None:
        """Lane ``lane``'s parameters for ``system`` (only those that changed)."""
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

    def _tables(self, compiled: bool) -> steploop.Tables:
        """The step's tables (:class:`rths.fmi.steploop.Tables`): compiled when asked
        for and the instances' FMI functions are C functions, else interpreted."""
        refs = [None] * steploop.N_REFS
        pointers = [None] * steploop.N_REFS
        for ref, vrs, slot in (
            (steploop.R_S_IN, self._vr_s_in, 0),
            (steploop.R_S_X, self._vr_s_x, 3),
            (steploop.R_A_IN, self._vr_a_in, 3),
            (steploop.R_A_OUT, self._vr_a_out, 4),
            (steploop.R_A_FORCE, self._vr_a_force, 1),
            (steploop.R_P_IN, self._vr_p_in, 4),
            (steploop.R_P_OUT, self._vr_p_out, 1),
        ):
            refs[ref], pointers[ref] = vrs, self._ptr[slot]
        for role, vrs in enumerate(self._vr_restart):
            refs[steploop.R_RESTART + role] = vrs
            pointers[steploop.R_RESTART + role] = self._p_flags
        roles = [*self.instances, None]
        if compiled and steploop.COMPILED:
            try:
                return steploop.Tables(roles, refs, pointers, True)
            except (TypeError, ctypes.ArgumentError):
                pass  # an FMI function replaced by a Python one: interpreted
        return steploop.Tables(roles, refs, pointers, False)

    def _loop(self, next_job, outbox):
        """The lanes' steps through :func:`rths.fmi.steploop.run_lanes` (compiled when it
        can be, :attr:`compiled`), which returns when runs ended at a step (their
        ``done`` is called here, lanes restart), a motion block is used up, or an FMI
        call failed (raised here)."""
        if any(inst.failed for inst in self.instances):
            raise CosimError("configure() the lanes again after a failure")
        tables = self._tables(_compiled_default() if self.compiled is None else self.compiled)
        step = tables.step_function(steploop.run_lanes, "gauss-seidel")
        L = self.lanes
        buf = self.buffer
        lengths, starts, compare, lim, acc, energy, blocks = self._state
        finished = self._finished
        finished.clear()
        AG, EX, base = blocks.fill(0)
        buf[:L] = AG[:, 0]
        fin = np.zeros(L, np.int64)
        res = np.zeros(steploop.RES_SIZE)
        res[steploop.RES_ROLE] = -1.0
        out = np.zeros(2)  # a flagged lane's value read, the role of a failed read
        if tables.compiled:
            lane_vr = np.concatenate([self._vr_acc, self._vr_energy])
            vrs = lane_vr.ctypes.data + 4 * np.arange(2 * L, dtype=np.int64)
            one, p_out = 1, out.ctypes.data
        else:
            lane_vr = np.concatenate([self._vr_acc, self._vr_energy]).astype(np.uint32)
            u32 = ctypes.POINTER(ctypes.c_uint32)
            vrs = [ctypes.cast(lane_vr.ctypes.data + 4 * k, u32) for k in range(2 * L)]
            one, p_out = ctypes.c_size_t(1), out.ctypes.data_as(ctypes.POINTER(_F64))
        comp = tables.components()
        restarting = False
        i = 0
        while True:
            stop = step(
                tables.fn, comp, tables.vr, tables.nvr, tables.ptr, buf, self._flags, acc,
                energy, lengths, starts, compare, lim, AG, EX, blocks.rec, base, i, self.dt,
                restarting, fin, res, vrs, one, p_out, out,
            )  # fmt: skip
            i = int(res[steploop.RES_I])
            restarting = bool(res[steploop.RES_RESTARTING])
            if stop == steploop.STOP_FAILED:
                inst = self.instances[int(res[steploop.RES_ROLE])]
                func = steploop.FUNCTIONS[int(res[steploop.RES_FUNC])]
                raise inst.fail(func, int(res[steploop.RES_STATUS]), float(res[steploop.RES_TIME]))
            if stop == steploop.STOP_BLOCK:
                AG, EX, base = blocks.fill(i + 1)
                continue
            finished.extend(int(lane) for lane in fin[: int(res[steploop.RES_NFIN])])
            restarting = self._next_runs(next_job, i, base)
            while outbox:
                yield outbox.pop(0)
            if not restarting and not acc[:, steploop.ACTIVE].any():
                self.global_steps = i  # what a benchmark reads: steps of the loop
                break
            buf[:L] = AG[:, i - base]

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


#: One run for a lane pool (:meth:`LaneCosim.run_jobs`): every engine's job
#: (:class:`rths.simulation.jobs.Job`).
LaneJob = Job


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
        self.rec = np.zeros((2, lanes, self.size))  # x, x_m of every lane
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
        # x_0 = x_m,0 = 0: at rest
        self.records[lane] = np.zeros((2, len(motion))) if record else None
        self._column(lane)

    def _keep(self, lane, history, rows):
        """Steps [0, rows) of the block's recorded x, x_m into lane ``lane``'s history."""
        offset = self.start - int(self.starts[lane])
        lo = max(offset, 1)  # local step 0 is the rest state, not recorded
        hi = min(offset + rows, history.shape[1])
        if lo < hi:
            history[:, lo:hi] = self.rec[:, lane, lo - offset : hi - offset]

    def history(self, lane: int, i: int, steps: int):
        """Lane ``lane``'s recorded rows x, x_m of steps 0 … steps-1 at global step ``i``
        (the first two of :data:`rths.simulation.native.HISTORY_ROWS`), or None."""
        history = self.records[lane]
        if history is None:
            return None
        self._keep(lane, history, i - self.start + 1)
        return history[:, :steps]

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

    def iter_jobs(self, next_job: Callable[[], LaneJob | None], outbox: list) -> Iterator:
        """A lane pool over these lanes (:meth:`LaneCosim.iter_jobs`)."""
        return self.system().iter_jobs(next_job, outbox)

    def run_jobs(self, next_job: Callable[[], LaneJob | None]) -> None:
        """A lane pool over these lanes (:meth:`LaneCosim.run_jobs`)."""
        self.system().run_jobs(next_job)

    def run_many(
        self,
        systems: Sequence[System],
        x_exacts: Sequence[np.ndarray | None] | None = None,
        limits: Sequence[float] | None = None,
    ) -> list[RawRun]:
        """Run every system through the pool; summaries as the native engine's.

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

        def keep(k, summary):
            out[k] = RawRun({name: summary[name] for name in SUMMARY_FIELDS}, None)

        # every lane restarts with the next system as soon as its run ends; the
        # longest records first, so the last ones to finish are short
        queue = JobQueue()
        for k, system in enumerate(systems):
            x_exact = None if x_exacts is None else x_exacts[k]
            limit = math.inf if limits is None else float(limits[k])
            job = LaneJob(system, x_exact, limit, partial(keep, k))
            queue.push(job, len(system.ground_acceleration))
        drain(self.iter_jobs(queue.pop, []))
        return out


__all__ = ["LaneCosim", "LaneEngine", "LaneJob", "get_lane_system"]
