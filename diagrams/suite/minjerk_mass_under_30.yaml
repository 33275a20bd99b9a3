# Suite: point-to-point minimum-jerk moves with rests (not periodic: a compensator cannot learn
# a cycle) under the -30 % mass model. Eight 2 s moves through waypoints with 0.5 s rests.
# Transient window: t >= 4 s.
name: minjerk_mass_under_30
description: Minimum-jerk moves through waypoints, controller masses -30 %.
arm: !PaperArmConfig {}
reference: !MinimumJerkConfig
  waypoints: [[0.0, 0.0, 0.0], [1.0, 0.8, -0.6], [-0.5, 0.3, 0.6], [0.8, -0.4, -0.2],
              [0.0, 0.5, 0.4], [-0.8, 0.9, -0.5], [0.4, 0.0, 0.7], [1.2, 0.6, 0.0],
              [0.0, 0.0, 0.0]]
  durations: [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
  dwell: [0.5]
initial_state: {on_reference: true}
controller: t2
controller_model: {mass_scale: 0.7}
duration: 22.0
metrics: {transient: 4.0}
logging: {model_residual: true}
