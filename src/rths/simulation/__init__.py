"""One simulation: the typed system, the engines that run it, the critical delay.

``system``
    :class:`~rths.simulation.system.System`, the structure + specimen +
    actuator + motion that both engines run.
``run``
    :func:`~rths.simulation.run.prepare`, :func:`~rths.simulation.run.simulate`,
    ``PreparedRun``, ``RunSummary``: the user API of one run.
``native``
    the native (numba) engine.
``engines``
    the one registry of engine names (``native``, ``fmu``).
``criticaldelay``
    the delay at which the MAX error reaches a target.
"""
