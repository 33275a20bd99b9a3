# Memory (docs/fuzzy.md, 'Memory: does the structure pay on a revisiting task?'):
# 150 s of minimum-jerk moves among K = 5 fixed waypoints in joint space,
# visited in a random order with repeats, on a generated 4-link chain
# (5 kg, 0.4 m links, axes z / -y alternating, rotors 0.5 kg·m²), controller masses -30 %.
# Drawn by examples/memory_task.py (numpy.random.default_rng(26)): each point uniform in
# [-1, 1] rad per joint, any two >= 0.8 rad apart; the next point uniform among the
# other K - 1; moves 1.5-2.5 s (uniform), rests 0.3 s.
# Regenerate: python examples/memory_task.py write
#   p0 = [-0.017, -0.531, -0.865, 0.426]
#   p1 = [0.626, 0.097, 0.269, -0.662]
#   p2 = [0.109, -0.648, 0.013, -0.316]
#   p3 = [0.925, 0.04, -0.595, -0.485]
#   p4 = [0.101, 0.696, -0.326, 0.809]
# visits per point: p0 11, p1 13, p2 9, p3 20, p4 14 (66 moves).
# RMSE window: the last third, t >= 100 s.
name: revisit_chain4_mass_under_30
description: A 4-link chain with rotors revisiting 5 fixed waypoints for 150 s, masses -30 %.
arm: !SerialChainConfig {num_links: 4, rotor_inertia: [0.5]}
reference: !MinimumJerkConfig
  waypoints: [&p3 [0.925, 0.04, -0.595, -0.485], &p4 [0.101, 0.696, -0.326, 0.809],
              &p0 [-0.017, -0.531, -0.865, 0.426], *p3, *p4, *p0, *p4,
              &p2 [0.109, -0.648, 0.013, -0.316], &p1 [0.626, 0.097, 0.269, -0.662], *p3,
              *p2, *p0, *p2, *p3, *p4, *p1, *p0, *p4, *p3, *p2, *p0, *p3, *p2, *p0, *p4,
              *p3, *p0, *p2, *p3, *p4, *p1, *p3, *p1, *p4, *p3, *p4, *p3, *p2, *p4, *p3,
              *p1, *p0, *p1, *p2, *p3, *p2, *p1, *p3, *p0, *p3, *p4, *p3, *p4, *p1, *p0,
              *p1, *p4, *p0, *p3, *p1, *p3, *p4, *p1, *p3, *p1, *p3, *p1]
  durations: [2.42, 2.43, 2.45, 2.2, 1.74, 1.76, 1.96, 1.56, 2.13, 2.38, 2.21, 2.12, 1.97,
              1.61, 1.56, 1.81, 1.78, 2.2, 1.74, 2.18, 1.99, 2.43, 2.1, 2.12, 2.01, 2.01,
              2.34, 1.72, 2.47, 2.37, 1.86, 2.2, 1.7, 1.74, 1.99, 1.7, 1.82, 1.53, 2.14,
              2.18, 2.13, 1.96, 1.75, 1.72, 1.77, 2.28, 1.9, 1.81, 1.79, 2.47, 2.42, 1.63,
              1.73, 2.5, 2.41, 2.22, 1.85, 1.78, 1.57, 1.51, 1.57, 1.87, 2.12, 2.39, 2.16,
              1.97]
  dwell: [0.3]
initial_state: {on_reference: true}
controller: t2
controller_model: {mass_scale: 0.7}
duration: 150
metrics: {transient: 100}
logging: {model_residual: true}
