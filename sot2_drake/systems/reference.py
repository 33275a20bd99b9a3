"""Reference trajectories from Drake's own sources."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Multiplexer, Sine

from sot2_drake.core.checks import per_joint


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

