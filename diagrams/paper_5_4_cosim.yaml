# Section 5.4 of the paper, the co-simulation: "the manipulator starts away from the origin, gets
# no control signal for the first 2 s, then the time-delayed signal"; the longest response time
# of the control signal was 2 ms. Base jitter and signal interference as in 5.2. The arm starts
# at rest away from the reference (q_d(0) = 0) and swings under gravity for 2 s with zero
# torque. `sot2-drake cosim` runs the arm and the controller as two processes over LCM: the
# transport adds one control period of delay (the "time-delayed signal") and is measured;
# `sot2-drake run` simulates the same loop in one diagram, without it. The RMSE "after
# transient" window starts at 6 s, after the recovery.
name: paper_5_4_cosim
description: Paper 5.4, co-simulation; off the reference at rest, 2 s without control, 5.2 noise.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0], angular_frequency: [1.0], phase: [0.0], offset: [0.0]}
initial_state: {on_reference: false, positions: [0.5, 0.8, -0.6], velocities: [0.0]}
controller: t2
# The paper's pipeline as reproduced (README: fuzzy presets); `sot2-drake paper` also runs
# the general defaults (preset: default) beside it.
fuzzy: {preset: paper}
control_period: 0.001
smc: {surface_gain: [5.0], feedback_gain: [50.0]}
disturbances:
  base_jitter: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
  signal_interference: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
  outage_until: 2.0
  command_delay_periods: 0
duration: 10.0
seed: 0
metrics: {transient: 6.0}
