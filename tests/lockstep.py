"""A helper of the tests (not a test module): two or more systems stepped side by side."""

from __future__ import annotations

import numpy as np


def step_in_lockstep(systems, contexts, inputs: dict[str, np.ndarray]) -> list[list[np.ndarray]]:
    """Fixes each named input on every system that has the port, evaluates its periodic
    discrete update and applies it to its context; returns each system's new state groups."""
    states = []
    for system, context in zip(systems, contexts, strict=True):
        for name, value in inputs.items():
            if system.HasInputPort(name):
                system.GetInputPort(name).FixValue(context, value)
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(update)
        states.append([np.array(update.get_vector(i).value())
                       for i in range(update.num_groups())])
    return states
