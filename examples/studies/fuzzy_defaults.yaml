# The main axes of the sweep behind the fuzzy compensator's general defaults (README, "How the
# general defaults were found"): every robustness-suite scenario × 3 seeds, t2 with the
# default preset over the weight learning rate η_ω and the initial width θ_M.
# examples/sweep_fuzzy_defaults.py still computes the README tables' ratios to smc (from the
# suite's runner); this study is the grid of its main axes as a sweep:
#
#     sot2-drake sweep examples/studies/fuzzy_defaults.yaml [--scheduler tcp://HOST:8786]
name: fuzzy_defaults
description: Every suite scenario, t2 over eta_weight x initial_width (default preset).
scenarios: [../../diagrams/suite/*.yaml]
controllers: [t2]
seeds: [0, 1, 2]
grid:
  fuzzy.eta_weight: [2.0, 5.0, 10.0, 20.0]
  fuzzy.initial_width: [0.3, 0.5, 1.0]
