# Suite: unmodeled viscous joint friction b q̇ on the arm (b = 10, 10, 5 N·m·s/rad, comparable to
# the 5 N·m Coulomb friction at the reference's speeds), which no controller's model has: a
# velocity-dependent residual. Transient window: t >= 4 s.
name: viscous_friction
description: Unmodeled viscous friction b = [10, 10, 5] N·m·s/rad, sinusoid per joint.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0], phase: [0.0], offset: [0.0, 0.3, -0.3]}
initial_state: {on_reference: true}
controller: t2
plant_uncertainty: {viscous_friction: [10.0, 10.0, 5.0]}
duration: 20.0
metrics: {transient: 4.0}
logging: {model_residual: true}
