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
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import RthsInputError
from ..physics._kernel import kernel
from ..simulation.engine import SUMMARY_FIELDS, RawRun
from ..simulation.system import System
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
def _after_structure(buf, acc, lengths, i, lanes):
    """After the structure's step t_{i-1} -> t_i: commit step i-1, finish lanes at their end.

    Returns the number of lanes flagged for the Python side (a NaN
    displacement: a diverged structure; a lane finished: read its energy).
    """
    attention = 0
    x0 = 3 * lanes
    for lane in range(lanes):
        if acc[lane, _ACTIVE] == 0.0:
            continue
        x = buf[x0 + lane]
        if x != x:
            acc[lane, _FLAG] = _NAN_X
            attention += 1
            continue
        _commit(acc, lane)
        if i == lengths[lane]:
            # the last step's acceleration (at t_{n-1}) was finite: done, stable
            acc[lane, _ACTIVE] = 0.0
            acc[lane, _STEPS] = lengths[lane]
            acc[lane, _FLAG] = _FINISHED
            attention += 1
    return attention


@kernel
def _after_specimen(buf, acc, exact, row, compare, limits, i, lanes):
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
            acc[lane, _STEPS] = i + 1
            acc[lane, _ACTIVE] = 0.0
            acc[lane, _FLAG] = _FINISHED
            attention += 1
            continue
        acc[lane, _CX] = abs(x)
        acc[lane, _CXM] = abs(xm)
        acc[lane, _CR] = abs(r)
        acc[lane, _CZ] = abs(buf[2 * lanes + lane])
        if compare[lane] != 0.0:
            xe = exact[row, lane]
            acc[lane, _CE] = abs(x - xe)
            acc[lane, _CEX] = xe * xe
    return attention


class LaneCosim:
    """The RTHS loop of lane FMU instances (L systems), configured and run by the master.

    Parameters
    ----------
    fmus : mapping
        ``{"Structure": path, "Actuator": path, "Specimen": path}`` of lane FMUs.
    lanes : int
        L of these FMUs.
    """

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
        L = self.lanes
        m = len(motions)
        if not 1 <= m <= L:
            raise RthsInputError(f"{m} motions for {L} lanes")
        lengths = np.zeros(L)
        for lane, ag in enumerate(motions):
            lengths[lane] = len(ag)
            if len(ag) < 2:
                raise RthsInputError("a run needs at least two samples")
        n_max = int(lengths.max())
        compare = np.zeros(L)
        lim = np.full(L, math.inf)
        exacts: list = [None] * m
        for lane, ag in enumerate(motions):
            xe = None if x_exacts is None else x_exacts[lane]
            if xe is not None and len(xe) == len(ag):
                exacts[lane] = np.asarray(xe, dtype=np.float64)
                compare[lane] = 1.0
            if limits is not None:
                lim[lane] = float(limits[lane])
        blocks = _Blocks([np.asarray(ag, dtype=np.float64) for ag in motions], exacts, L)
        acc = np.zeros((L, _COLUMNS))
        acc[:m, _STABLE] = 1.0
        acc[:m, _ACTIVE] = 1.0
        energy = np.zeros(L)
        with self.lock:
            self._loop(blocks, compare, lim, lengths, acc, energy, n_max)
        out = []
        for lane in range(m):
            row = acc[lane]
            out.append(
                {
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
            )
        return out

    def _loop(self, blocks, compare, lim, lengths, acc, energy, n_max) -> None:
        S, A, P = self.structure, self.actuator, self.specimen
        if any(inst.failed for inst in self.instances):
            raise CosimError("configure() the lanes again after a failure")
        L = self.lanes
        buf = self.buffer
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
        h = self.dt
        after_structure, after_specimen = _after_structure, _after_specimen

        # t_0: the outputs after initialisation
        if (s := gS(cS, vSx, nSx, p3)) > 1:
            raise S.fail("fmi2GetReal", s, 0.0)
        if (s := gA(cA, vAout, nAout, p4)) > 1:
            raise A.fail("fmi2GetReal", s, 0.0)
        if (s := gP(cP, vPout, nPout, p1)) > 1:
            raise P.fail("fmi2GetReal", s, 0.0)
        ag_slot = buf[:L]
        AG, EX, base = blocks.fill(0)
        ag_slot[:] = AG[0]
        size = blocks.size
        for i in range(1, n_max + 1):
            t = (i - 1) * h
            if i - base >= size:
                AG, EX, base = blocks.fill(i)
            if (s := sS(cS, vSin, nSin, p0)) > 1:
                raise S.fail("fmi2SetReal", s, t)
            if (s := dS(cS, t, h, 1)) > 1:
                raise S.fail("fmi2DoStep", s, t)
            if (s := gS(cS, vSx, nSx, p3)) > 1:
                raise S.fail("fmi2GetReal", s, t)
            if after_structure(buf, acc, lengths, i, L):
                self._attend(acc, energy, lengths, i)
                if not acc[:, _ACTIVE].any():
                    break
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
            if after_specimen(buf, acc, EX, i - base, compare, lim, i, L):
                self._attend(acc, energy, lengths, i)
                if not acc[:, _ACTIVE].any():
                    break
            ag_slot[:] = AG[i - base]

    def _attend(self, acc, energy, lengths, i) -> None:
        """The rare per-lane events the compiled bookkeeping flagged."""
        for lane in np.flatnonzero(acc[:, _FLAG]):
            flag = acc[lane, _FLAG]
            acc[lane, _FLAG] = 0.0
            if flag == _NAN_X:
                (a,) = self.structure.get(f"acceleration_{lane}")
                if not math.isfinite(a):
                    # the structure diverged completing t_{i-1}: the native engine's
                    # instability at step i-1, whose peaks are left out
                    acc[lane, _STABLE] = 0.0
                    acc[lane, _STEPS] = i
                    acc[lane, _ACTIVE] = 0.0
                else:
                    # a finite state predicted a NaN x: step i-1 counts, and the
                    # specimen-side check then stops the lane at step i
                    _commit(acc, lane)
                    if i == lengths[lane]:
                        acc[lane, _STEPS] = lengths[lane]
                        acc[lane, _ACTIVE] = 0.0
                    else:
                        continue
            # finished now: its specimen's energy at this point is the run's
            (energy[lane],) = self.specimen.get(f"energy_state_{lane}")


class _Blocks:
    """The lanes' motions and reference displacements, a block of steps at a time.

    Row k of a block is step ``start + k`` of every lane (0 past a lane's end:
    the ground at rest), so memory stays at ``2 size L`` values whatever the
    record lengths.
    """

    size = 4096

    def __init__(self, motions, exacts, lanes):
        self.motions = motions
        self.exacts = exacts
        self.ag = np.zeros((self.size, lanes))
        self.ex = np.zeros((self.size, lanes))

    def fill(self, start: int):
        stop = start + self.size
        for target, series in ((self.ag, self.motions), (self.ex, self.exacts)):
            target[:] = 0.0
            for lane, values in enumerate(series):
                if values is not None and start < len(values):
                    part = values[start:stop]
                    target[: len(part), lane] = part
        return self.ag, self.ex, start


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
        L = self.lanes
        cosim = self.system()
        # chunks of similar record lengths: a chunk runs as long as its longest lane
        order = sorted(range(len(systems)), key=lambda k: -len(systems[k].ground_acceleration))
        for start in range(0, len(order), L):
            chunk = order[start : start + L]
            motions = [systems[k].ground_acceleration for k in chunk]
            xe = None if x_exacts is None else [x_exacts[k] for k in chunk]
            lim = None if limits is None else [limits[k] for k in chunk]
            with cosim.lock:
                cosim.configure([systems[k] for k in chunk])
                runs = cosim.run(motions, xe, lim)
            for k, r in zip(chunk, runs, strict=True):
                out[k] = RawRun({name: r[name] for name in SUMMARY_FIELDS}, None)
        return out


__all__ = ["LaneCosim", "LaneEngine", "get_lane_system"]
