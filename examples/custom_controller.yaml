# The scenario of examples/custom_controller.py: the controller named here, my_pd, is not in
# the library; the script registers it (and MyPdConfig, the dataclass of its block under
# controllers:) before it loads this file.
name: custom_controller
description: The paper's arm, q_d = sin t on every joint, under a user's computed-torque PD.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0], angular_frequency: [1.0]}
initial_state: {on_reference: true}
controller: my_pd
controllers:
  my_pd: {kp: 100.0, kd: 20.0}   # both error poles at -10 rad/s (the defaults: -5)
control_period: 0.001
duration: 10.0
metrics: {transient: 2.0}
