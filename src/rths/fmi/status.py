"""FMI status values the master's loops and the FMI 3.0 shims share.

A module of its own so that :mod:`rths.fmi.instance` (which loads FMUs) and
:mod:`rths.fmi.compiled` (the numba intrinsics and FMI 3.0 shims, which
:mod:`rths.fmi.instance` binds) both read them without importing each other.
"""

from __future__ import annotations

#: FMI 2.0 status names by value (``fmi2OK`` ... ``fmi2Pending``).
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
#: What an FMI 3.0 instance's ``do_step`` returns when fmi3DoStep set
#: terminateSimulation (STEP_ENDED) or earlyReturn (STEP_ENDED + 1) with an ok
#: status (no FMI status value).
STEP_ENDED = 16
#: The flag of fmi3DoStep behind each of those values.
ENDED_BY = {STEP_ENDED: "terminateSimulation", STEP_ENDED + 1: "earlyReturn"}

__all__ = ["ENDED_BY", "STATUS", "STEP_ENDED"]
