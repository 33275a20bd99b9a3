"""The Drake-free core: plain NumPy and numba-compiled kernels, tested and timed alone.

:mod:`sot2_drake.core.fuzzy` is the self-organizing IT2 fuzzy network (eqs. (27)-(38); the map
from the paper's equations to the code is ``docs/equations.md``): each part's NumPy reference
beside its compiled twin (its package docstring has the table). Beside it: the paper arm's
closed form (16)-(19) and kinematics (1)-(3) (:mod:`.paper_model`), the compiled inverse
dynamics (:mod:`.inverse_dynamics_kernel`) and sliding-mode law (:mod:`.sliding_mode_kernel`),
the tracking signals as linear maps (:mod:`.tracking_signals`), tracking metrics
(:mod:`.metrics`), the argument checks every layer above shares (:mod:`.checks`) and the numba
shim every kernel imports (:mod:`.jit`). Nothing here imports pydrake or any other layer of the
package.
"""
