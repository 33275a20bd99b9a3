# Robustness suite on a real arm (panda; reference, gains and rotor inertia as diagrams/robots/panda.yaml).
# Not in the default suite (diagrams/suite/*.yaml); run with
#   sot2-drake suite --scenarios 'diagrams/robots/suite/*.yaml'
# The controllers believe every link is 30 % lighter than it is (controller_model.mass_scale 0.7;
# the rotor inertia is known exactly), no noise. Transient window: t >= 2 s.
name: panda_mass_under_30
description: panda, controller masses -30 %, sinusoid inside the joint limits, no noise.
arm: !RobotConfig {name: panda, rotor_inertia: [0.605721456, 0.605721456, 0.462474144, 0.462474144, 0.205544064, 0.205544064, 0.205544064]}
reference: {amplitude: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5], angular_frequency: [1.0], phase: [0.0],
            offset: [0, 0, 0, -1.571, 0, 1.867, 0]}
initial_state: {on_reference: true}
controller: t2
smc: {surface_gain: [10.0], feedback_bandwidth: 50.0}
controller_model: {mass_scale: 0.7}
duration: 10.0
metrics: {transient: 2.0}
logging: {model_residual: true}
