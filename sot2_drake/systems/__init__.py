"""Drake systems and diagram fragments, each a thin adapter over the core.

Arms as MultibodyPlants (the paper's arm, generated chains, URDF/SDFormat files) and their
friction; the sliding-mode controller; the fuzzy compensator (a LeafSystem whose discrete state
is the rule bank); the disturbances of the paper's Section 5 (docs/equations.md, 'The
experiments'); references; the baseline controllers and the registry that builds any controller
by name. Imports only :mod:`sot2_drake.core` below it.
"""
