# Section 5.1 of the paper: base jitter only. "A time-varying random matrix of [0, 10] added to
# the plant dynamics model": λ(t) ~ U[0, 10]^3 N·m on the left of (15), resampled every control
# period. The paper gives no trajectory, gains or duration: q_d = sin t on every joint, Λ = 5,
# P = 50, 1 ms, 20 s, the arm starting on the reference (q(0) = 0, q̇(0) = 1 rad/s).
# Run with --controller smc | t1 | t2 (the fuzzy parameters are the documented defaults).
name: paper_5_1_base_jitter
description: Paper 5.1, base jitter U[0, 10] N·m per joint.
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
duration: 20.0
seed: 0
metrics: {transient: 2.0}
