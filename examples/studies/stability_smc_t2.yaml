# A stability map: the sliding-mode gains P (feedback_gain) × Λ (surface_gain) under
# scenario 5.2 for smc and t2, 10 s runs. Each heatmap
# (paper_5_2_jitter_interference_{smc,t2}_heatmap.png) marks with × the cells where a run
# diverged (|e| beyond metrics.divergence_bound) or failed:
#
#     sot2-drake sweep examples/studies/stability_smc_t2.yaml
name: stability_smc_t2
description: Scenario 5.2, smc and t2 over P x Lambda, where the loop stays stable.
scenarios: [../../diagrams/paper_5_2_jitter_interference.yaml]
controllers: [smc, t2]
seeds: [0]
duration: 10.0
grid:
  smc.feedback_gain: [1.0, 5.0, 20.0, 50.0, 200.0]
  smc.surface_gain: [0.2, 1.0, 5.0, 20.0, 100.0]
