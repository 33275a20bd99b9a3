"""What a torque-controlled arm's driver does with each command, and what the controller does
for it: gravity left to the driver, and the torque's rate limit.

A real driver (the iiwa's FRI in torque mode, libfranka on the Panda) adds gravity compensation
from its own model to every torque command, and refuses a command whose torque changes faster
than its limit (libfranka: 1000 N·m/s). On the controller's side, :func:`add_gravity_offload`
sends the controller's torque minus its own model's G(q_k) and :class:`TorqueRateLimiter`
limits the command's rate before it is sent (as libfranka's ``franka::limitRate``), counting the
periods it had to; on the arm's side, :func:`add_driver_gravity` adds the driver's G(q) and
:class:`TorqueRateCheck` stops the run at a command over the limit.
"""

from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiagramBuilder,
    DiscreteValues,
    LeafSystem,
    OutputPort,
)
from pydrake.systems.primitives import Adder, Gain, ZeroOrderHold

from sot2_drake.core.checks import integer_at_least, per_joint, positive_scalar
from sot2_drake.systems.baselines import GravityCompensation


def add_gravity_offload(
    builder: DiagramBuilder, torque: OutputPort, estimated_state: OutputPort,
    model_plant: MultibodyPlant, model_context: Context, period: float,
) -> tuple[OutputPort, OutputPort]:
    """(``torque`` minus the model's G(q_k), G(q_k)), q_k the measured position sampled every
    ``period`` (with the controller's update): what a controller sends to a driver that adds
    gravity compensation of its own, and the gravity it leaves to it. Adds the systems
    ``model_gravity`` (G(q) of the controller's model plant), ``model_gravity_sample`` (held
    over each period) and ``gravity_left_to_driver``."""
    n = torque.size()
    gravity = builder.AddNamedSystem("model_gravity",
                                     GravityCompensation(model_plant, model_context))
    builder.Connect(estimated_state, gravity.GetInputPort("estimated_state"))
    sample = builder.AddNamedSystem("model_gravity_sample", ZeroOrderHold(period, n))
    builder.Connect(gravity.GetOutputPort("generalized_force"), sample.get_input_port())
    negate = builder.AddNamedSystem("negate_model_gravity", Gain(-1.0, n))
    builder.Connect(sample.get_output_port(), negate.get_input_port())
    sent = builder.AddNamedSystem("gravity_left_to_driver", Adder(2, n))
    builder.Connect(torque, sent.get_input_port(0))
    builder.Connect(negate.get_output_port(), sent.get_input_port(1))
    return sent.get_output_port(), sample.get_output_port()


def add_driver_gravity(
    builder: DiagramBuilder, command: OutputPort, joint_state: OutputPort,
    driver_plant: MultibodyPlant, driver_context: Context,
) -> OutputPort:
    """``command`` plus the driver's G(q) of the arm's ``joint_state`` (its own model, evaluated
    continuously: a driver's servo runs far faster than the control loop). Adds
    ``driver_gravity`` and ``driver_adds_gravity``."""
    gravity = builder.AddNamedSystem("driver_gravity",
                                     GravityCompensation(driver_plant, driver_context))
    builder.Connect(joint_state, gravity.GetInputPort("estimated_state"))
    total = builder.AddNamedSystem("driver_adds_gravity", Adder(2, command.size()))
    builder.Connect(command, total.get_input_port(0))
    builder.Connect(gravity.GetOutputPort("generalized_force"), total.get_input_port(1))
    return total.get_output_port()


def _declare_rate_limited(system: LeafSystem, num_joints: int,
                          rate_limit: Sequence[float] | float, period: float,
                          extra_state: int) -> int:
    """The checked limits and period, the ``generalized_force`` input, a state of n +
    ``extra_state`` entries and the periodic update ``system._update`` of a rate system;
    returns n."""
    n = integer_at_least("num_joints", num_joints, 1)
    system.rate_limit = per_joint("torque_rate_limit", rate_limit, n, bound="positive")
    system.period = positive_scalar("period", period)
    system._input = system.DeclareVectorInputPort("generalized_force", n)
    system._state = system.DeclareDiscreteState(n + extra_state)
    system.DeclarePeriodicDiscreteUpdateEvent(system.period, 0.0, system._update)
    return n


class TorqueRateLimiter(LeafSystem):
    """The command τ limited to change by at most r_i·h per period: y_k = clip(τ_k, y_{k−1} −
    r h, y_{k−1} + r h), as libfranka's ``franka::limitRate`` does before sending (the first
    command is not limited). ``limited_periods`` counts the periods in which it clipped a joint;
    ``limited`` is 1 while the command it passes now is clipped (for a learning compensator's
    anti-windup), else 0.

    ``generalized_force`` is direct feedthrough of the (held) command: no delay is added.

    .. pydrake_system::

        name: TorqueRateLimiter
        input_ports:
        - generalized_force
        output_ports:
        - generalized_force
        - limited_periods
        - limited
    """

    def __init__(self, num_joints: int, rate_limit: Sequence[float] | float,
                 period: float) -> None:
        super().__init__()
        # [started, y_{k−1} (n), limited periods]
        n = _declare_rate_limited(self, num_joints, rate_limit, period, extra_state=2)
        self._step = self.rate_limit * self.period
        self.DeclareVectorOutputPort("generalized_force", n, self._limited)
        self.DeclareVectorOutputPort("limited_periods", 1, self._count,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("limited", 1, self._flag)

    def _clip(self, context: Context) -> tuple[np.ndarray, bool]:
        torque = self._input.Eval(context)
        state = context.get_discrete_state(self._state).get_value()
        if state[0] == 0.0:
            return torque, False
        last = state[1:-1]
        clipped = np.clip(torque, last - self._step, last + self._step)
        return clipped, bool(np.any(clipped != torque))

    def _limited(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._clip(context)[0])

    def _flag(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, 1.0 if self._clip(context)[1] else 0.0)

    def _count(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, context.get_discrete_state(self._state).get_value()[-1])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """At t_k: y_{k−1} (the output held over the period that ends) becomes the last."""
        held, clipped = self._clip(context)
        state = context.get_discrete_state(self._state).get_value()
        started = state[0] == 1.0 or context.get_time() > 0.0
        count = state[-1] + (1.0 if clipped else 0.0)
        discrete_state.set_value(self._state, np.concatenate(
            ([1.0 if started else 0.0], held, [count])))


class TorqueRateCheck(LeafSystem):
    """The driver's check of each command it receives: a torque change faster than r_i on any
    joint between two consecutive commands stops the run with the joint, the rate and the time
    (the driver rejects the command: libfranka's "torque rate limit violation"). A period in
    which no command arrives (all zero: an outage) is not compared.

    .. pydrake_system::

        name: TorqueRateCheck
        input_ports:
        - generalized_force
    """

    def __init__(self, num_joints: int, rate_limit: Sequence[float] | float,
                 period: float) -> None:
        super().__init__()
        # [have a previous command, τ_{k−1} (n)]
        _declare_rate_limited(self, num_joints, rate_limit, period, extra_state=1)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        torque = self._input.Eval(context)  # the command applied over the period that ends
        state = context.get_discrete_state(self._state).get_value()
        arrived = bool(np.any(torque)) and context.get_time() > 0.0
        if arrived and state[0] == 1.0:
            previous = state[1:]
            rate = np.abs(torque - previous) / self.period
            # a limited command is last ± r·h to within the rounding of that sum
            slack = 4.0 * np.finfo(float).eps * (np.abs(torque) + np.abs(previous)) / self.period
            over = np.flatnonzero(rate > self.rate_limit + slack)
            if over.size:
                i = int(over[0])
                raise RuntimeError(
                    f"the driver rejected the command of t = "
                    f"{context.get_time() - self.period:.4f} s: joint {i + 1}'s torque "
                    f"changed at {rate[i]:.4g} N·m/s, above driver.torque_rate_limit "
                    f"{self.rate_limit[i]:.6g} N·m/s (driver.limit_rate: true limits the "
                    f"command before it is sent)")
        discrete_state.set_value(self._state, np.concatenate(
            ([1.0 if arrived else 0.0], torque)))
