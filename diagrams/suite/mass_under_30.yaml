# Suite: the controllers believe every link is 30 % lighter than it is (controller_model.mass_scale
# 0.7), no noise. The residual is state-dependent (gravity, inertia and Coriolis errors along the
# trajectory): what a learning compensator is adopted for. Transient window: t >= 4 s.
name: mass_under_30
description: Controller masses -30 %, sinusoid per joint, no noise.
arm: !PaperArmConfig {}
reference: {amplitude: [1.0, 0.8, 0.8], angular_frequency: [1.0, 1.5, 2.0], phase: [0.0], offset: [0.0, 0.3, -0.3]}
initial_state: {on_reference: true}
controller: t2
controller_model: {mass_scale: 0.7}
duration: 20.0
metrics: {transient: 4.0}
logging: {model_residual: true}
