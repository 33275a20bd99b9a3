# Real arm: Universal Robots UR5 (6 DOF, 20.99 kg) from example-robot-data
# (pip install 'sot2-drake[robots]'). Written by one rule for every arm of diagrams/robots/:
# - reference: per joint q_d = A sin(t) + c, c the middle of the joint's URDF limits (0 for a
#   joint with a 2π range or more), A = min(0.5 rad, a quarter of the range), so the reference
#   keeps a quarter of the range (or more) away from each limit and |q̇_d| <= 0.5 rad/s (inside
#   every velocity limit);
# - rotor inertia (reflected, kg·m²; the URDF has none): 0.1 on every joint, MuJoCo Menagerie's UR5e
#   armature (universal_robots_ur5e/ur5e.xml; "not carefully tuned", its README says; no
#   manufacturer value found): RobotSpec.rotor_inertia in sot2_drake/systems/robots.py; without one
#   the wrist links (h_ii down to 1e-4 kg·m²) make the loop too stiff for the 1 ms step and xarm7,
#   kinova, z1 diverge;
# - disturbances: 5.2's base jitter and signal interference, each U[0, 2 % of the joint's URDF
#   effort limit] (N·m), both opposing the torque;
# - gains: Λ = 10/s and P_i = ω h_ii with ω = smc.feedback_bandwidth = 50/s and h_ii the
#   model's mass-matrix diagonal at q = 0 (ω·control_period = 0.05; the matched idc/pid gains
#   follow from Λ and P); the fuzzy compensator runs its defaults (its rate in the arm's
#   units, learning_fraction; an earlier version set eta_weight 0.01 because
#   with a guessed 0.1 kg·m² rotor inertia on panda t2 saturated joint 2 for 39 % of the time:
#   with the documented rotor inertias no joint saturates);
# - torques saturate at the URDF effort limits ([150, 150, 150, 28, 28, 28] N·m); `run` prints the
#   fraction of time at the limit per joint, the JSON has saturated_fraction.
name: robot_ur5
description: Universal Robots UR5, sinusoid inside the joint limits, 5.2-like noise at 2 % of effort.
arm: !RobotConfig {name: ur5, rotor_inertia: [0.1]}
reference: {amplitude: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5], angular_frequency: [1.0], phase: [0.0],
            offset: [0, 0, 0, 0, 0, 0]}
initial_state: {on_reference: true}
controller: t2
smc: {surface_gain: [10.0], feedback_bandwidth: 50.0}
disturbances:
  base_jitter: {enabled: true, low: [0.0], high: [3, 3, 3, 0.56, 0.56, 0.56], sign: -1.0}
  signal_interference: {enabled: true, low: [0.0], high: [3, 3, 3, 0.56, 0.56, 0.56], sign: -1.0}
duration: 10.0
metrics: {transient: 2.0}
