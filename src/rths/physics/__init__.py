"""The physics kernels: what the FMUs bundle, what the native engine compiles.

``boucwen``
    the generalized Bouc-Wen specimen: presets, parameter packing, one step.
``integrators``
    the SDOF structure's time integrators (predict / correct).
``actuators``
    the delayed servo-hydraulic actuator models and their compensation.
``_kernel``
    the ``@kernel`` decorator: numba ``njit`` here, the identity in an FMU.

These modules import only the standard library, :mod:`rths.errors` and each
other, so that :mod:`rths.fmi.build` can copy them, with the same relative
layout, into every FMU.
"""
