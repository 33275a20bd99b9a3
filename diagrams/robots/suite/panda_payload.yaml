# Robustness suite on a real arm (panda; reference, gains and rotor inertia as diagrams/robots/panda.yaml).
# Not in the default suite (diagrams/suite/*.yaml); run with
#   sot2-drake suite --scenarios 'diagrams/robots/suite/*.yaml'
# An unknown 3 kg point payload (the arm's rated payload) at the origin of the last link's
# frame, picked up at t = 4 s (no controller's model has it). Transient window: t >= 2 s.
name: panda_payload
description: panda, unknown 3 kg payload picked up at t = 4 s, sinusoid inside the joint limits.
arm: !RobotConfig {name: panda, rotor_inertia: [0.605721456, 0.605721456, 0.462474144, 0.462474144, 0.205544064, 0.205544064, 0.205544064]}
reference: {amplitude: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5], angular_frequency: [1.0], phase: [0.0],
            offset: [0, 0, 0, -1.571, 0, 1.867, 0]}
initial_state: {on_reference: true}
controller: t2
smc: {surface_gain: [10.0], feedback_bandwidth: 50.0}
plant_uncertainty: {payload: {mass: 3.0, t_on: 4.0}}
duration: 10.0
metrics: {transient: 2.0}
logging: {model_residual: true}
