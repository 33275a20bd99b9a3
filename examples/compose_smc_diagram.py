"""Compose the first scenario's diagram by hand from the library's systems (a Drake user's path).

The paper's arm under the sliding-mode controller, q_d = sin t on every joint, Λ = 5, P = 50,
1 ms control period, starting on the reference. Prints the per-joint RMSE from a VectorLogSink.

    python examples/compose_smc_diagram.py
"""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from sot2_drake import (
    ArmModel,
    CoulombFriction,
    PaperArm,
    SinusoidReference,
    SlidingModeController,
    add_arm,
    paper_arm_plant,
)

builder = DiagramBuilder()
plant, scene_graph = add_arm(builder, PaperArm())  # continuous plant with a SceneGraph
friction = builder.AddSystem(CoulombFriction([5.0, 5.0, 5.0]))
reference = builder.AddSystem(SinusoidReference(3, amplitude=1.0, angular_frequency=1.0))
# The controller owns its own model of the arm (here exact): it never reads the plant's context.
model = ArmModel(paper_arm_plant(), coulomb_friction=5.0)
smc = builder.AddSystem(
    SlidingModeController(model, surface_gain=5.0, feedback_gain=50.0, period=0.001)
)

builder.Connect(plant.get_state_output_port(), friction.GetInputPort("state"))
builder.Connect(friction.GetOutputPort("generalized_force"),
                plant.get_applied_generalized_force_input_port())
builder.Connect(plant.get_state_output_port(), smc.GetInputPort("estimated_state"))
builder.Connect(reference.GetOutputPort("desired_state"), smc.GetInputPort("desired_state"))
builder.Connect(reference.GetOutputPort("desired_acceleration"),
                smc.GetInputPort("desired_acceleration"))
builder.Connect(smc.GetOutputPort("generalized_force"), plant.get_actuation_input_port())
state_log = LogVectorOutput(plant.get_state_output_port(), builder, 0.001)
desired_log = LogVectorOutput(reference.GetOutputPort("desired_state"), builder, 0.001)
diagram = builder.Build()

simulator = Simulator(diagram)
context = simulator.get_mutable_context()
q0, v0 = reference.state_at(0.0)
plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context),
                                np.concatenate([q0, v0]))
simulator.AdvanceTo(20.0)

error = desired_log.FindLog(context).data()[:3] - state_log.FindLog(context).data()[:3]
for joint, value in enumerate(np.sqrt(np.mean(error**2, axis=1)), start=1):
    print(f"joint {joint}: RMSE {value:.6f} rad")
