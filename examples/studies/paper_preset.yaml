# The sweep behind the paper preset's rates (README, "The paper preset"): scenario 5.2 with
# T2-SOFNNEC over the weight learning rate η_ω and the index's experience scale e_s, seed 0,
# 20 s runs, RMSE after t >= 2 s. sweep.md lists the 21 points best first and
# paper_5_2_jitter_interference_t2_heatmap.png maps them (SMC alone: `sot2-drake run
# diagrams/paper_5_2_jitter_interference.yaml --controller smc`). It replaces the script
# examples/sweep_paper_preset.py (the same grid, on a process pool of its own):
#
#     sot2-drake sweep examples/studies/paper_preset.yaml
name: paper_preset
description: Scenario 5.2, t2 with the paper preset, eta_weight x experience_scale.
scenarios: [../../diagrams/paper_5_2_jitter_interference.yaml]
controllers: [t2]
seeds: [0]
grid:
  fuzzy.eta_weight: [0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0]
  fuzzy.experience_scale: [0.03, 0.1, 1.0]
