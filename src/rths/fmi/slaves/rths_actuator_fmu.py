"""Actuator.fmu: the servo-hydraulic actuator between the structure and the specimen.

rths's :func:`actuators.actuator_step` (bundled as ``rths_actuator_physics``)
with a fixed step ``step_size``. The ``command`` set before
doStep(t_i -> t_{i+1}) is the command x_c,{i+1}; after the step
``measured_displacement`` is x_m,{i+1}. At initialisation the actuator is sent
the command 0 for t_0 (the structure starts at rest), as rths's native engine
does, so that ``measured_displacement`` at t_0 is the actuator's response to it.

``measured_displacement`` does not depend directly on ``command``: it is
computed in doStep.

A communication step of N whole ``step_size`` takes N internal steps with the
command held at the value set for the step (zero-order hold: the command
history then steps once per communication step); any other step is refused.
"""

from __future__ import annotations

from pythonfmu.default_experiment import DefaultExperiment
from rths_actuator_physics import fmi_support as fs
from rths_actuator_physics.physics import actuators
from rths_actuator_physics.physics.integrators import DEFAULT_DT

_step = actuators.actuator_step


class Actuator(fs.RthsSlave):
    """Delayed actuator of a real-time hybrid simulation (rths)."""

    model_name = "Actuator"
    checked_inputs = ("command",)
    author = "rths"
    description = (
        "Servo-hydraulic actuator of a real-time hybrid simulation: pure delay (linear "
        "interpolation of the command history) or first-order lag, with optional delay "
        "compensation (polynomial extrapolation or inverse model)."
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=DEFAULT_DT)
        fs.parameter(
            self,
            "delay",
            0.0,
            "s",
            "Actuator delay tau >= 0: the pure delay, or the first-order lag's time constant",
        )
        fs.string_parameter(
            self, "model", "pure-delay", "Actuator model: pure-delay or first-order-lag"
        )
        fs.string_parameter(
            self,
            "compensation",
            "none",
            "Delay compensation: none, polynomial-0 .. polynomial-3, or inverse",
        )
        fs.parameter(
            self,
            "compensation_delay",
            -1.0,
            "s",
            "Delay the compensator assumes; a negative value means: equal to delay",
        )
        fs.parameter(
            self,
            "step_size",
            DEFAULT_DT,
            "s",
            "Fixed step of the command history; the communication step must be a whole multiple of it",
        )
        fs.input(self, "command", 0.0, "m", "Command displacement x_c at the end of the step")
        fs.output(
            self,
            "measured_displacement",
            "m",
            "Displacement x_m the actuator imposes on the specimen at the end of the step",
        )
        self._A = None
        self._sent = None
        self._raw = None
        self._count = 0
        self._lag = 0.0

    # -- the physics (the FMI life cycle is fs.RthsSlave's)
    def initialise(self):
        tau_c = self.compensation_delay
        model = actuators.Actuator(
            delay=self.delay,
            model=self.model,
            compensation=self.compensation,
            compensation_delay=None if tau_c < 0.0 else tau_c,
        )
        A = actuators.pack(model, self.step_size)
        self._A = A
        # plain lists: the kernel only indexes them
        self._sent = [0.0] * actuators.history_length(A)
        self._raw = [0.0] * actuators.RAW_LENGTH
        # t_0: the structure is at rest, its history starts with the command 0
        measured, self._count, self._lag = _step(A, self._sent, self._raw, 0, 0.0, 0.0)
        self.measured_displacement = measured
        return A[actuators.A_DT]

    def step(self, current_time, n):
        command = self.command
        A, sent, raw = self._A, self._sent, self._raw
        count, lag = self._count, self._lag
        # N internal steps with the command held (zero-order hold)
        for _ in range(n):
            measured, count, lag = _step(A, sent, raw, count, lag, command)
        self._count, self._lag = count, lag
        self.measured_displacement = measured
        return True
