"""The Simulator monitor of :func:`~sot2_drake.scenario.wiring.simulate`: a run that diverges
stops there (a diverged run is a result, not a number).

It runs after every simulator step, so it is on the hot path of every run: per step it reads
the plant's state through a NumPy view of the plant context's continuous state (no copy, no
context lookup; made once, the Simulator's context is fixed for its life), turns it into a list
and tests ``math.isfinite`` of its sum (NaN or ±inf anywhere makes the sum NaN or ±inf). The
error port is evaluated only every :data:`DIVERGENCE_CHECK_STRIDE` steps. A discrete plant's
state (``plant_time_step`` > 0) is read with ``GetPositionsAndVelocities`` (a copy).
"""

import math
from collections.abc import Callable

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, Diagram, EventStatus, OutputPort

DIVERGENCE_CHECK_STRIDE = 10
"""The bound is checked every 10th simulator step (finiteness of the state at every step)."""


def divergence_monitor(
    root: Context,
    diagram: Diagram,
    plant: MultibodyPlant,
    tracking_error: OutputPort,
    bound: float,
    found: list[tuple[float, str]],
) -> Callable[[Context], EventStatus]:
    """A monitor for the Simulator whose context is ``root``: it ends the run when the position
    error (the first n entries of ``tracking_error``) leaves ±``bound`` on a joint, checked
    every :data:`DIVERGENCE_CHECK_STRIDE` calls, or when the plant's state is not finite,
    checked at every call; it appends (time, reason) to ``found``."""
    n = plant.num_velocities()
    plant_context = plant.GetMyContextFromRoot(root)
    error_context = tracking_error.get_system().GetMyContextFromRoot(root)
    size = plant.num_positions() + plant.num_velocities()
    if plant.time_step() == 0.0 and plant_context.num_continuous_states() == size:
        read_state = plant_context.get_continuous_state_vector().get_value().tolist
    else:
        def read_state() -> list[float]:
            return plant.GetPositionsAndVelocities(plant_context).tolist()
    nothing = EventStatus.DidNothing()
    isfinite = math.isfinite
    calls = 0

    def monitor(context: Context) -> EventStatus:
        nonlocal calls
        calls += 1
        finite = isfinite(sum(read_state()))
        if finite and calls % DIVERGENCE_CHECK_STRIDE:
            return nothing
        error = tracking_error.Eval(error_context)
        worst = float(np.max(np.abs(error[:n])))
        if finite and worst <= bound:
            return nothing
        reason = (
            "the state is not finite" if not finite
            else f"|e| = {worst:.3g} rad exceeds the divergence bound {bound:.3g} rad"
        )
        found.append((context.get_time(), reason))
        return EventStatus.ReachedTermination(diagram, reason)

    return monitor
