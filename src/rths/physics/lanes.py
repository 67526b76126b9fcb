"""Lane loops: L independent systems advanced by the very same per-step kernels.

A lane FMU (``Structure-L64.fmu``, ...; :mod:`rths.fmi.lanemaster`) carries L
independent substructures. Its ``doStep`` calls one of the loops below, which
run the single-system kernels (:func:`~rths.physics.integrators.structure_predict`,
:func:`~rths.physics.actuators.actuator_step`,
:func:`~rths.physics.boucwen.specimen_step`, ...) lane after lane: a lane's
numbers are exactly those of a single-system run.

The loops are written for two kinds of containers with the same indexing
syntax: numpy arrays when :mod:`._kernel` compiles with numba (``S[l]`` a row
of a 2-D array, ``real`` a 1-D array), Python lists otherwise (``S[l]`` a
tuple, ``st[l]`` a list). ``real`` is the FMU's flat store of Real variables
indexed by value reference; ``*_off`` is the value reference of lane 0 of a
variable (a variable's lanes have consecutive references).

A lane whose physics fails (non-finite acceleration, a diverged specimen) is
*dead*: ``dead[l] = 1``, it is not stepped again and its outputs are NaN.
The FMU itself does not fail: the other lanes go on.

This module is bundled into the lane FMUs: standard library only.
"""

from __future__ import annotations

import math

from ._kernel import kernel
from .actuators import actuator_step
from .boucwen import specimen_step
from .integrators import structure_correct, structure_predict, structure_start

#: More Runge-Kutta sub-steps than this in one step: the lane has diverged
#: (the single Specimen FMU's rule).
MAX_SUBSTEPS = 1_000_000


@kernel
def structure_lane(Sl, row, r, ag, started, n):
    """Advance one lane's structure by ``n`` steps with its inputs held.

    ``row`` (x, v, a, x_old, v_star) is updated in place. Returns x at the end,
    or NaN when the acceleration became non-finite (``row`` then keeps the
    uncorrected state, from which the acceleration getter shows the culprit).
    """
    state = (row[0], row[1], row[2], row[3], row[4])
    for k in range(n):
        if started or k > 0:
            state = structure_correct(Sl, state, r, ag)
        else:
            state = structure_start(Sl, 0.0, 0.0, r, ag)
        if not abs(state[2]) < math.inf:
            return math.nan
        state = structure_predict(Sl, state)
        row[0] = state[0]
        row[1] = state[1]
        row[2] = state[2]
        row[3] = state[3]
        row[4] = state[4]
    return state[0]


@kernel
def structure_lanes(S, st, dead, real, started, ag_off, r_off, x_off, lanes, n):
    """:func:`structure_lane` for every live lane; the displacements go into ``real``.

    ``started[l]`` is 0 before lane l's first step of its run (then set to 1).
    """
    for l in range(lanes):
        if dead[l] != 0.0:
            continue
        x = structure_lane(S[l], st[l], real[r_off + l], real[ag_off + l], started[l] != 0.0, n)
        if x != x:
            dead[l] = 1.0
        real[x_off + l] = x
        started[l] = 1.0


@kernel
def actuator_lane(Al, sent, raw, counts, states, l, command, force, n):
    """Advance one lane's actuator by ``n`` steps (command and force held); returns x_m.

    ``states[l]`` is the lane's actuator state array
    (:func:`rths.physics.actuators.initial_state`); ``force`` [N] the specimen's
    force at the start of the step (read by the servo-hydraulic plant only).
    """
    count = int(counts[l])
    measured = 0.0
    for _ in range(n):
        measured, count = actuator_step(Al, sent, raw, count, states[l], command, force)
    counts[l] = count
    return measured


@kernel
def actuator_lanes(A, sent, raw, counts, lags, dead, real, c_off, m_off, f_off, lanes, n):
    """:func:`actuator_lane` for every live lane; x_m goes into ``real``.

    ``f_off`` is the value reference of lane 0's specimen force input, or -1
    when the FMU has none (the force is then 0: only the servo-hydraulic plant
    reads it).
    """
    for l in range(lanes):
        if dead[l] != 0.0:
            continue
        command = real[c_off + l]
        if not abs(command) < math.inf:
            dead[l] = 1.0
            real[m_off + l] = math.nan
            continue
        force = real[f_off + l] if f_off >= 0 else 0.0
        real[m_off + l] = actuator_lane(A[l], sent[l], raw[l], counts, lags, l, command, force, n)


@kernel
def specimen_lane(Pl, zs, eps, xms, l, xm, kind, substep, scale):
    """One specimen step of lane ``l`` to ``xm``; returns r, or NaN when it diverged."""
    if not abs(xm) < math.inf:
        return math.nan
    if kind != 0.0 and abs(xm - xms[l]) > MAX_SUBSTEPS * substep * scale:
        return math.nan
    r, z, e = specimen_step(Pl, zs[l], eps[l], xms[l], xm)
    zs[l] = z
    eps[l] = e
    xms[l] = xm
    return r


@kernel
def specimen_lanes(P, zs, eps, xms, dead, real, d_off, r_off, z_off, lanes, i_kind, i_sub, i_scale):
    """:func:`specimen_lane` for every live lane; r and z (model units) go into ``real``."""
    for l in range(lanes):
        if dead[l] != 0.0:
            continue
        Pl = P[l]
        r = specimen_lane(Pl, zs, eps, xms, l, real[d_off + l], Pl[i_kind], Pl[i_sub], Pl[i_scale])
        if r != r:
            dead[l] = 1.0
            real[r_off + l] = math.nan
            real[z_off + l] = math.nan
            continue
        real[r_off + l] = r
        real[z_off + l] = zs[l]
