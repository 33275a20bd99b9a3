# Suite: an unknown 5 kg point payload at the tip, picked up at t = 8 s mid-run (no controller's
# model has it): a sudden state-dependent gravity and inertia error. Transient window: t >= 4 s,
# so the window holds the bare arm's steady state, the pick-up and the recovery.
name: payload_5kg
description: Unknown 5 kg tip payload picked up at t = 8 s, sinusoid per joint.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0], phase: [0.0], offset: [0.0, 0.3, -0.3]}
initial_state: {on_reference: true}
controller: t2
plant_uncertainty: {payload: {mass: 5.0, t_on: 8.0}}
duration: 20.0
metrics: {transient: 4.0}
logging: {model_residual: true}
