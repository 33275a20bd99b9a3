# Robustness suite on a real arm (ur5; reference, gains and rotor inertia as diagrams/robots/ur5.yaml).
# Not in the default suite (diagrams/suite/*.yaml); run with
#   sot2-drake suite --scenarios 'diagrams/robots/suite/*.yaml'
# The controllers believe every link is 30 % lighter than it is (controller_model.mass_scale 0.7;
# the rotor inertia is known exactly), no noise. Transient window: t >= 2 s.
name: ur5_mass_under_30
description: ur5, controller masses -30 %, sinusoid inside the joint limits, no noise.
arm: !RobotConfig {name: ur5, rotor_inertia: [0.1]}
reference: {amplitude: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5], angular_frequency: [1.0], phase: [0.0],
            offset: [0, 0, 0, 0, 0, 0]}
initial_state: {on_reference: true}
controller: t2
smc: {surface_gain: [10.0], feedback_bandwidth: 50.0}
controller_model: {mass_scale: 0.7}
duration: 10.0
metrics: {transient: 2.0}
logging: {model_residual: true}
