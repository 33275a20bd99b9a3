# Memory (docs/fuzzy.md, 'Memory: does the structure pay on a revisiting task?'):
# 150 s of minimum-jerk moves among K = 15 fixed waypoints in joint space,
# visited in a random order with repeats, on the paper arm, controller masses -30 %:
# more regions than rules the 5-point task grows, to see max_rules bind.
# Drawn by examples/memory_task.py (numpy.random.default_rng(26)): each point uniform in
# [-1, 1] rad per joint, any two >= 0.5 rad apart; the next point uniform among the
# other K - 1; moves 1.5-2.5 s (uniform), rests 0.3 s.
# Regenerate: python examples/memory_task.py write
#   p0 = [-0.017, -0.531, -0.865]
#   p1 = [0.426, 0.626, 0.097]
#   p2 = [0.269, -0.662, 0.109]
#   p3 = [-0.648, 0.013, -0.316]
#   p4 = [0.925, 0.04, -0.595]
#   p5 = [-0.485, 0.101, 0.696]
#   p6 = [-0.326, 0.809, -0.519]
#   p7 = [0.835, 0.458, 0.864]
#   p8 = [0.901, -0.68, 0.404]
#   p9 = [0.253, 0.352, 0.759]
#   p10 = [-0.876, 0.585, -0.384]
#   p11 = [-0.447, 0.547, 0.4]
#   p12 = [0.672, -0.996, -0.564]
#   p13 = [0.932, -0.114, 0.731]
#   p14 = [-0.591, -0.835, -0.524]
# visits per point: p0 2, p1 1, p2 3, p3 7, p4 6, p5 4, p6 7, p7 3, p8 4, p9 2, p10 6, p11 4, p12 5, p13 6, p14 7 (66 moves).
# RMSE window: the last third, t >= 100 s.
name: revisit15_mass_under_30
description: Minimum-jerk moves revisiting 15 fixed waypoints for 150 s, controller masses -30 %.
arm: !PaperArmConfig {}
reference: !MinimumJerkConfig
  waypoints: [&p7 [0.835, 0.458, 0.864], &p14 [-0.591, -0.835, -0.524],
              &p3 [-0.648, 0.013, -0.316], &p6 [-0.326, 0.809, -0.519],
              &p12 [0.672, -0.996, -0.564], &p13 [0.932, -0.114, 0.731],
              &p8 [0.901, -0.68, 0.404], *p3, &p4 [0.925, 0.04, -0.595],
              &p11 [-0.447, 0.547, 0.4], *p14, *p3, *p12, *p8,
              &p10 [-0.876, 0.585, -0.384], &p0 [-0.017, -0.531, -0.865], *p14, *p13, *p10,
              *p12, *p6, &p5 [-0.485, 0.101, 0.696], *p14, *p10, *p4, *p8, *p12, *p13,
              *p10, &p1 [0.426, 0.626, 0.097], *p6, *p4, *p7, *p14, *p11, *p7, *p10, *p14,
              *p13, *p5, *p6, &p9 [0.253, 0.352, 0.759], *p11, *p5, *p4, *p3, *p4, *p8,
              *p11, *p6, *p13, *p9, *p6, *p5, *p4, &p2 [0.269, -0.662, 0.109], *p0, *p6,
              *p3, *p2, *p12, *p10, *p3, *p2, *p14, *p3, *p13]
  durations: [2.33, 1.82, 2.28, 2.14, 2.43, 2.13, 1.56, 1.75, 2.39, 1.77, 1.84, 1.9, 2.13,
              1.79, 2.33, 2.42, 1.83, 1.73, 1.67, 2.41, 1.71, 1.85, 2.01, 1.57, 1.72,
              1.57, 1.78, 2.12, 1.85, 2.16, 2.34, 2.12, 1.87, 2.45, 1.83, 2.4, 2.07, 1.84,
              2.33, 2.47, 1.79, 1.87, 2.44, 2.4, 1.84, 1.52, 1.67, 1.79, 1.95, 2.36, 1.98,
              1.56, 1.97, 1.67, 2.44, 1.7, 1.52, 2.02, 1.64, 1.7, 2, 2.41, 2.46, 1.91,
              2.18, 2.33]
  dwell: [0.3]
initial_state: {on_reference: true}
controller: t2
controller_model: {mass_scale: 0.7}
duration: 150
metrics: {transient: 100}
logging: {model_residual: true}
