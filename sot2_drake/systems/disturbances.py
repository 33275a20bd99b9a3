"""The disturbances of the experiments (Section 5), built from Drake's own systems.

How the code reads the paper's disturbances: docs/equations.md, 'The experiments'.

* :class:`UniformTorqueNoise`: a joint torque ~ U[low, high] per joint, resampled every period:
  the base jitter λ(t) of (15) (scenario 5.1) and the signal interference d_s (scenario 5.2).
* :class:`ControlOutage`: "no control signal" for t < ``off_until`` (scenarios 5.3 and 5.4).
* :class:`CommandDelay` / :func:`add_command_delay`: a transport delay of N control periods
  (the "time-delayed signal" of scenario 5.4).
* :class:`MeasurementNoise`: Gaussian noise on the measured state (beyond the paper).

Every builder is a :class:`~pydrake.systems.framework.Diagram` of Drake primitives (its inner
DiagramBuilder is built into ``self``), with named ports, so it drops into a DiagramBuilder like
any Drake system. Randomness comes only from Drake's RandomSource, so
``diagram.SetRandomContext(context, RandomGenerator(seed))`` makes a run reproducible.

Timing conventions (Drake's Simulator, measured on drake 1.51): at an event time t_k the
unrestricted updates (RandomSource, an abstract ZeroOrderHold) are applied first; then every
discrete update (a controller's, DiscreteTimeDelay's) is computed from that context, so it sees
the other discrete systems' values from before t_k, i.e. held on [t_{k−1}, t_k). Updated values
hold on [t_k, t_{k+1}). A logger publishing at t_k sees the values from before every update at
t_k. Without ``SetRandomContext`` each RandomSource instance gets a different default seed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.common import RandomDistribution
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Diagram,
    DiagramBuilder,
    InputPort,
    InputPortIndex,
    OutputPort,
)
from pydrake.systems.primitives import (
    Adder,
    AffineSystem,
    ConstantValueSource,
    ConstantVectorSource,
    DiscreteTimeDelay,
    Gain,
    PassThrough,
    PortSwitch,
    RandomSource,
    ZeroOrderHold,
)

from sot2_drake.core.checks import integer_at_least, nonnegative_scalar, per_joint, positive_scalar

_LATCH_PERIOD = 1.0e9
"""Period of the outage latch's event: it fires at ``off_until`` and never again in practice."""


def check_range(low: np.ndarray, high: np.ndarray) -> None:
    """``ValueError`` unless ``low <= high`` joint by joint (the range of U[low, high])."""
    if np.any(np.asarray(low) > np.asarray(high)):
        raise ValueError(
            f"low {np.asarray(low).tolist()} must be <= high {np.asarray(high).tolist()} "
            "(joint by joint)"
        )


def _add_latched_switch(
    builder: DiagramBuilder, size: int, switch_time: float
) -> tuple[InputPort, OutputPort]:
    """A gate that outputs exactly 0 until an event at ``switch_time``, then exactly its input.

    A ``PortSwitch`` copies either a zero ``ConstantVectorSource`` or the signal; its selector
    is the abstract state of a ``ZeroOrderHold`` that starts at "zero" and latches "signal" at
    its first update, t = ``switch_time`` (its next one, which re-latches the same value, is
    :data:`_LATCH_PERIOD` later). Copying, not multiplying, makes "equal" bit-for-bit and 0 a
    true 0 whatever the input; the gate is direct feedthrough, and the event ends an integrator
    step at ``switch_time``. The latch is an unrestricted update, which Drake applies before
    the discrete updates of the same instant: those already see the signal.

    Returns the signal's input port and the gate's output port.
    """
    switch = builder.AddNamedSystem("switch", PortSwitch(size))
    off = switch.DeclareInputPort("off")
    on = switch.DeclareInputPort("on")
    zeros = builder.AddNamedSystem("zeros", ConstantVectorSource(np.zeros(size)))
    builder.Connect(zeros.get_output_port(), off)
    select_on = builder.AddNamedSystem(
        "select_on", ConstantValueSource(AbstractValue.Make(InputPortIndex(on.get_index())))
    )
    latch = builder.AddNamedSystem(
        "latch",
        ZeroOrderHold(
            _LATCH_PERIOD,
            AbstractValue.Make(InputPortIndex(off.get_index())),
            offset_sec=switch_time,
        ),
    )
    builder.Connect(select_on.get_output_port(), latch.get_input_port())
    builder.Connect(latch.get_output_port(), switch.get_port_selector_input_port())
    return on, switch.get_output_port()


class UniformTorqueNoise(Diagram):
    """A joint torque ``sign`` · u with u ~ U[low, high] per joint, resampled every ``period``.

    Section 5 (docs/equations.md, 'The experiments'): the base jitter λ(t) of (15), "a
    time-varying random matrix of [0, 10]" (scenario 5.1), wired to the plant's
    ``applied_generalized_force``, and the signal interference d_s(t) (scenario 5.2), added to
    the controller's torque. λ stands on the left of (15), H q̈ + C q̇ + G + F + λ = τ, so the
    force it applies is −λ: ``sign = -1``.

    Built from a ``RandomSource`` (kUniform, which draws U[0, 1)) and an ``AffineSystem``
    y = sign·(high − low)·w + sign·low: the joints are independent, each sample is held on
    [t_k, t_{k+1}) with t_k = k·``period`` (the first draw happens at t = 0), and the values
    lie in sign·[low, high] up to rounding. ``diagram.SetRandomContext(context,
    RandomGenerator(seed))`` sets the seed.

    .. pydrake_system::

        name: UniformTorqueNoise
        output_ports:
        - generalized_force
    """

    def __init__(
        self,
        num_joints: int,
        low: Sequence[float] | float,
        high: Sequence[float] | float,
        sign: float,
        period: float,
    ) -> None:
        super().__init__()
        n = integer_at_least("num_joints", num_joints, 1)
        self.low = per_joint("low", low, n)
        self.high = per_joint("high", high, n)
        check_range(self.low, self.high)
        sign = float(sign)
        if sign not in (1.0, -1.0):
            raise ValueError(f"sign must be +1 or -1, got {sign}")
        self.sign = sign
        self.period = positive_scalar("period", period)
        self._n = n

        builder = DiagramBuilder()
        samples = builder.AddNamedSystem(
            "uniform_samples", RandomSource(RandomDistribution.kUniform, n, self.period)
        )
        scale = builder.AddNamedSystem(
            "scale_to_range",
            AffineSystem(
                A=np.zeros((0, 0)),
                B=np.zeros((0, n)),
                f0=np.zeros(0),
                C=np.zeros((n, 0)),
                D=np.diag(sign * (self.high - self.low)),
                y0=sign * self.low,
            ),
        )
        builder.Connect(samples.get_output_port(), scale.get_input_port())
        builder.ExportOutput(scale.get_output_port(), "generalized_force")
        builder.BuildInto(self)

    @property
    def num_joints(self) -> int:
        return self._n


class ControlOutage(Diagram):
    """No control signal before ``off_until``: scenarios 5.3 (1 s) and 5.4 (2 s) of Section 5.

    ``generalized_force`` (output) is exactly 0 for t < ``off_until`` and exactly the input
    ``generalized_force`` for t ≥ ``off_until``: a ``PortSwitch`` that copies either a zero
    source or its input, its selector latched by a ``ZeroOrderHold`` event at ``off_until``.
    Direct feedthrough, no delay, no smoothing, no arithmetic (a NaN before ``off_until`` is
    not let through); the event also ends an integrator step at ``off_until``, so no step
    straddles the switch. ``off_until = 0`` means no outage: a ``PassThrough``.

    At the instant t = ``off_until`` itself: the latch is an unrestricted update, so the
    discrete updates there (a controller, a :class:`CommandDelay` sample) already see the
    input, the continuous plant sees it from ``off_until`` on, and only a logger publishing at
    exactly ``off_until`` (before that instant's updates) records 0.

    Order with a delay: ``CommandDelay → ControlOutage`` gives the plant 0 for t < off_until,
    then exactly u(t − N·h) (scenario 5.4: "no control signal for the first 2 s, then the
    time-delayed signal"). ``ControlOutage → CommandDelay`` delays the gate too, but the
    delay's sample at t = off_until takes the controller's output from before off_until, so
    the first command reaches the plant at off_until + (N − 1)·h.

    .. pydrake_system::

        name: ControlOutage
        input_ports:
        - generalized_force
        output_ports:
        - generalized_force
    """

    def __init__(self, num_joints: int, off_until: float) -> None:
        super().__init__()
        n = integer_at_least("num_joints", num_joints, 1)
        self.off_until = nonnegative_scalar("off_until", off_until)
        self._n = n

        builder = DiagramBuilder()
        if self.off_until == 0.0:
            through = builder.AddNamedSystem("no_outage", PassThrough(n))
            builder.ExportInput(through.get_input_port(), "generalized_force")
            builder.ExportOutput(through.get_output_port(), "generalized_force")
        else:
            signal, gated = _add_latched_switch(builder, n, self.off_until)
            builder.ExportInput(signal, "generalized_force")
            builder.ExportOutput(gated, "generalized_force")
        builder.BuildInto(self)

    @property
    def num_joints(self) -> int:
        return self._n


class CommandDelay(Diagram):
    """A transport delay of ``num_periods`` control periods h: exactly u(t − N·h), zeros first.

    For a producer whose output is held on the control grid t_k = k·h (a discrete controller's
    state output port updated at t_k, as every controller here is), the output on
    [t_k, t_{k+1}) is the producer's output on [t_{k−N}, t_{k−N+1}) for k ≥ N, and exactly 0
    for t < N·h: the signal before t = 0 is taken as zero (no command before the start).

    Drake's ``DiscreteTimeDelay(h, M, n)`` keeps M + 1 samples (its state has (M + 1)·n
    entries). Its update at t_k samples a discrete producer *before* the producer's
    simultaneous update, i.e. the value held on [t_{k−1}, t_k), so alone it shows
    u(t − (M + 1)·h): this system uses M = N − 1. Its first sample, at t = 0, would be the
    producer's initial output (a controller's τ(0) from its initialization event) and would
    reach the output at (N − 1)·h, one period early; a latched ``PortSwitch`` (as in
    :class:`ControlOutage`, switching at h/2: one extra event in the run) feeds zero to that
    one sample. N = 0 is a
    ``PassThrough``; to add no block at all use :func:`add_command_delay`. The delay's period
    must be the producer's period, with the same phase (events at k·h).

    A same-rate discrete consumer (a discrete plant stepping at t_k) sees u(t_k − (N + 1)·h):
    one period is its own sample-and-hold, which it has without the delay too. A producer
    updated by an unrestricted update (a ``RandomSource`` on the same grid) is sampled after
    its update and shows through N − 1 periods late; a continuous producer is sampled at t_k
    and held, then delayed by (N − 1)·h.

    .. pydrake_system::

        name: CommandDelay
        input_ports:
        - generalized_force
        output_ports:
        - generalized_force
    """

    def __init__(self, num_joints: int, num_periods: int, period: float) -> None:
        super().__init__()
        n = integer_at_least("num_joints", num_joints, 1)
        self.num_periods = integer_at_least("num_periods", num_periods, 0)
        self.period = positive_scalar("period", period)
        self._n = n

        builder = DiagramBuilder()
        if self.num_periods == 0:
            through = builder.AddNamedSystem("no_delay", PassThrough(n))
            builder.ExportInput(through.get_input_port(), "generalized_force")
            builder.ExportOutput(through.get_output_port(), "generalized_force")
        else:
            signal, started = _add_latched_switch(builder, n, 0.5 * self.period)
            delay = builder.AddNamedSystem(
                "delay", DiscreteTimeDelay(self.period, self.num_periods - 1, n)
            )
            builder.Connect(started, delay.get_input_port())
            builder.ExportInput(signal, "generalized_force")
            builder.ExportOutput(delay.get_output_port(), "generalized_force")
        builder.BuildInto(self)

    @property
    def num_joints(self) -> int:
        return self._n

    @property
    def delay(self) -> float:
        """The delay N·h in seconds."""
        return self.num_periods * self.period


def add_command_delay(
    builder: DiagramBuilder,
    port: OutputPort,
    num_periods: int,
    period: float,
    name: str | None = None,
) -> OutputPort:
    """``port`` delayed by ``num_periods`` periods of ``period`` s (see :class:`CommandDelay`).

    Adds a :class:`CommandDelay` (named ``name`` if given), connects ``port`` to it and returns
    its output; for ``num_periods = 0`` adds nothing and returns ``port`` itself.
    """
    count = integer_at_least("num_periods", num_periods, 0)
    positive_scalar("period", period)
    if count == 0:
        return port
    delay = CommandDelay(port.size(), count, period)
    if name is None:
        builder.AddSystem(delay)
    else:
        builder.AddNamedSystem(name, delay)
    builder.Connect(port, delay.get_input_port())
    return delay.get_output_port()


class MeasurementNoise(Diagram):
    """``estimated_state`` = ``state`` + w, w Gaussian, resampled every ``period`` (held between).

    Not in the paper: a noisy state measurement for robustness studies. ``state`` is
    [q, q̇] (size 2n); w = [σ_q ⊙ z_q, σ_v ⊙ z_v] with z ~ N(0, I) from a ``RandomSource``
    (kGaussian), scaled per joint by a ``Gain`` and added by an ``Adder``. Standard deviations
    may be 0: that component is then exactly the state (x + 0·z = x). Unbounded noise: for a
    bound of about 3σ, choose σ = bound / 3.

    .. pydrake_system::

        name: MeasurementNoise
        input_ports:
        - state
        output_ports:
        - estimated_state
    """

    def __init__(
        self,
        num_joints: int,
        position_std: Sequence[float] | float,
        velocity_std: Sequence[float] | float,
        period: float,
    ) -> None:
        super().__init__()
        n = integer_at_least("num_joints", num_joints, 1)
        self.position_std = per_joint("position_std", position_std, n, bound="nonnegative")
        self.velocity_std = per_joint("velocity_std", velocity_std, n, bound="nonnegative")
        self.period = positive_scalar("period", period)
        self._n = n

        builder = DiagramBuilder()
        samples = builder.AddNamedSystem(
            "gaussian_samples", RandomSource(RandomDistribution.kGaussian, 2 * n, self.period)
        )
        scale = builder.AddNamedSystem(
            "std", Gain(np.concatenate([self.position_std, self.velocity_std]))
        )
        total = builder.AddNamedSystem("add_noise", Adder(2, 2 * n))
        builder.Connect(samples.get_output_port(), scale.get_input_port())
        builder.Connect(scale.get_output_port(), total.get_input_port(1))
        builder.ExportInput(total.get_input_port(0), "state")
        builder.ExportOutput(total.get_output_port(), "estimated_state")
        builder.BuildInto(self)

    @property
    def num_joints(self) -> int:
        return self._n
