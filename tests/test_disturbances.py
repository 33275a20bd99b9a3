"""The disturbance systems, each run in a small diagram by Drake's Simulator and logged."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    ConstantVectorSource,
    DiscreteTimeDelay,
    Integrator,
    LogVectorOutput,
    Sine,
    VectorLogSink,
)

from sot2_drake.systems.disturbances import (
    CommandDelay,
    ControlOutage,
    MeasurementNoise,
    UniformTorqueNoise,
    add_command_delay,
)

H = 0.125  # a binary fraction, so event and logging times coincide exactly


class StepCounter(LeafSystem):
    """A discrete producer like the controllers: output [k+1, −10(k+1)] held on [kH, (k+1)H).

    Its state output port is updated at t_k = kH and by an initialization event, as
    SlidingModeController's is, so its output is the same at t = 0 before and after the update.
    """

    def __init__(self) -> None:
        super().__init__()
        index = self.DeclareDiscreteState(self._value(0))
        self.DeclarePeriodicDiscreteUpdateEvent(H, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("y", index)

    @staticmethod
    def _value(k: int) -> np.ndarray:
        return np.array([k + 1.0, -10.0 * (k + 1.0)])

    def _update(self, context: Context, state) -> None:
        state.set_value(0, self._value(round(context.get_time() / H)))


def simulate(diagram: Diagram, t_end: float, seed: int | None = None) -> tuple[Simulator, Context]:
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if seed is not None:
        diagram.SetRandomContext(context, RandomGenerator(seed))
    simulator.AdvanceTo(t_end)
    return simulator, context


def log_of(logger: VectorLogSink, context: Context) -> tuple[np.ndarray, np.ndarray]:
    log = logger.FindLog(context)
    return log.sample_times(), log.data()


# --------------------------------------------------------------------------------------------
# UniformTorqueNoise


def noise_log(
    low, high, sign: float, seed: int, num_periods: int, per_period: int = 4
) -> np.ndarray:
    """The noise logged ``per_period`` times a period; row j·H/per_period, j ≥ 1."""
    builder = DiagramBuilder()
    noise = builder.AddSystem(UniformTorqueNoise(3, low, high, sign, H))
    logger = LogVectorOutput(
        noise.GetOutputPort("generalized_force"), builder, publish_period=H / per_period
    )
    diagram = builder.Build()
    _, context = simulate(diagram, num_periods * H, seed)
    times, data = log_of(logger, context)
    np.testing.assert_allclose(times[1:], np.arange(1, times.size) * H / per_period)
    return data[:, 1:]  # drop t = 0: the context's random state, before the first draw


LOW, HIGH = np.array([0.0, -2.0, 5.0]), np.array([10.0, 2.0, 5.5])


def test_uniform_noise_is_in_range_with_the_right_mean_and_spread_per_joint():
    K = 1200
    data = noise_log(LOW, HIGH, 1.0, seed=11, num_periods=K)
    samples = data[:, 3::4]  # one row per period (the value held on [t_k, t_{k+1}))
    assert samples.shape == (3, K)
    assert np.all(samples >= LOW[:, None]) and np.all(samples <= HIGH[:, None])
    std = (HIGH - LOW) / np.sqrt(12.0)
    standard_error = std / np.sqrt(K)
    mean_error = np.abs(samples.mean(axis=1) - (LOW + HIGH) / 2)
    np.testing.assert_array_less(mean_error, 4 * standard_error)
    np.testing.assert_allclose(samples.std(axis=1), std, rtol=0.1)
    # Each joint spans its own range, not another's.
    assert np.all(samples.max(axis=1) > HIGH - 0.05 * (HIGH - LOW))
    assert np.all(samples.min(axis=1) < LOW + 0.05 * (HIGH - LOW))
    # Joints are independent.
    correlation = np.corrcoef(samples)
    off_diagonal = correlation[~np.eye(3, dtype=bool)]
    assert np.all(np.abs(off_diagonal) < 4 / np.sqrt(K))


def test_uniform_noise_is_held_for_a_period_and_changes_every_period():
    data = noise_log(LOW, HIGH, 1.0, seed=3, num_periods=50)
    # Logged at j·H/4, j = 1…200; the draw at t_k is logged at j = 4k+1 … 4k+4 (at j = 4k+4,
    # i.e. at t_{k+1}, before that instant's draw).
    per_period = data.reshape(3, 50, 4)
    assert np.all(per_period == per_period[:, :, :1])
    assert np.all(np.diff(per_period[:, :, 0], axis=1) != 0.0)


def test_uniform_noise_sign_flips_the_samples_exactly():
    positive = noise_log(LOW, HIGH, 1.0, seed=5, num_periods=40)
    negative = noise_log(LOW, HIGH, -1.0, seed=5, num_periods=40)
    np.testing.assert_array_equal(negative, -positive)
    assert np.all(negative <= -LOW[:, None]) and np.all(negative >= -HIGH[:, None])


def test_uniform_noise_same_seed_same_log_other_seed_other_log():
    first = noise_log(0.0, 10.0, 1.0, seed=42, num_periods=40)
    again = noise_log(0.0, 10.0, 1.0, seed=42, num_periods=40)
    other = noise_log(0.0, 10.0, 1.0, seed=43, num_periods=40)
    np.testing.assert_array_equal(first, again)
    assert np.mean(first == other) < 0.01


def test_uniform_noise_with_equal_bounds_is_that_constant():
    data = noise_log(2.5, 2.5, -1.0, seed=1, num_periods=5)
    np.testing.assert_array_equal(data, -2.5)


# --------------------------------------------------------------------------------------------
# ControlOutage


def test_outage_is_exactly_zero_before_and_exactly_the_input_after():
    off_until = 0.5
    builder = DiagramBuilder()
    source = builder.AddSystem(Sine([2.0, -3.0], [5.0, 7.0], [0.3, 1.0]))
    outage = builder.AddSystem(ControlOutage(2, off_until))
    builder.Connect(source.get_output_port(0), outage.GetInputPort("generalized_force"))
    gated = LogVectorOutput(outage.GetOutputPort("generalized_force"), builder, 1 / 64)
    raw = LogVectorOutput(source.get_output_port(0), builder, 1 / 64)
    diagram = builder.Build()
    assert outage.HasDirectFeedthrough(0, 0)
    _, context = simulate(diagram, 1.0)
    times, out = log_of(gated, context)
    _, signal = log_of(raw, context)
    before, after = times < off_until, times > off_until
    assert before.sum() == 32 and after.sum() == 32
    assert np.all(out[:, before] == 0.0)
    assert np.all(signal[:, after] != 0.0)
    np.testing.assert_array_equal(out[:, after], signal[:, after])
    # At t = off_until itself the logger publishes before that instant's latch update.
    np.testing.assert_array_equal(out[:, times == off_until], 0.0)
    # After the latch, an evaluation at any time is the input.
    np.testing.assert_array_equal(
        outage.GetOutputPort("generalized_force").Eval(outage.GetMyContextFromRoot(context)),
        source.get_output_port(0).Eval(source.GetMyContextFromRoot(context)),
    )


def test_outage_switches_a_continuous_consumer_at_off_until():
    """An integrator of the gated constant 1 reads max(0, t − off_until): no smoothing."""
    builder = DiagramBuilder()
    ones = builder.AddSystem(ConstantVectorSource(np.ones(2)))
    outage = builder.AddSystem(ControlOutage(2, 0.3))
    integrator = builder.AddSystem(Integrator(2))
    builder.Connect(ones.get_output_port(), outage.get_input_port())
    builder.Connect(outage.get_output_port(), integrator.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    integral = integrator.GetMyContextFromRoot(context).get_continuous_state_vector()
    simulator.AdvanceTo(0.29)
    np.testing.assert_array_equal(integral.CopyToVector(), 0.0)
    simulator.AdvanceTo(1.0)
    np.testing.assert_allclose(integral.CopyToVector(), 0.7, rtol=0, atol=1e-12)


def test_outage_of_zero_is_the_identity_from_the_start():
    builder = DiagramBuilder()
    source = builder.AddSystem(Sine([1.0], [3.0], [0.5]))
    outage = builder.AddSystem(ControlOutage(1, 0.0))
    builder.Connect(source.get_output_port(0), outage.get_input_port())
    gated = LogVectorOutput(outage.get_output_port(), builder, 1 / 32)
    raw = LogVectorOutput(source.get_output_port(0), builder, 1 / 32)
    diagram = builder.Build()
    _, context = simulate(diagram, 0.5)
    np.testing.assert_array_equal(log_of(gated, context)[1], log_of(raw, context)[1])
    assert log_of(raw, context)[1][0, 0] != 0.0


# --------------------------------------------------------------------------------------------
# CommandDelay


def delayed_counter(num_periods: int, t_end: float = 10 * H) -> tuple[np.ndarray, np.ndarray]:
    """The counter and its delayed copy, logged mid-period: row k is the value on [t_k, t_k+1)."""
    builder = DiagramBuilder()
    counter = builder.AddSystem(StepCounter())
    delayed = add_command_delay(builder, counter.get_output_port(), num_periods, H)
    # A logger at H/2 publishes at t_k (before the updates) and at t_k + H/2: keep the latter.
    produced = LogVectorOutput(counter.get_output_port(), builder, H / 2)
    seen = LogVectorOutput(delayed, builder, H / 2)
    diagram = builder.Build()
    _, context = simulate(diagram, t_end)
    times, u = log_of(produced, context)
    mid = np.isclose(times / H % 1.0, 0.5)
    return u[:, mid], log_of(seen, context)[1][:, mid]


@pytest.mark.parametrize("num_periods", [0, 1, 3])
def test_delay_shifts_a_discrete_producer_by_exactly_n_periods(num_periods):
    u, y = delayed_counter(num_periods)
    K = u.shape[1]
    np.testing.assert_array_equal(u[0], np.arange(1, K + 1))  # the producer: k + 1 on step k
    np.testing.assert_array_equal(y[:, :num_periods], 0.0)  # zeros before the first sample
    np.testing.assert_array_equal(y[:, num_periods:], u[:, : K - num_periods])


def test_plain_discrete_time_delay_shifts_by_n_plus_one_periods():
    """Why CommandDelay uses DiscreteTimeDelay(h, N − 1): Drake's block alone shows N + 1."""
    N = 2
    builder = DiagramBuilder()
    counter = builder.AddSystem(StepCounter())
    delay = builder.AddSystem(DiscreteTimeDelay(H, N, 2))
    builder.Connect(counter.get_output_port(), delay.get_input_port())
    produced = LogVectorOutput(counter.get_output_port(), builder, H / 2)
    seen = LogVectorOutput(delay.get_output_port(), builder, H / 2)
    diagram = builder.Build()
    _, context = simulate(diagram, 10 * H)
    times, u = log_of(produced, context)
    mid = np.isclose(times / H % 1.0, 0.5)
    u, y = u[:, mid], log_of(seen, context)[1][:, mid]
    np.testing.assert_array_equal(y[:, N + 1 :], u[:, : -(N + 1)])
    # ... and its first sample (at t = 0) is the producer's initial output, shown at N·h.
    np.testing.assert_array_equal(y[:, N], u[:, 0])


def test_delay_of_zero_adds_no_system():
    builder = DiagramBuilder()
    counter = builder.AddSystem(StepCounter())
    port = counter.get_output_port()
    assert add_command_delay(builder, port, 0, H) is port
    assert len(builder.GetSystems()) == 1


def test_delay_then_outage_is_zero_until_off_until_then_the_delayed_signal():
    N, off_until = 3, 4 * H
    for delay_first in (True, False):
        builder = DiagramBuilder()
        counter = builder.AddSystem(StepCounter())
        outage = builder.AddSystem(ControlOutage(2, off_until))
        if delay_first:
            delayed = add_command_delay(builder, counter.get_output_port(), N, H)
            builder.Connect(delayed, outage.get_input_port())
            out = outage.get_output_port()
        else:
            builder.Connect(counter.get_output_port(), outage.get_input_port())
            out = add_command_delay(builder, outage.get_output_port(), N, H)
        logger = LogVectorOutput(out, builder, H / 2)
        diagram = builder.Build()
        _, context = simulate(diagram, 12 * H)
        times, y = log_of(logger, context)
        y = y[0, np.isclose(times / H % 1.0, 0.5)]
        k = np.arange(y.size)
        if delay_first:  # 0 before off_until (k < 4), then u(t − 3h) = k − 2
            expected = np.where(k < 4, 0.0, k - N + 1.0)
        else:  # the sample at off_until already passes u from before it: first at k = 4 + N − 1
            expected = np.where(k < 4 + N - 1, 0.0, k - N + 1.0)
        np.testing.assert_array_equal(y, expected)


def test_command_delay_reports_its_delay():
    delay = CommandDelay(3, 4, 0.002)
    assert delay.num_periods == 4 and delay.delay == pytest.approx(0.008)
    assert delay.GetInputPort("generalized_force").size() == 3
    assert delay.GetOutputPort("generalized_force").size() == 3
    assert not delay.HasAnyDirectFeedthrough()
    assert CommandDelay(3, 0, 0.002).HasDirectFeedthrough(0, 0)  # N = 0: a PassThrough
    assert CommandDelay(3, 2.0, 0.002).num_periods == 2  # an integral float is accepted


# --------------------------------------------------------------------------------------------
# MeasurementNoise


def test_measurement_noise_has_the_expected_std_and_exact_zero_components():
    K = 2000
    x0 = np.array([0.3, -1.2, 2.0, -0.5])
    position_std, velocity_std = np.array([0.01, 0.0]), np.array([0.1, 0.25])
    builder = DiagramBuilder()
    state = builder.AddSystem(ConstantVectorSource(x0))
    noise = builder.AddSystem(MeasurementNoise(2, position_std, velocity_std, H))
    builder.Connect(state.get_output_port(), noise.GetInputPort("state"))
    logger = LogVectorOutput(noise.GetOutputPort("estimated_state"), builder, H)
    diagram = builder.Build()
    _, context = simulate(diagram, K * H, seed=9)
    w = log_of(logger, context)[1][:, 1:] - x0[:, None]
    assert w.shape == (4, K)
    np.testing.assert_array_equal(w[1], 0.0)  # std 0: exactly the state
    noisy = [0, 2, 3]
    std = np.concatenate([position_std, velocity_std])[noisy]
    np.testing.assert_allclose(w[noisy].std(axis=1), std, rtol=0.1)
    np.testing.assert_array_less(np.abs(w[noisy].mean(axis=1)), 4 * std / np.sqrt(K))
    assert np.all(np.abs(w[noisy]) < 6 * std[:, None])
    assert np.all(np.diff(w[noisy], axis=1) != 0.0)  # resampled every period


def test_measurement_noise_of_zero_amplitude_is_the_exact_state():
    builder = DiagramBuilder()
    state = builder.AddSystem(Sine(np.full(4, 1.5), np.arange(1.0, 5.0), np.zeros(4)))
    noise = builder.AddSystem(MeasurementNoise(2, 0.0, 0.0, H))
    builder.Connect(state.get_output_port(0), noise.get_input_port())
    seen = LogVectorOutput(noise.get_output_port(), builder, 1 / 64)
    raw = LogVectorOutput(state.get_output_port(0), builder, 1 / 64)
    diagram = builder.Build()
    _, context = simulate(diagram, 1.0, seed=2)
    np.testing.assert_array_equal(log_of(seen, context)[1], log_of(raw, context)[1])


# --------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: UniformTorqueNoise(3, 10.0, 0.0, 1.0, H), "low"),
        (lambda: UniformTorqueNoise(3, [0, 0, 6], 5.0, 1.0, H), "low"),
        (lambda: UniformTorqueNoise(3, 0.0, [1.0, 2.0], 1.0, H), "high"),
        (lambda: UniformTorqueNoise(3, 0.0, np.inf, 1.0, H), "high"),
        (lambda: UniformTorqueNoise(3, 0.0, 10.0, 0.5, H), "sign"),
        (lambda: UniformTorqueNoise(3, 0.0, 10.0, 1.0, -0.001), "period"),
        (lambda: UniformTorqueNoise(0, 0.0, 10.0, 1.0, H), "num_joints"),
        (lambda: ControlOutage(3, -1.0), "off_until"),
        (lambda: CommandDelay(3, -1, H), "num_periods"),
        (lambda: CommandDelay(3, 1.5, H), "num_periods"),
        (lambda: CommandDelay(3, True, H), "num_periods"),
        (lambda: CommandDelay(3, 2, 0.0), "period"),
        (lambda: add_command_delay(DiagramBuilder(), None, 2.5, H), "num_periods"),
        (lambda: add_command_delay(DiagramBuilder(), None, 0, -H), "period"),
        (lambda: MeasurementNoise(2, -0.1, 0.0, H), "position_std"),
        (lambda: MeasurementNoise(2, 0.0, [0.1, 0.2, 0.3], H), "velocity_std"),
        (lambda: MeasurementNoise(2, 0.0, 0.0, 0.0), "period"),
    ],
)
def test_bad_input_raises_a_value_error_naming_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()
