"""FMI 2.0 co-simulation: the FMUs, their master, the FMU engine, SSP export.

``slaves/``
    the pythonfmu slave sources bundled into the FMUs.
``build``
    building (and caching) the FMUs.
``ssp``
    SSP 1.0 export of the coupled system.
``instance``
    one FMU instance over fmpy: extraction, logging, release at exit.
``master``
    the co-simulation master: the step loop, Jacobi / Gauss-Seidel coupling.
``engine``
    the FMU engine behind ``engine="fmu"``: System -> FMU parameters.
``lanefmus``
    building (and caching) the lane FMUs: L systems per FMU instance.
``lanemaster``
    the lane master: ``LaneCosim`` (jobs, restarts) and ``LaneEngine``.
"""
