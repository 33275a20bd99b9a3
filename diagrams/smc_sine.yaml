# The paper's arm (Table 1) under the sliding-mode controller alone, no disturbance:
# q_d = sin t on every joint, Λ = 5, P = 50, 1 ms control period, 20 s, starting on the reference.
name: smc_sine
description: Paper arm, sliding-mode control, q_d = sin t, exact model, no disturbance.
arm: !PaperArmConfig {}
reference:
  amplitude: [1.0]
  angular_frequency: [1.0]
  phase: [0.0]
  offset: [0.0]
initial_state:
  on_reference: true
controller: smc
control_period: 0.001
smc:
  surface_gain: [5.0]
  feedback_gain: [50.0]
duration: 20.0
seed: 0
metrics:
  transient: 2.0
