# Suite: the control. Paper 5.2 as in diagrams/paper_5_2_jitter_interference.yaml (base jitter
# + signal interference, U[0, 10] N·m each, q_d = sin t, exact model): the case every default
# was first chosen on. Transient window: t >= 2 s.
name: control_paper_5_2
description: Paper 5.2, base jitter and signal interference, U[0, 10] N·m each.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0], angular_frequency: [1.0], phase: [0.0], offset: [0.0]}
initial_state: {on_reference: true}
controller: t2
disturbances:
  base_jitter: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
  signal_interference: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
duration: 20.0
metrics: {transient: 2.0}
logging: {model_residual: true}
