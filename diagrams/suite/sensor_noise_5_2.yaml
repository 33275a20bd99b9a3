# Suite: paper 5.2 (base jitter + signal interference, U[0, 10] N·m each) with sensor noise on
# top: Gaussian, 1 mrad on positions and 0.01 rad/s on velocities, resampled every period. The
# case interval type-2 sets are supposed to help with. Transient window: t >= 2 s, as 5.2.
name: sensor_noise_5_2
description: Paper 5.2 plus position and velocity measurement noise.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0], angular_frequency: [1.0], phase: [0.0], offset: [0.0]}
initial_state: {on_reference: true}
controller: t2
disturbances:
  base_jitter: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
  signal_interference: {enabled: true, low: [0.0], high: [10.0], sign: -1.0}
  measurement_noise: {position_std: [0.001], velocity_std: [0.01]}
duration: 20.0
metrics: {transient: 2.0}
logging: {model_residual: true}
