"""Study files: load, validate and expand a TOML study into tasks.

A *study* is the cartesian product of ground motions, scalings, natural
frequencies, specimen presets, strengths, damping ratios and actuators. Each
point of the product is a :class:`Task`: one exact run and the critical-delay
search for every MAX-error target. The file format is documented with
examples in ``orchestration/README.md``; in short::

    name = "smoke"                       # optional, default: file stem
    motions = ["farfield/1,farfield/2"]  # suite specs (rths.motions.resolve_suite)
    scales = [1.0]                       # or scale_to_pga = [0.5]  [g]
    fema_normalize = false
    frequencies = [1.0]                  # [Hz]
    presets = ["none", "strength-moderate"]
    strength_ratios = [4.0]              # or yield_displacements = [0.01]  [m]
    damping = [0.02]
    mass = 1.0                           # [kg] (a scalar, not an axis)
    params = {alpha = 0.2}               # Bouc-Wen overrides of every non-linear preset
    targets = [10.0]                     # MAX-error targets [%]
    engine = "native"
    dt = 0.0009765625                    # [s] (or "1ms")
    integrator = "CR"
    max_delay = 0.05                     # [s] search bound (or "50ms")
    energy_normalisation = "model"
    probe_delays = ["5ms", "10ms"]       # MAX error recorded at these delays

    [[actuators]]
    model = "pure-delay"
    compensation = "none"
    # model = "servo-hydraulic" takes the plant's parameters as keys too
    # (a1b0, b1, b2, a3, a2, m_e, zeta_e, k_e, gain; default the vRTHS benchmark's)

Validation is strict: an unknown key, a value of the wrong type, an empty list
or a duplicate value raises :class:`rths.errors.RthsInputError` naming the file
and the key. Times accept a number of seconds or a string with a unit
(``"2ms"``, see :func:`rths.units.parse_time`).

Relative file paths in ``motions`` are relative to the study file's directory.

Task ids
--------
A task id is the first 16 hex digits of the SHA-256 of the task's inputs as
canonical JSON (:meth:`Task.inputs`): everything that determines its numbers
(the motion, and for a motion file the SHA-256 of its bytes; the scaling; the
structure; the specimen; the actuator; the integrator and step; the targets,
search bound and probe delays). The engine, the study's name and the task's
position are not inputs, so editing a study (adding a preset, say) keeps the
ids, and the finished results, of the tasks it already had.

The Bouc-Wen overrides (``params``) and the mass are hashed only when they
differ from the defaults (no overrides, 1 kg): a study that does not use them
keeps the ids it had before rths knew these keys.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from ..errors import LANES_WHY, MAX_LANES, RthsInputError, require_count, require_delay
from ..fmi.userfmu import ROLES as FMU_ROLES
from ..fmi.userfmu import UserFmu, check_map, check_params, user_fmus_inputs
from ..motions import (
    MAX_UNDERSAMPLING,
    SETS,
    Motion,
    check_steps,
    fema_normalized,
    load_motion,
    resolve_suite,
    scale_to_pga,
)
from ..motions.suites import _builtin_index
from ..physics.actuators import COMPENSATIONS, MODELS, PLANT_PARAMETERS, Actuator
from ..physics.boucwen import ENERGY_NORMALISATIONS, PARAMETER_NAMES, PRESETS, preset_parameters
from ..physics.integrators import DEFAULT_DT, INTEGRATORS, check_resolution
from ..simulation.engines import ENGINES, Engine
from ..simulation.run import PreparedRun, Specimen, prepare
from ..simulation.system import Structure, require_damping_ratio
from ..units import parse_time

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "TASK_FORMAT",
    "ActuatorSpec",
    "MotionRef",
    "MotionScaling",
    "SearchSpec",
    "SpecimenSpec",
    "Study",
    "Task",
    "load_study",
    "parse_study",
    "probe_column",
]

#: Version of the task-input layout hashed into task ids. Bump it when a change
#: of rths makes old results of the same inputs wrong, so that resumed studies
#: recompute them instead of reusing them.
TASK_FORMAT = 1

# Every top-level key a study file may have: its kind, and whether it is required.
_TOP_KEYS = {
    "name": "string",
    "description": "string",
    "motions": "list of suite specs",
    "scales": "list of numbers",
    "scale_to_pga": "list of numbers",
    "fema_normalize": "boolean",
    "frequencies": "list of numbers",
    "presets": "list of strings",
    "yield_displacements": "list of numbers",
    "strength_ratios": "list of numbers",
    "damping": "list of numbers",
    "mass": "number",
    "params": "table of Bouc-Wen parameters",
    "actuators": "list of tables",
    "targets": "list of numbers",
    "engine": "string",
    "dt": "time",
    "integrator": "string",
    "max_delay": "time",
    "energy_normalisation": "string",
    "probe_delays": "list of times",
    "search_grid": "list of times",
    "rtol": "number",
    "fmus": "tables [fmus.actuator], [fmus.structure], [fmus.specimen] of user FMUs",
    "lanes": "whole number >= 1",
}
_FMU_KEYS = ("file", "map", "parameters", "exact_parameters")
_ACTUATOR_KEYS = ("model", "compensation", "compensation_delay", *PLANT_PARAMETERS)

_DEFAULT_DAMPING = 0.02
_DEFAULT_TARGET_PCT = 10.0
_DEFAULT_MAX_DELAY = 0.05
_DEFAULT_MASS = 1.0


# --------------------------------------------------------------------------
# Data types
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class ActuatorSpec:
    """An actuator of a study: model and compensation; the delay is searched.

    Attributes
    ----------
    model : str
        One of :data:`rths.physics.actuators.MODELS`.
    compensation : str
        One of :data:`rths.physics.actuators.COMPENSATIONS`.
    compensation_delay : float or None
        tau_c [s] the compensator assumes; None means it tracks the actuator's
        delay (perfectly tuned compensation).
    plant : tuple of (name, value)
        Servo-hydraulic plant parameters given by the study (the others keep
        the benchmark's nominal values), sorted by name.
    """

    model: str = "pure-delay"
    compensation: str = "none"
    compensation_delay: float | None = None
    plant: tuple[tuple[str, float], ...] = ()

    def actuator(self, delay: float = 0.0) -> Actuator:
        """The :class:`rths.physics.actuators.Actuator` with ``delay`` [s]."""
        return Actuator(
            delay, self.model, self.compensation, self.compensation_delay, **dict(self.plant)
        )

    @property
    def label(self) -> str:
        """``pure-delay``, ``pure-delay+inverse``, ``...+inverse@2ms`` (fixed tau_c)."""
        label = self.actuator().label
        if self.compensation_delay is not None:
            label += f"@{self.compensation_delay * 1e3:g}ms"
        if self.plant:
            label += "[" + ",".join(f"{k}={v:g}" for k, v in self.plant) + "]"
        return label


@dataclass(frozen=True)
class MotionRef:
    """A ground motion of a study, as resolved when the study is loaded.

    Attributes
    ----------
    spec : str
        What :func:`rths.motions.load_motion` loads: a built-in ID or an
        absolute file path.
    record_id : str
        The ID reported in the results: the built-in ID, or the file path
        relative to the study file's directory.
    record : int
        Record number: FEMA P695 record number for built-ins; for files the
        1-based position among the study's motion files (so that every file
        is its own cluster in :func:`rths.stats.cluster_keys`).
    component : str or None
        ``a``/``b`` for built-ins, None for files.
    sha256 : str or None
        SHA-256 of a file's bytes (None for built-ins): a task's id changes
        when its record file does.
    """

    spec: str
    record_id: str
    record: int
    component: str | None
    sha256: str | None


@dataclass(frozen=True)
class MotionScaling:
    """How a task scales its ground motion.

    The record is first FEMA P695 normalised (``fema_normalize``), then
    scaled by ``scale`` or to the PGA ``scale_to_pga_g``; exactly one of
    these two is set.

    Attributes
    ----------
    scale : float or None
        Factor applied to the record [-] (None with ``scale_to_pga_g``).
    scale_to_pga_g : float or None
        Target PGA [g] (None with ``scale``).
    fema_normalize : bool
        Apply the record's FEMA P695 normalisation factor first.
    """

    scale: float | None = 1.0
    scale_to_pga_g: float | None = None
    fema_normalize: bool = False

    def apply(self, motion: Motion) -> Motion:
        """``motion`` scaled as this says (the record as loaded when nothing is to do)."""
        m = fema_normalized(motion) if self.fema_normalize else motion
        if self.scale_to_pga_g is not None:
            return scale_to_pga(m, self.scale_to_pga_g)
        if self.scale is not None and self.scale != 1.0:
            return m.scaled(self.scale)
        return m


@dataclass(frozen=True)
class SpecimenSpec:
    """The specimen a task asks for: preset, overrides and strength.

    Its u_y is resolved against the motion only when the task is prepared
    (:meth:`Task.prepare`), so a spec is what a study file says, not yet a
    :class:`rths.simulation.system.ResolvedSpecimen`.

    Attributes
    ----------
    preset : str
        One of :data:`rths.physics.boucwen.PRESETS`.
    params : tuple of (str, float)
        Bouc-Wen overrides in the order of :data:`rths.physics.boucwen.PARAMETER_NAMES`
        (empty for ``linear``); a tuple, so that a task stays hashable.
    yield_displacement : float or None
        u_y [m] given by the study (None with ``strength_ratio``).
    strength_ratio : float or None
        R [-] given by the study (None with ``yield_displacement``).
    energy_normalisation : {"model", "dimensionless"}
    """

    preset: str
    params: tuple[tuple[str, float], ...] = ()
    yield_displacement: float | None = None
    strength_ratio: float | None = None
    energy_normalisation: str = "model"

    @property
    def overrides(self) -> dict[str, float]:
        """The Bouc-Wen overrides as a dict (empty for ``linear``)."""
        return dict(self.params)

    def specimen(self) -> Specimen:
        """The :class:`rths.simulation.Specimen` this asks for."""
        return Specimen(
            preset=self.preset,
            overrides=self.overrides,
            yield_displacement=self.yield_displacement,
            strength_ratio=self.strength_ratio,
            energy_normalisation=self.energy_normalisation,
        )


@dataclass(frozen=True)
class SearchSpec:
    """The critical-delay search of a task (:func:`rths.simulation.criticaldelay.find_critical_delays`).

    Attributes
    ----------
    targets_pct : tuple of float
        MAX-error targets [%].
    max_delay : float
        Search bound [s].
    probe_delays : tuple of float
        Delays [s] at which the MAX error (and ductility) is recorded.
    grid : tuple of float or None
        Bracketing grid [s] (None: the search's default).
    rtol : float or None
        Relative tolerance on the critical delay (None: the search's default).
    """

    targets_pct: tuple[float, ...]
    max_delay: float
    probe_delays: tuple[float, ...] = ()
    grid: tuple[float, ...] | None = None
    rtol: float | None = None

    def options(self) -> dict[str, Any]:
        """The optional keyword arguments of ``find_critical_delays`` this sets."""
        kwargs: dict[str, Any] = {}
        if self.grid is not None:
            kwargs["grid"] = self.grid
        if self.rtol is not None:
            kwargs["rtol"] = self.rtol
        return kwargs


def _alias(part: str, name: str) -> property:
    """A read-only shorthand ``task.<name>`` for ``task.<part>.<name>``."""
    return property(
        lambda self: getattr(getattr(self, part), name),
        doc=f"Shorthand for ``{part}.{name}``.",
    )


@dataclass(frozen=True)
class Task:
    """One point of a study: a motion through one configuration, all targets.

    A task composes typed parts: the motion (:class:`MotionRef`) and how it
    is scaled (:class:`MotionScaling`), the structure
    (:class:`rths.simulation.system.Structure`), the specimen asked for
    (:class:`SpecimenSpec`), the actuator (:class:`ActuatorSpec`), the
    integrator and step, and the search (:class:`SearchSpec`).
    :meth:`prepare` is the one way to build its run; the flat names of older
    versions (``task.natural_frequency``, ``task.targets_pct``, ...) remain
    as read-only shorthands for the parts' attributes.

    Lengths in m, times in s, frequencies in Hz, MAX-error targets in %.
    """

    index: int
    study: str
    motion: MotionRef
    scaling: MotionScaling
    structure: Structure
    specimen: SpecimenSpec
    actuator: ActuatorSpec
    integrator: str
    dt: float
    search: SearchSpec
    engine: str
    fmus: tuple[UserFmu, ...] = ()

    scale = _alias("scaling", "scale")
    scale_to_pga_g = _alias("scaling", "scale_to_pga_g")
    fema_normalize = _alias("scaling", "fema_normalize")
    natural_frequency = _alias("structure", "natural_frequency")
    damping_ratio = _alias("structure", "damping_ratio")
    mass = _alias("structure", "mass")
    preset = _alias("specimen", "preset")
    params = _alias("specimen", "params")
    overrides = _alias("specimen", "overrides")
    yield_displacement = _alias("specimen", "yield_displacement")
    strength_ratio = _alias("specimen", "strength_ratio")
    energy_normalisation = _alias("specimen", "energy_normalisation")
    targets_pct = _alias("search", "targets_pct")
    max_delay = _alias("search", "max_delay")
    probe_delays = _alias("search", "probe_delays")
    search_grid = _alias("search", "grid")
    rtol = _alias("search", "rtol")

    @cached_property
    def task_id(self) -> str:
        """The hash of :meth:`inputs` (:func:`task_id`)."""
        return task_id(self.inputs())

    def inputs(self) -> dict[str, Any]:
        """The inputs that determine the task's numbers (what its id hashes).

        Built-ins are named by their ID; files by their content (plus the
        name shown in the results), so that moving a study with its records
        keeps its ids but editing a record file does not reuse stale results.
        """
        m, sc, st, sp, a, se = (
            self.motion,
            self.scaling,
            self.structure,
            self.specimen,
            self.actuator,
            self.search,
        )
        inputs = {
            "format": TASK_FORMAT,
            "motion": m.record_id if m.sha256 is None else m.sha256,
            "record_id": m.record_id,
            "scale": sc.scale,
            "scale_to_pga_g": sc.scale_to_pga_g,
            "fema_normalize": bool(sc.fema_normalize),
            "natural_frequency": st.natural_frequency,
            "damping_ratio": st.damping_ratio,
            "preset": sp.preset,
            "yield_displacement": sp.yield_displacement,
            "strength_ratio": sp.strength_ratio,
            "actuator": {
                "model": a.model,
                "compensation": a.compensation,
                "compensation_delay": a.compensation_delay,
            },
            "energy_normalisation": sp.energy_normalisation,
            "integrator": self.integrator,
            "dt": self.dt,
            "targets_pct": list(se.targets_pct),
            "max_delay": se.max_delay,
            "probe_delays": list(se.probe_delays),
            "search_grid": None if se.grid is None else list(se.grid),
            "rtol": se.rtol,
        }
        # Keys added after TASK_FORMAT 1: hashed only when they differ from the
        # default, so that the tasks of studies that do not use them keep their
        # ids (and their finished results) instead of being recomputed.
        if sp.params:
            inputs["params"] = dict(sp.params)
        if st.mass != _DEFAULT_MASS:
            inputs["mass"] = st.mass
        if a.model == "servo-hydraulic":
            # every plant value, so that a change of the nominal values changes the id
            inputs["actuator"]["plant"] = a.actuator().plant_parameters
        # user FMUs: their content (SHA-256), map and parameters, never their path
        if self.fmus:
            inputs["fmus"] = user_fmus_inputs(self.user_fmus)
        return inputs

    @property
    def user_fmus(self) -> dict[str, UserFmu]:
        """``{role: UserFmu}`` of the task's user FMUs (empty without)."""
        return {u.role: u for u in self.fmus}

    def load_motion(self, load: Callable[[str], Motion] = load_motion) -> tuple[Motion, Motion]:
        """The task's motion: (as loaded, scaled as the task says).

        Parameters
        ----------
        load : callable
            Loads a motion from :attr:`MotionRef.spec` (default
            :func:`rths.motions.load_motion`; a study's workers pass a cached one).
        """
        loaded = load(self.motion.spec)
        return loaded, self.scaling.apply(loaded)

    def prepare(
        self, engine: str | Engine | None = None, motion: Motion | None = None
    ) -> PreparedRun:
        """The task's run, ready for the search: u_y resolved, exact run computed.

        Parameters
        ----------
        engine : str or Engine, optional
            Engine name or instance (default: the task's :attr:`engine`).
        motion : Motion, optional
            The scaled motion if already loaded (the second item of
            :meth:`load_motion`); loaded otherwise.

        Raises
        ------
        RthsInputError
            A motion that cannot be loaded, a specimen that cannot be
            resolved, an exact run that diverges.
        """
        if motion is None:
            _, motion = self.load_motion()
        if engine is None and self.fmus:
            from ..fmi.engine import FmuEngine  # lazy: fmpy only with FMUs

            engine = FmuEngine(user=self.user_fmus)
        return prepare(
            motion.resampled(self.dt).acceleration,
            self.dt,
            self.structure,
            self.specimen.specimen(),
            self.integrator,
            self.engine if engine is None else engine,
        )


@dataclass(frozen=True)
class Study:
    """A validated study file.

    Attributes mirror the file's keys with defaults filled in; times in s,
    lengths in m, PGA in g, targets in %, mass in kg. ``motions`` holds the
    resolved motions (duplicates across suites removed, first occurrence kept).
    ``params`` holds the Bouc-Wen overrides as ``(name, value)`` pairs in the
    order of :data:`rths.physics.boucwen.PARAMETER_NAMES`, ``lambda`` spelt ``lambda_``.
    """

    path: Path
    text: str
    name: str
    description: str
    suites: tuple[str, ...]
    motions: tuple[MotionRef, ...]
    scales: tuple[float, ...] | None
    scale_to_pga: tuple[float, ...] | None
    fema_normalize: bool
    frequencies: tuple[float, ...]
    presets: tuple[str, ...]
    yield_displacements: tuple[float, ...] | None
    strength_ratios: tuple[float, ...] | None
    damping: tuple[float, ...]
    actuators: tuple[ActuatorSpec, ...]
    targets: tuple[float, ...]
    engine: str
    dt: float
    integrator: str
    max_delay: float
    energy_normalisation: str
    probe_delays: tuple[float, ...]
    search_grid: tuple[float, ...] | None
    rtol: float | None
    params: tuple[tuple[str, float], ...] = ()
    mass: float = _DEFAULT_MASS
    fmus: tuple[UserFmu, ...] = ()
    #: systems per lane FMU call on the fmu engine (None: the default,
    #: :func:`rths.batch.lanes.resolve_lanes`); 1 = the single-system FMUs
    lanes: int | None = None
    #: whether the file says ``engine`` (else :attr:`engine` is the API's default,
    #: native, and ``rths study`` chooses its own: :data:`rths.cli.study.DEFAULT_ENGINE`)
    engine_given: bool = field(default=True, compare=False)
    _tasks: list[Task] = field(default_factory=list, repr=False, compare=False)

    @property
    def axes(self) -> dict[str, int]:
        """Length of every axis of the product, in :meth:`tasks` order (motions last)."""
        strengths = self.yield_displacements or self.strength_ratios or (None,)
        scalings = self.scale_to_pga or self.scales or (1.0,)
        return {
            "actuators": len(self.actuators),
            "presets": len(self.presets),
            "frequencies": len(self.frequencies),
            "damping": len(self.damping),
            "strengths": len(strengths),
            "scalings": len(scalings),
            "motions": len(self.motions),
        }

    @property
    def task_count(self) -> int:
        """Number of tasks, counted without expanding them (``len(self.tasks())``)."""
        return math.prod(self.axes.values())

    def tasks(self, engine: str | None = None) -> list[Task]:
        """Expand the study into its tasks, in a fixed order.

        The order (the order of the rows of ``results.parquet``) is the
        nested loop actuators > presets > frequencies > damping > strengths >
        scalings > motions, motions innermost: each configuration's records
        are consecutive.

        Parameters
        ----------
        engine : {"native", "fmu"}, optional
            Engine the tasks run on (default: the study's). Not part of the ids.
        """
        engine = self.engine if engine is None else _check_engine(engine, "--engine")
        if self.fmus and engine != "fmu":
            roles = ", ".join(u.role for u in self.fmus)
            raise RthsInputError(
                f"the native engine cannot run the study's user FMUs ({roles}): user FMUs run "
                "on the FMU engine; use --engine fmu"
            )
        if self._tasks and self._tasks[0].engine == engine:
            return list(self._tasks)
        if self.yield_displacements is not None:
            strengths = [(u, None) for u in self.yield_displacements]
        elif self.strength_ratios is not None:
            strengths = [(None, r) for r in self.strength_ratios]
        else:
            strengths = [(None, None)]
        if self.scale_to_pga is not None:
            scalings = [(None, p) for p in self.scale_to_pga]
        else:
            scalings = [(s, None) for s in (self.scales or (1.0,))]
        tasks = []
        product = itertools.product(
            self.actuators,
            self.presets,
            self.frequencies,
            self.damping,
            strengths,
            scalings,
            self.motions,
        )
        for index, (act, preset, freq, zeta, (uy, ratio), (scale, pga), motion) in enumerate(
            product
        ):
            # The linear specimen has no Bouc-Wen parameters: its tasks run (and
            # are identified) without the overrides, whatever ``params`` says.
            params = () if PRESETS[preset] is None else self.params
            tasks.append(
                Task(
                    index=index,
                    study=self.name,
                    motion=motion,
                    scaling=MotionScaling(scale, pga, self.fema_normalize),
                    structure=Structure(freq, zeta, self.mass),
                    specimen=SpecimenSpec(preset, params, uy, ratio, self.energy_normalisation),
                    actuator=act,
                    integrator=self.integrator,
                    dt=self.dt,
                    search=SearchSpec(
                        self.targets, self.max_delay, self.probe_delays, self.search_grid, self.rtol
                    ),
                    engine=engine,
                    fmus=self.fmus,
                )
            )
        self._tasks[:] = tasks
        return list(tasks)

    @property
    def digest(self) -> str:
        """SHA-256 of the ordered task ids: the study's identity.

        Comments, formatting and key order of the file do not change it;
        anything that changes a task's inputs, or the set or order of tasks, does.
        """
        h = hashlib.sha256()
        # ids do not depend on the engine: reuse whichever expansion is cached
        for t in self._tasks or self.tasks():
            h.update(t.task_id.encode("ascii"))
        return h.hexdigest()


# --------------------------------------------------------------------------
# Task inputs and ids
# --------------------------------------------------------------------------
def task_id(inputs: dict[str, Any]) -> str:
    """First 16 hex digits of the SHA-256 of ``inputs`` as canonical JSON.

    Floats are written by ``repr`` (shortest round-trip form), so equal values
    always give equal ids; 64 bits make a collision within a study of a
    million tasks a ~1e-8 event.
    """
    text = json.dumps(inputs, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def probe_column(delay: float) -> str:
    """Results column of the MAX error at a probe delay [s]: ``max_error_pct_at_5ms``.

    The delay is written in ms with ``%g``; a decimal point becomes ``p``
    (2.5 ms -> ``max_error_pct_at_2p5ms``) so that the name is a plain identifier.
    """
    return f"max_error_pct_at_{delay * 1e3:g}ms".replace(".", "p").replace("-", "m")


def probe_ductility_column(delay: float) -> str:
    """Results column of the ductility demand of the delayed run at a probe delay [s].

    ``ductility_at_5ms``: the peak displacement of the run with that delay over
    u_y, the ductility a laboratory observes after its test (the seed's
    Table 4 rows). Named like :func:`probe_column`.
    """
    return f"ductility_at_{delay * 1e3:g}ms".replace(".", "p").replace("-", "m")


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------
class _Checker:
    """Type and value checks whose errors name the study file and the key."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, message: str) -> RthsInputError:
        return RthsInputError(f"{self.path}: {key}: {message}")

    @staticmethod
    def _is_number(value: Any) -> bool:
        # TOML booleans are Python bools, which are ints: refuse them as numbers.
        return isinstance(value, (int, float)) and not isinstance(value, bool)

    def number(
        self, key: str, value: Any, *, minimum: float | None = None, strict: bool = True
    ) -> float:
        if not self._is_number(value):
            raise self.fail(key, f"must be a number, got {_show(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(key, f"must be finite, got {value!r}")
        if minimum is not None and (x <= minimum if strict else x < minimum):
            raise self.fail(key, f"must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
        return x

    def time(self, key: str, value: Any, *, allow_zero: bool = False) -> float:
        if not (self._is_number(value) or isinstance(value, str)):
            raise self.fail(
                key, f"must be a time (seconds, or a string like '2ms'), got {_show(value)}"
            )
        try:
            x = parse_time(value, key)
        except RthsInputError as exc:
            raise self.fail(key, str(exc)) from None
        if x < 0.0 or (x == 0.0 and not allow_zero):
            raise self.fail(key, f"must be {'>=' if allow_zero else '>'} 0 s, got {value!r}")
        return x

    def delay(self, key: str, value: Any, *, allow_zero: bool = False) -> float:
        """A time that is a delay: also at most :data:`rths.errors.MAX_DELAY`."""
        x = self.time(key, value, allow_zero=allow_zero)
        try:
            return require_delay(key, x)
        except RthsInputError as exc:
            raise self.fail(key, str(exc)) from None

    def string(self, key: str, value: Any, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"must be a string, got {_show(value)}")
        if choices is not None and value not in choices:
            raise self.fail(key, f"unknown value {value!r}; known: {', '.join(choices)}")
        return value

    def boolean(self, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"must be true or false, got {_show(value)}")
        return value

    def array(self, key: str, value: Any, example: str) -> list:
        if not isinstance(value, list):
            raise self.fail(key, f"must be a list, e.g. {key} = {example}; got {_show(value)}")
        if not value:
            raise self.fail(key, "must not be empty")
        return value

    def unique(self, key: str, values: Sequence[Any]) -> tuple:
        seen: set = set()
        for v in values:
            k = json.dumps(v, sort_keys=True, default=repr) if isinstance(v, dict) else v
            if k in seen:
                raise self.fail(key, f"duplicate value {v!r}")
            seen.add(k)
        return tuple(values)

    def numbers(
        self, key: str, value: Any, example: str, minimum: float | None, strict: bool = True
    ) -> tuple[float, ...]:
        items = self.array(key, value, example)
        out = [
            self.number(f"{key}[{i}]", v, minimum=minimum, strict=strict)
            for i, v in enumerate(items)
        ]
        return self.unique(key, out)

    def delays(
        self, key: str, value: Any, example: str, *, allow_zero: bool = False
    ) -> tuple[float, ...]:
        items = self.array(key, value, example)
        return self.unique(
            key,
            [self.delay(f"{key}[{i}]", v, allow_zero=allow_zero) for i, v in enumerate(items)],
        )


def _show(value: Any) -> str:
    kind = {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "a table",
    }.get(type(value), type(value).__name__)
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{kind} ({text})"


def _check_engine(value: str, key: str) -> str:
    if value not in ENGINES:
        raise RthsInputError(f"{key}: unknown engine {value!r}; known: {', '.join(ENGINES)}")
    return value


def _is_builtin_item(item: str) -> bool:
    return item in SETS or any(item.startswith(f"{s}/") for s in SETS)


def _resolve_motions(check: _Checker, suites: Sequence[str], base: Path) -> tuple[MotionRef, ...]:
    """Resolve the suite specs into motions, relative paths against ``base``."""
    refs: dict[str, MotionRef] = {}
    n_files = 0
    for i, suite in enumerate(suites):
        key = f"motions[{i}]"
        items = [s.strip() for s in suite.split(",") if s.strip()]
        if not items:
            raise check.fail(key, "empty suite specification")
        # A study must not depend on the directory it is run from: file items
        # are relative to the study file, built-in IDs are kept as they are.
        spec = ",".join(
            item
            if _is_builtin_item(item) and not (base / item).exists()
            else str(item if Path(item).is_absolute() else base / item)
            for item in items
        )
        try:
            resolved = resolve_suite(spec)
        except RthsInputError as exc:
            raise check.fail(key, str(exc)) from None
        for motion in resolved:
            if motion in refs:
                continue
            parts = motion.split("/")
            if _is_builtin_item(motion) and len(parts) == 3 and not Path(motion).exists():
                refs[motion] = MotionRef(motion, motion, int(parts[1]), parts[2], None)
                continue
            path = Path(motion).resolve()
            try:
                digest = hashlib.sha256(path.read_bytes()).hexdigest()
            except OSError as exc:
                raise check.fail(key, f"cannot read {path}: {exc.strerror}") from None
            try:
                shown = Path(os.path.relpath(path, base)).as_posix()
            except ValueError:  # Windows, another drive
                shown = path.as_posix()
            n_files += 1
            refs[motion] = MotionRef(str(path), shown, n_files, None, digest)
    return tuple(refs.values())


def _parse_params(
    check: _Checker, value: Any, presets: Sequence[str]
) -> tuple[tuple[str, float], ...]:
    """Validate the ``params`` table against every non-linear preset of the study.

    Returns the overrides as ``(name, value)`` pairs in the order of
    :data:`rths.physics.boucwen.PARAMETER_NAMES` (``lambda`` becomes ``lambda_``), so
    that the key order of the file does not change the task ids.
    """
    if not isinstance(value, dict):
        raise check.fail(
            "params", f"must be a table, e.g. params = {{alpha = 0.2}}; got {_show(value)}"
        )
    values: dict[str, float] = {}
    for name, v in value.items():
        key = f"params.{name}"
        canonical = "lambda_" if name == "lambda" else name
        if canonical not in PARAMETER_NAMES:
            raise check.fail(
                key, f"unknown Bouc-Wen parameter (known: {', '.join(PARAMETER_NAMES)})"
            )
        if canonical in values:
            raise check.fail(key, "given twice (lambda and lambda_ are the same parameter)")
        values[canonical] = check.number(key, v)
    if not values:
        return ()
    nonlinear = [p for p in presets if PRESETS[p] is not None]
    if not nonlinear:
        raise check.fail("params", "the linear preset has no Bouc-Wen parameters")
    # Out-of-range values (alpha >= 1, say) would make every task of the preset
    # fail: refuse them now, naming the preset they break.
    for preset in nonlinear:
        try:
            preset_parameters(preset, values)
        except RthsInputError as exc:
            raise check.fail("params", f"with the {preset} preset: {exc}") from None
    return tuple((name, values[name]) for name in PARAMETER_NAMES if name in values)


def parse_study(text: str, path: str | Path = "<study>") -> Study:
    """Validate a study given as TOML text.

    Parameters
    ----------
    text : str
        The TOML document.
    path : str or Path
        Where it comes from: named in error messages, and the directory that
        relative motion paths are relative to.

    Returns
    -------
    Study

    Raises
    ------
    RthsInputError
        Invalid TOML, unknown keys, wrong types, empty or duplicate lists,
        out-of-range values, motions that do not resolve, keys that exclude
        each other (``scales``/``scale_to_pga``,
        ``yield_displacements``/``strength_ratios``), a non-linear preset
        without a strength, Bouc-Wen ``params`` that are unknown, out of
        range or given with only ``linear`` presets; the message names the
        file and the key.
    """
    path = Path(path)
    check = _Checker(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RthsInputError(f"{path}: invalid TOML: {exc}") from None
    unknown = [k for k in doc if k not in _TOP_KEYS]
    if unknown:
        raise check.fail(unknown[0], f"unknown key (known keys: {', '.join(_TOP_KEYS)})")

    def get(key: str) -> Any:
        return doc.get(key)

    name = check.string("name", get("name")) if "name" in doc else path.stem
    if not name.strip():
        raise check.fail("name", "must not be empty")
    description = check.string("description", get("description")) if "description" in doc else ""

    if "motions" not in doc:
        raise check.fail("motions", 'required, e.g. motions = ["farfield"]')
    suites = check.array("motions", get("motions"), '["farfield"]')
    for i, s in enumerate(suites):
        check.string(f"motions[{i}]", s)
    suites = check.unique("motions", suites)
    motions = _resolve_motions(check, suites, path.parent.resolve())

    if "scales" in doc and "scale_to_pga" in doc:
        raise check.fail("scale_to_pga", "give either scales or scale_to_pga, not both")
    scales = scale_to_pga = None
    if "scales" in doc:
        scales = check.numbers("scales", get("scales"), "[1.0]", None)
        if any(s == 0.0 for s in scales):
            raise check.fail("scales", "scale factors must be non-zero")
    if "scale_to_pga" in doc:
        scale_to_pga = check.numbers("scale_to_pga", get("scale_to_pga"), "[0.5]", 0.0)
    fema = (
        check.boolean("fema_normalize", get("fema_normalize")) if "fema_normalize" in doc else False
    )
    if fema and scale_to_pga is not None:
        raise check.fail("fema_normalize", "scale_to_pga overrides any normalisation; drop one")
    if fema:
        files = [m.record_id for m in motions if m.sha256 is not None]
        if files:
            raise check.fail(
                "fema_normalize", f"only built-in records have a FEMA factor, not {files[0]}"
            )

    if "frequencies" not in doc:
        raise check.fail("frequencies", "required, e.g. frequencies = [1.0]  # Hz")
    frequencies = check.numbers("frequencies", get("frequencies"), "[1.0]", 0.0)

    if "presets" not in doc:
        raise check.fail("presets", 'required, e.g. presets = ["none"]')
    presets_raw = check.array("presets", get("presets"), '["none"]')
    presets = check.unique(
        "presets",
        [check.string(f"presets[{i}]", p, list(PRESETS)) for i, p in enumerate(presets_raw)],
    )

    if "yield_displacements" in doc and "strength_ratios" in doc:
        raise check.fail(
            "strength_ratios", "give either yield_displacements or strength_ratios, not both"
        )
    uys = ratios = None
    if "yield_displacements" in doc:
        uys = check.numbers("yield_displacements", get("yield_displacements"), "[0.01]", 0.0)
    if "strength_ratios" in doc:
        ratios = check.numbers("strength_ratios", get("strength_ratios"), "[4.0]", 0.0)
    if uys is None and ratios is None:
        nonlinear = [p for p in presets if PRESETS[p] is not None]
        if nonlinear:
            raise check.fail(
                "strength_ratios",
                f"the {nonlinear[0]} preset needs a strength: give strength_ratios "
                "(e.g. [4.0]) or yield_displacements [m]",
            )

    damping = (
        check.numbers("damping", get("damping"), "[0.02]", 0.0, strict=False)
        if "damping" in doc
        else (_DEFAULT_DAMPING,)
    )
    for i, zeta in enumerate(damping):  # the rule of every damping ratio (below 1)
        try:
            require_damping_ratio(f"damping[{i}]", zeta)
        except RthsInputError as exc:
            raise check.fail("damping", str(exc)) from None
    mass = check.number("mass", get("mass"), minimum=0.0) if "mass" in doc else _DEFAULT_MASS
    params = _parse_params(check, get("params"), presets) if "params" in doc else ()

    actuators: tuple[ActuatorSpec, ...] = (ActuatorSpec(),)
    if "actuators" in doc:
        tables = check.array(
            "actuators", get("actuators"), '[{model = "pure-delay", compensation = "none"}]'
        )
        specs = []
        for i, table in enumerate(tables):
            key = f"actuators[{i}]"
            if not isinstance(table, dict):
                raise check.fail(key, f"must be a table, got {_show(table)}")
            bad = [k for k in table if k not in _ACTUATOR_KEYS]
            if bad:
                raise check.fail(
                    f"{key}.{bad[0]}", f"unknown key (known keys: {', '.join(_ACTUATOR_KEYS)})"
                )
            model = (
                check.string(f"{key}.model", table["model"], list(MODELS))
                if "model" in table
                else "pure-delay"
            )
            comp = (
                check.string(f"{key}.compensation", table["compensation"], COMPENSATIONS)
                if "compensation" in table
                else "none"
            )
            tau_c = (
                check.delay(
                    f"{key}.compensation_delay", table["compensation_delay"], allow_zero=True
                )
                if "compensation_delay" in table
                else None
            )
            plant = []
            for plant_name in PLANT_PARAMETERS:
                if plant_name in table:
                    if model != "servo-hydraulic":
                        raise check.fail(
                            f"{key}.{plant_name}",
                            'a plant parameter needs model = "servo-hydraulic"',
                        )
                    zero_ok = plant_name in ("a2", "zeta_e")
                    plant.append(
                        (
                            plant_name,
                            check.number(
                                f"{key}.{plant_name}",
                                table[plant_name],
                                minimum=0.0,
                                strict=not zero_ok,
                            ),
                        )
                    )
            specs.append(ActuatorSpec(model, comp, tau_c, tuple(sorted(plant))))
        actuators = check.unique("actuators", specs)

    targets = (
        check.numbers("targets", get("targets"), "[10.0]", 0.0)
        if "targets" in doc
        else (_DEFAULT_TARGET_PCT,)
    )
    dt = check.time("dt", get("dt")) if "dt" in doc else DEFAULT_DT
    fmus = _parse_fmus(check, get("fmus"), path.parent.resolve(), dt) if "fmus" in doc else ()
    # a user FMU implies the FMU engine
    default_engine = "fmu" if fmus else "native"
    engine = check.string("engine", get("engine"), ENGINES) if "engine" in doc else default_engine
    if fmus and engine != "fmu":
        raise check.fail("engine", 'user FMUs ([fmus]) run on the FMU engine: engine = "fmu"')
    lanes = None
    if "lanes" in doc:
        value = get("lanes")
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise check.fail("lanes", f"must be a whole number >= 1, got {_show(value)}")
        try:
            require_count("lanes", value, MAX_LANES, LANES_WHY)
        except RthsInputError as exc:
            raise check.fail("lanes", str(exc)) from None
        if value > 1 and engine != "fmu":
            raise check.fail("lanes", 'lanes run the FMU engine: engine = "fmu" (or lanes = 1)')
        lanes = value
    integrator = (
        check.string("integrator", get("integrator"), list(INTEGRATORS))
        if "integrator" in doc
        else "CR"
    )
    for f in frequencies:
        try:
            check_resolution(integrator, dt, f, frequency_name="frequencies", dt_name="dt")
        except RthsInputError as exc:
            raise check.fail("frequencies", str(exc)) from None
    # a step coarser than the records' is refused when the tasks resample; say
    # it now for the built-in records, whose step is known without loading them
    index = _builtin_index()
    for ref in motions:
        row = index.get(ref.spec) if ref.sha256 is None else None
        if row is not None and dt > MAX_UNDERSAMPLING * row["dt"] * (1 + 1e-9):
            raise check.fail(
                "dt",
                f"{dt:g} s under-samples {ref.spec} (record step {row['dt']:g} s): at most "
                f"{MAX_UNDERSAMPLING:g} record steps",
            )
        if row is not None:  # the bound of every run's steps, before any task
            try:
                check_steps(row["duration"], dt, "dt", ref.spec)
            except RthsInputError as exc:
                raise check.fail("dt", str(exc)) from None
    max_delay = (
        check.delay("max_delay", get("max_delay")) if "max_delay" in doc else _DEFAULT_MAX_DELAY
    )
    energy = (
        check.string("energy_normalisation", get("energy_normalisation"), ENERGY_NORMALISATIONS)
        if "energy_normalisation" in doc
        else "model"
    )
    probes: tuple[float, ...] = ()
    if "probe_delays" in doc:
        # 0 ms probes the actuator without extra delay: for a servo-hydraulic
        # actuator, the plant's own MAX error
        probes = check.delays(
            "probe_delays", get("probe_delays"), '["5ms", "10ms"]', allow_zero=True
        )
        columns = [probe_column(d) for d in probes]
        if len(set(columns)) != len(columns):
            raise check.fail("probe_delays", "two delays give the same column name (same ms value)")
    grid = None
    if "search_grid" in doc:
        grid = check.delays("search_grid", get("search_grid"), '["2ms", "5ms", "10ms", "20ms"]')
        if list(grid) != sorted(grid):
            raise check.fail("search_grid", "must be increasing")
        if grid[-1] > max_delay:
            raise check.fail("search_grid", f"goes beyond max_delay = {max_delay:g} s")
    rtol = check.number("rtol", get("rtol"), minimum=0.0) if "rtol" in doc else None

    return Study(
        path=path,
        text=text,
        name=name,
        description=description,
        suites=tuple(suites),
        motions=motions,
        scales=scales,
        scale_to_pga=scale_to_pga,
        fema_normalize=fema,
        frequencies=frequencies,
        presets=presets,
        yield_displacements=uys,
        strength_ratios=ratios,
        damping=damping,
        actuators=actuators,
        targets=targets,
        engine=engine,
        dt=dt,
        integrator=integrator,
        max_delay=max_delay,
        energy_normalisation=energy,
        probe_delays=probes,
        search_grid=grid,
        rtol=rtol,
        params=params,
        mass=mass,
        fmus=fmus,
        lanes=lanes,
        engine_given="engine" in doc or bool(fmus),
    )


def _parse_fmus(check: _Checker, value: Any, base: Path, dt: float) -> tuple[UserFmu, ...]:
    """Validate the ``[fmus.<role>]`` tables into user FMUs, checked against ``dt``.

    Each table: ``file`` (relative to the study file), ``map`` (a table
    ``rthsname = "VAR"``), ``parameters`` (a table of numbers and strings),
    ``exact_parameters`` (actuator only: the exact run uses the user's
    actuator FMU with these values instead of rths's ideal actuator).
    """
    if not isinstance(value, dict):
        raise check.fail("fmus", f"must be tables such as [fmus.actuator]; got {_show(value)}")
    out = []
    for role, table in value.items():
        key = f"fmus.{role}"
        if role not in FMU_ROLES:
            raise check.fail(key, f"unknown role (known: {', '.join(FMU_ROLES)})")
        if not isinstance(table, dict):
            raise check.fail(key, f"must be a table, got {_show(table)}")
        bad = [k for k in table if k not in _FMU_KEYS]
        if bad:
            raise check.fail(f"{key}.{bad[0]}", f"unknown key (known keys: {', '.join(_FMU_KEYS)})")
        if "file" not in table:
            raise check.fail(f"{key}.file", 'required, e.g. file = "my_actuator.fmu"')
        file = Path(check.string(f"{key}.file", table["file"]))
        file = file if file.is_absolute() else base / file
        if not file.is_file():
            raise check.fail(f"{key}.file", f"no such file {str(file)!r}")
        for sub in ("map", "parameters", "exact_parameters"):
            if sub in table and not isinstance(table[sub], dict):
                raise check.fail(f"{key}.{sub}", f"must be a table, got {_show(table[sub])}")
        if "exact_parameters" in table and role != "actuator":
            raise check.fail(
                f"{key}.exact_parameters", "only the actuator has an exact-run variant"
            )
        try:
            mapping = check_map(table.get("map", {}), f"{key}.map", role)
            params = check_params(table.get("parameters", {}), f"{key}.parameters")
            exact = (
                check_params(table["exact_parameters"], f"{key}.exact_parameters")
                if "exact_parameters" in table
                else None
            )
            out.append(UserFmu(role, file, mapping, params, exact).check(dt))
        except RthsInputError as exc:
            raise check.fail(key, str(exc)) from None
    return tuple(out)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (see :func:`parse_study`).

    Raises
    ------
    RthsInputError
        Missing or unreadable file, or any validation error.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise RthsInputError(f"study file not found: {p}") from None
    except OSError as exc:
        raise RthsInputError(f"cannot read study file {p}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RthsInputError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return parse_study(text, p)
