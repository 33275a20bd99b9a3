# Section 5.2 of the paper (Table 2): base jitter plus signal interference. d_s(t) ~ U[0, 10]^3
# N·m is "added on the basis of the output control signal of the controller". As
# docs/equations.md ('The experiments', 5.2) reads it: with λ on the left of (15) and d_s added
# to τ their means would cancel; by default both push the same way (sign -1 on both), a 10 N·m mean disturbance. Other choices as in 5.1.
name: paper_5_2_jitter_interference
description: Paper 5.2, base jitter and signal interference, U[0, 10] N·m each.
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
duration: 20.0
seed: 0
metrics: {transient: 2.0}
