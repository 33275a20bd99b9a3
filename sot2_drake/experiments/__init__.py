"""Experiments built on scenarios: the paper's Table 2 and Figures 7-11 (:mod:`.paper`) and the
benchmarks (:mod:`.bench`), the robustness suite (:mod:`.suite`) and studies (:mod:`.sweep`), on
one parallel engine (:mod:`.engine`, Dask distributed). Imports scenario, systems and core.
"""
