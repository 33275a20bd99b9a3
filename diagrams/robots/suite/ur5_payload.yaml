# Robustness suite on a real arm (ur5; reference, gains and rotor inertia as diagrams/robots/ur5.yaml).
# Not in the default suite (diagrams/suite/*.yaml); run with
#   sot2-drake suite --scenarios 'diagrams/robots/suite/*.yaml'
# An unknown 5 kg point payload (the arm's rated payload) at the origin of the last link's
# frame, picked up at t = 4 s (no controller's model has it). Transient window: t >= 2 s.
name: ur5_payload
description: ur5, unknown 5 kg payload picked up at t = 4 s, sinusoid inside the joint limits.
arm: !RobotConfig {name: ur5, rotor_inertia: [0.1]}
reference: {amplitude: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5], angular_frequency: [1.0], phase: [0.0],
            offset: [0, 0, 0, 0, 0, 0]}
initial_state: {on_reference: true}
controller: t2
smc: {surface_gain: [10.0], feedback_bandwidth: 50.0}
plant_uncertainty: {payload: {mass: 5.0, t_on: 4.0}}
duration: 10.0
metrics: {transient: 2.0}
logging: {model_residual: true}
