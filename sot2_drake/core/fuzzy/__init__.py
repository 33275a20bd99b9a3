"""The self-organizing interval type-2 fuzzy network, eqs. (27)-(38), without Drake.

Each part has its NumPy reference and, where the compensator's period needs speed, its compiled
twin of the same name with ``_kernel`` (numba; the shim is :mod:`sot2_drake.core.jit`); the
tests hold each pair equal to round-off. The map from the paper's equations to these files is
``docs/equations.md``.

=====================  ======================================  ==============================
part                   reference (NumPy)                       compiled twin
=====================  ======================================  ==============================
shared types           :mod:`.network` (the rule bank, the
                       inference parameters, the results)
inference (27)-(30)    :mod:`.inference`                       :mod:`.inference_kernel`
type reduction (29)    :mod:`.type_reduction`                  :mod:`.type_reduction_kernel`
the cycle (31)-(38)    :mod:`.cycle` (its options in           :mod:`.cycle_kernel`
                       :mod:`.options`)
the composite fit      :mod:`.composite`                       :mod:`.composite_kernel`
its samples            :mod:`.sample`                          :mod:`.sample_kernel`
the network's inputs   :mod:`.inputs`                          :mod:`.inputs_kernel`
the whole period       :mod:`.period`                          :mod:`.period_kernel`
=====================  ======================================  ==============================

How to change a learning rule (its reference, its compiled twin, its option): ``docs/layout.md``.
"""
