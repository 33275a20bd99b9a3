"""Reference trajectories from Drake's own sources.

* :class:`SinusoidReference`: per-joint sinusoids (Drake's ``Sine``), the paper's q_d = sin t.
* :class:`MinimumJerkReference`: minimum-jerk point-to-point moves through waypoints with rests
  (a ``PiecewisePolynomial`` in a ``TrajectorySource``).

Both have the ports ``desired_state`` [q_d; q̇_d] and ``desired_acceleration`` q̈_d, and a
``state_at(t)`` (e.g. to start the arm on the reference).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    Demultiplexer,
    Multiplexer,
    Sine,
    TrajectorySource,
)
from pydrake.trajectories import PiecewisePolynomial

from sot2_drake.core.checks import nonnegative_scalar, per_joint, positive_scalar


class SinusoidReference(Diagram):
    """Per-joint sinusoids q_d,i(t) = a_i sin(ω_i t + φ_i) + o_i and their derivatives.

    Built from Drake's ``Sine`` (value, first and second derivative outputs), an ``Adder`` with
    a ``ConstantVectorSource`` for the offset, and a ``Multiplexer`` that stacks [q_d, q̇_d].
    Angular frequencies ω are in rad/s, so q_d = sin t is amplitude 1, frequency 1, phase 0.

    .. pydrake_system::

        name: SinusoidReference
        output_ports:
        - desired_state
        - desired_acceleration
    """

    def __init__(
        self,
        num_joints: int,
        amplitude: Sequence[float] | float = 1.0,
        angular_frequency: Sequence[float] | float = 1.0,
        phase: Sequence[float] | float = 0.0,
        offset: Sequence[float] | float = 0.0,
    ) -> None:
        super().__init__()
        n = num_joints
        self.amplitude = per_joint("reference amplitude", amplitude, n)
        self.angular_frequency = per_joint("reference angular_frequency", angular_frequency, n)
        self.phase = per_joint("reference phase", phase, n)
        self.offset = per_joint("reference offset", offset, n)
        builder = DiagramBuilder()
        sine = builder.AddNamedSystem(
            "sine", Sine(self.amplitude, self.angular_frequency, self.phase)
        )
        offset_source = builder.AddNamedSystem("offset", ConstantVectorSource(self.offset))
        position = builder.AddNamedSystem("add_offset", Adder(2, n))
        builder.Connect(sine.get_output_port(0), position.get_input_port(0))
        builder.Connect(offset_source.get_output_port(), position.get_input_port(1))
        stack = builder.AddNamedSystem("stack_state", Multiplexer([n, n]))
        builder.Connect(position.get_output_port(), stack.get_input_port(0))
        builder.Connect(sine.get_output_port(1), stack.get_input_port(1))
        builder.ExportOutput(stack.get_output_port(), "desired_state")
        builder.ExportOutput(sine.get_output_port(2), "desired_acceleration")
        builder.BuildInto(self)
        self.set_name("reference")

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q_d(t), q̇_d(t)) in closed form, e.g. for starting the arm on the reference."""
        angle = self.angular_frequency * t + self.phase
        return (
            self.amplitude * np.sin(angle) + self.offset,
            self.amplitude * self.angular_frequency * np.cos(angle),
        )



def minimum_jerk_schedule(
    waypoints: Sequence[Sequence[float] | float],
    durations: Sequence[float],
    dwell: Sequence[float] | float,
    num_joints: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Checks the inputs of :class:`MinimumJerkReference`; returns (q (K+1, n), T (K,), dwell
    (K+1,)).

    ``num_joints = None`` checks only what does not depend on the arm (the waypoints' sizes
    must then agree with each other: 1 entry, or the same count). ``ValueError`` names the
    offending field (``waypoints[i]``, ``durations[i]``, ``dwell[i]``).
    """
    points = [np.atleast_1d(np.asarray(point, dtype=float)).ravel() for point in waypoints]
    if len(points) < 2:
        raise ValueError(
            f"waypoints has {len(points)} entries; a minimum-jerk reference needs at least 2 "
            "(a start and a goal)"
        )
    if num_joints is None:
        sizes = sorted({point.size for point in points} - {1})
        if len(sizes) > 1:
            first = next(i for i, p in enumerate(points) if p.size == sizes[0])
            other = next(i for i, p in enumerate(points) if p.size == sizes[1])
            raise ValueError(
                f"waypoints[{other}] has {sizes[1]} entries but waypoints[{first}] has "
                f"{sizes[0]}; give each waypoint 1 entry or one per joint"
            )
        num_joints = sizes[0] if sizes else 1
    q = np.stack([per_joint(f"waypoints[{i}]", p, num_joints) for i, p in enumerate(points)])
    moves = len(points) - 1
    times = np.atleast_1d(np.asarray(durations, dtype=float)).ravel()
    if times.size != moves:
        raise ValueError(
            f"durations has {times.size} entries; expected {moves} (one per move between the "
            f"{moves + 1} waypoints)"
        )
    for i, value in enumerate(times):
        positive_scalar(f"durations[{i}]", value)
    rests = np.atleast_1d(np.asarray(dwell, dtype=float)).ravel()
    if rests.size == 1:
        rests = np.full(moves + 1, rests[0])
    if rests.size != moves + 1:
        raise ValueError(
            f"dwell has {rests.size} entries; expected 1 or {moves + 1} (one per waypoint)"
        )
    for i, value in enumerate(rests):
        nonnegative_scalar(f"dwell[{i}]", value)
    return q, times, rests


def _quintic(start: np.ndarray, goal: np.ndarray, duration: float) -> np.ndarray:
    """The segment q_a + Δ(10τ³ − 15τ⁴ + 6τ⁵), τ = s/T, as Polynomials in local time s."""
    delta = goal - start
    T = duration
    return np.array(
        [[Polynomial(np.array([a, 0.0, 0.0, 10.0 * d / T**3, -15.0 * d / T**4, 6.0 * d / T**5]))]
         for a, d in zip(start, delta, strict=True)],
        dtype=object,
    )


def _constant(value: np.ndarray) -> np.ndarray:
    return np.array([[Polynomial(np.array([v]))] for v in value], dtype=object)


class MinimumJerkReference(Diagram):
    """Point-to-point minimum-jerk moves through waypoints q_0 … q_K, with rests.

    The timeline starts at t = 0 resting at q_0 for ``dwell[0]``; then for k = 1 … K it moves
    from q_{k−1} to q_k in ``durations[k−1]`` = T_k and rests at q_k for ``dwell[k]``; after the
    last move it rests at q_K forever (``dwell[K]`` only sets where the trajectory's last
    break lies). Each move is the quintic

        q(t) = q_a + (q_b − q_a)(10τ³ − 15τ⁴ + 6τ⁵),  τ = (t − t_start)/T ∈ [0, 1],

    the minimum-jerk profile (Flash & Hogan 1985) with q̇ = q̈ = 0 at both ends, so q, q̇, q̈ are
    continuous everywhere; peak speed 15Δ/(8T) at τ = ½. ``dwell`` is one value for every
    waypoint or one per waypoint; a waypoint is one value per joint or one value for all.

    Built from Drake's own systems: a ``PiecewisePolynomial`` (the quintic and constant
    segments, exact coefficients) in a ``TrajectorySource`` with ``output_derivative_order=2``
    ([q; q̇; q̈], beyond the end held at q_K with zero derivatives), split by a
    ``Demultiplexer`` into [q_d, q̇_d] and q̈_d. During a rest the segment is a constant
    polynomial: q = q_k and q̇ = q̈ = 0 exactly.

    .. pydrake_system::

        name: MinimumJerkReference
        output_ports:
        - desired_state
        - desired_acceleration
    """

    def __init__(
        self,
        num_joints: int,
        waypoints: Sequence[Sequence[float] | float],
        durations: Sequence[float],
        dwell: Sequence[float] | float = 0.0,
    ) -> None:
        super().__init__()
        n = num_joints
        self.waypoints, self.durations, self.dwell = minimum_jerk_schedule(
            waypoints, durations, dwell, n
        )
        breaks, segments, moves = [0.0], [], []
        for k in range(len(self.waypoints)):
            if k > 0:
                start = breaks[-1]
                segments.append(_quintic(self.waypoints[k - 1], self.waypoints[k],
                                         self.durations[k - 1]))
                breaks.append(start + self.durations[k - 1])
                moves.append((float(start), float(breaks[-1])))
            rest = self.dwell[k]
            if rest == 0.0 and k == len(self.waypoints) - 1:
                rest = 1.0  # end on a constant segment, so that the hold beyond it is exact
            if rest > 0.0:
                segments.append(_constant(self.waypoints[k]))
                breaks.append(breaks[-1] + rest)
        self.moves = tuple(moves)
        """(t_start, t_end) of each move."""
        self.trajectory = PiecewisePolynomial(segments, breaks)
        self._velocity = self.trajectory.derivative(1)

        builder = DiagramBuilder()
        source = builder.AddNamedSystem(
            "trajectory", TrajectorySource(self.trajectory, output_derivative_order=2)
        )
        split = builder.AddNamedSystem("split", Demultiplexer([2 * n, n]))
        builder.Connect(source.get_output_port(), split.get_input_port())
        builder.ExportOutput(split.get_output_port(0), "desired_state")
        builder.ExportOutput(split.get_output_port(1), "desired_acceleration")
        builder.BuildInto(self)
        self.set_name("reference")

    @property
    def final_time(self) -> float:
        """When the last move ends (the reference rests at q_K from then on)."""
        return self.moves[-1][1]

    def state_at(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_d(t), q̇_d(t)) from the trajectory. ``t`` a scalar gives two n-vectors; an array
        shaped (m, 1) (as for :meth:`SinusoidReference.state_at`) or (m,) gives (m, n) each."""
        times = np.asarray(t, dtype=float)
        if times.ndim == 0:
            return self._at(float(times))
        flat = times.reshape(-1)
        pairs = [self._at(value) for value in flat]
        return np.array([p for p, _ in pairs]), np.array([v for _, v in pairs])

    def _at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        # Clamped to [0, end] as TrajectorySource does; both ends are rests (q̇ = 0 exactly).
        clamped = min(max(t, self.trajectory.start_time()), self.trajectory.end_time())
        return self.trajectory.value(clamped).ravel(), self._velocity.value(clamped).ravel()


Reference = SinusoidReference | MinimumJerkReference
"""Any of the references above (each has ``desired_state``, ``desired_acceleration``,
``state_at``)."""
