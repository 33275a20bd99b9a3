# Memory (docs/fuzzy.md, 'Memory: does the structure pay on a revisiting task?'):
# 150 s of minimum-jerk moves among K = 5 fixed waypoints in joint space,
# visited in a random order with repeats, on the paper arm, controller masses -30 %.
# Drawn by examples/memory_task.py (numpy.random.default_rng(26)): each point uniform in
# [-1, 1] rad per joint, any two >= 0.8 rad apart; the next point uniform among the
# other K - 1; moves 1.5-2.5 s (uniform), rests 0.3 s.
# Regenerate: python examples/memory_task.py write
#   p0 = [-0.017, -0.531, -0.865]
#   p1 = [0.426, 0.626, 0.097]
#   p2 = [0.269, -0.662, 0.109]
#   p3 = [-0.648, 0.013, -0.316]
#   p4 = [0.925, 0.04, -0.595]
# visits per point: p0 13, p1 11, p2 15, p3 17, p4 11 (66 moves).
# RMSE window: the last third, t >= 100 s.
name: revisit_mass_under_30
description: Minimum-jerk moves revisiting 5 fixed waypoints for 150 s, controller masses -30 %.
arm: !PaperArmConfig {}
reference: !MinimumJerkConfig
  waypoints: [&p3 [-0.648, 0.013, -0.316], &p0 [-0.017, -0.531, -0.865],
              &p4 [0.925, 0.04, -0.595], *p3, &p1 [0.426, 0.626, 0.097],
              &p2 [0.269, -0.662, 0.109], *p1, *p0, *p3, *p1, *p2, *p4, *p3, *p4, *p2, *p1,
              *p4, *p2, *p3, *p4, *p0, *p2, *p0, *p3, *p2, *p0, *p3, *p2, *p1, *p4, *p0,
              *p3, *p4, *p0, *p2, *p1, *p2, *p0, *p2, *p3, *p0, *p1, *p3, *p4, *p2, *p0,
              *p1, *p3, *p4, *p0, *p3, *p2, *p3, *p0, *p4, *p3, *p2, *p3, *p1, *p0, *p3,
              *p1, *p4, *p1, *p2, *p3, *p2]
  durations: [2.05, 1.84, 2.4, 2.42, 2.23, 2.45, 1.66, 1.74, 2.11, 1.96, 1.89, 2.13, 2.18,
              2.21, 1.69, 1.97, 1.78, 1.56, 2.29, 1.78, 2.27, 1.74, 2.24, 1.99, 2.06, 2.1,
              2.5, 2.01, 1.75, 2.34, 1.5, 2.47, 1.94, 1.86, 2.23, 1.7, 1.58, 1.99, 2.33,
              1.82, 2.28, 2.14, 2.43, 2.13, 1.56, 1.75, 2.39, 1.77, 1.84, 1.9, 2.13, 1.79,
              2.33, 2.42, 1.83, 1.73, 1.67, 2.41, 1.71, 1.85, 2.01, 1.57, 1.72, 1.57,
              1.78, 2.12]
  dwell: [0.3]
initial_state: {on_reference: true}
controller: t2
controller_model: {mass_scale: 0.7}
duration: 150
metrics: {transient: 100}
logging: {model_residual: true}
