"""Experiments built on scenarios: the paper's Table 2 and Figures 7-11 (:mod:`.paper`) and the
benchmarks (:mod:`.bench`), sharing one parallel runner. Imports scenario, systems and core.
"""
