"""The Drake-free core: plain NumPy and numba-compiled kernels, tested and timed alone.

The self-organizing IT2 fuzzy network (eqs. (27)-(38); the map from the paper's equations to
the code is ``docs/equations.md``): :mod:`.fuzzy_types` its rule bank and inference
parameters, :mod:`.fuzzy` the inference (27)-(30) in NumPy and :mod:`.fuzzy_kernel_loops` its
compiled form, :mod:`.fuzzy_evolving` the one control cycle (31)-(38) and its options in NumPy
and :mod:`.fuzzy_evolving_kernel` / :mod:`.fuzzy_evolving_loops` the same cycle compiled,
:mod:`.fuzzy_composite` / :mod:`.fuzzy_evolving_fit` the composite (residual) fit,
:mod:`.type_reduction_kernel` the compiled Karnik-Mendel reducer,
:mod:`.compensator_inputs` and :mod:`.compensator_period` the compensator's whole period in one
compiled call; the paper arm's closed form (16)-(19) and kinematics (1)-(3) in
:mod:`.paper_model`, the compiled inverse dynamics and sliding-mode law, tracking metrics and
the argument checks every layer above shares. Nothing here imports pydrake or any other layer
of the package.
"""
