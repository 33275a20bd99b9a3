# Section 5.3 of the paper: 5.2 plus "no control signal within one second when the control
# starts": zero torque at the plant for t < 1 s, then the controller's output (docs/equations.md,
# 'The experiments', 5.3: not a pure 1 s transport delay, which would destabilise every one of
# these loops). The arm starts on the reference and falls under gravity during the outage. The
# RMSE "after transient" window starts at 3 s, after the recovery.
name: paper_5_3_outage
description: Paper 5.3, base jitter, signal interference and a 1 s control outage.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0], angular_frequency: [1.0], phase: [0.0], offset: [0.0]}
initial_state: {on_reference: true}
controller: t2
# The paper's pipeline as reproduced (README: fuzzy presets); `sot2-drake paper` also runs
# the general defaults (preset: default) beside it.
fuzzy: {preset: paper}
control_period: 0.001
smc: {surface_gain: [5.0], feedback_gain: [50.0]}
disturbances:
  base_jitter: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
  signal_interference: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
  outage_until: 1.0
  command_delay_periods: 0
duration: 20.0
seed: 0
metrics: {transient: 3.0}
