"""The Drake-free core: plain NumPy (and an optional numba kernel), tested and timed alone.

The self-organizing IT2 fuzzy network of SPEC section 3 (:mod:`.fuzzy_types` its rule bank and
parameters, :mod:`.fuzzy` the inference of (27)-(30) and its gradients, :mod:`.fuzzy_learning`
one control cycle of (31)-(38), :mod:`.fuzzy_kernel` the same cycle compiled), the paper arm's
closed form (16)-(19) and kinematics (1)-(3) in :mod:`.paper_model`, tracking metrics and the
argument checks every layer above shares. Nothing here imports pydrake or any other layer of
the package.
"""
