# Suite: a generated 7-link chain (5 kg, 0.4 m links, joint axes alternating z / -y) under
# 5.2-like noise scaled to its size: base jitter and signal interference U[0, d_i] with d_i =
# 10 N·m · h_ii / 72.9 (h_ii the chain's mass-matrix diagonal at q = 0, 72.9 kg·m² the paper
# arm's joint 1), i.e. the acceleration disturbance 5.2 gives the paper arm's base joint.
# q_d = 0.5 sin t on every joint. Transient window: t >= 2 s.
name: chain7_noise
description: 7-link chain, 5.2-like jitter and interference scaled to its inertia.
arm: !SerialChainConfig {num_links: 7}
reference: {amplitude: [0.5], angular_frequency: [1.0], phase: [0.0], offset: [0.0]}
initial_state: {on_reference: true}
controller: t2
disturbances:
  base_jitter: {enabled: true, low: [0.0], high: [12.0, 8.0, 4.5, 2.5, 1.0, 0.35, 0.1], sign: -1.0}
  signal_interference: {enabled: true, low: [0.0], high: [12.0, 8.0, 4.5, 2.5, 1.0, 0.35, 0.1],
                        sign: -1.0}
duration: 20.0
metrics: {transient: 2.0}
logging: {model_residual: true}
