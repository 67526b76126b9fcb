"""Sources of the rths co-simulation FMUs (pythonfmu slaves), not imported by rths.

Each ``rths_<name>_fmu.py`` is the slave script of one FMU. :mod:`rths.fmi.build`
copies it, together with :mod:`fmi_support` and the physics kernels of rths
(:mod:`rths.physics.integrators`, :mod:`rths.physics.actuators`,
:mod:`rths.physics.boucwen`, :mod:`rths.errors` and an identity
``physics/_kernel.py``, in the same layout as in rths), into the FMU's resources. The
kernels go into a package named after the FMU (``rths_structure_physics``,
``rths_actuator_physics``, ...) because every FMU loaded into one Python
process shares ``sys.modules``: with one common name, two FMUs of different
rths versions would silently run the same code (PythonFMU issue #228).

The scripts import their physics package by that bundled name, so they only
run inside a built FMU (or a staging directory prepared by :mod:`rths.fmi.build`);
this package exists so that an installed rths carries the sources.
"""
