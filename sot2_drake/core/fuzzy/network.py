"""The fuzzy network's shared types: the rule bank, the inference parameters, the cycle's result,
used alike by the NumPy references and the compiled kernels (the conventions: the
:mod:`sot2_drake.core.fuzzy.inference` docstring).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from sot2_drake.core.jit import AVAILABLE

TYPE_REDUCERS = ("q_factor", "nie_tan", "karnik_mendel")
INDEX_READINGS = ("ratio", "literal")
NEW_RULE_WIDTHS = ("preset", "newest")
AT_CAPACITY = ("skip", "replace_least_active")
NEW_RULE_WEIGHTS = ("error", "output_plus_error")
KERNELS = ("auto", "numpy", "numba")

TINY_SUM = 1e-250
"""Below this firing sum the normalisation (28) switches to the max-shifted form."""

KM_TIE = 2.0**-40
"""The Karnik-Mendel ties' tolerance (:mod:`sot2_drake.core.fuzzy.type_reduction`)."""

IndexFunction = Callable[[np.ndarray, float, np.ndarray], Any]



@dataclass(eq=False, slots=True)
class RuleBank:
    """Fixed-capacity rule bank of ``B`` independent networks.

    Attributes:
        centers: ``(B, R, d)`` rule centres ``c_ij``.
        widths: ``(B, R, d)`` rule widths ``σ_ij`` (the footprint ``Δσ`` lives in the params).
        weights: ``(B, R, m)`` consequents ``ω_jυ``.
        active: ``(B, R)`` bool mask of the rules in use.
        q: ``(B,)`` q-factor type-reduction coefficient of each network, eq. (30).
        cycle: number of control cycles done so far (shared by the batch).
    """

    centers: np.ndarray
    widths: np.ndarray
    weights: np.ndarray
    active: np.ndarray
    q: np.ndarray
    cycle: int = 0

    @classmethod
    def empty(cls, batch: int, max_rules: int, n_inputs: int, n_outputs: int,
              q: float | np.ndarray = 0.5, width: float | np.ndarray = 1.0) -> RuleBank:
        """A bank with no active rule; inactive rows get zero centres/weights and ``width``."""
        widths = np.empty((batch, max_rules, n_inputs))
        widths[...] = np.asarray(width, dtype=float)
        q_arr = np.empty(batch)
        q_arr[...] = np.asarray(q, dtype=float)
        return cls(np.zeros((batch, max_rules, n_inputs)), widths,
                   np.zeros((batch, max_rules, n_outputs)),
                   np.zeros((batch, max_rules), dtype=bool), q_arr, 0)

    @property
    def num_rules(self) -> np.ndarray:
        """``(B,)`` number of active rules ``K`` of each network."""
        return self.active.sum(axis=1)

    def copy(self) -> RuleBank:
        """A deep copy (no shared arrays)."""
        return RuleBank(self.centers.copy(), self.widths.copy(), self.weights.copy(),
                        self.active.copy(), self.q.copy(), int(self.cycle))

    @staticmethod
    def state_size(batch: int, max_rules: int, n_inputs: int, n_outputs: int) -> int:
        """Length of :meth:`pack`'s vector."""
        return batch * max_rules * (2 * n_inputs + n_outputs + 1) + batch + 1

    def pack(self) -> np.ndarray:
        """Flat float vector: centres, widths, weights, active (0/1), q, cycle (lossless)."""
        return np.concatenate((self.centers.ravel(), self.widths.ravel(), self.weights.ravel(),
                               self.active.ravel().astype(float), self.q.ravel(),
                               (float(self.cycle),)))

    @classmethod
    def unpack(cls, vector: np.ndarray, batch: int, max_rules: int, n_inputs: int,
               n_outputs: int, copy: bool = True) -> RuleBank:
        """Inverse of :meth:`pack`. With ``copy=True`` (the default) the result shares no memory
        with ``vector``; with ``copy=False`` the float matrices are read-only views into it (the
        fast path of ``cycle.evolving_step``, which never writes into its input bank)."""
        v = np.asarray(vector, dtype=float).ravel()
        b, r, d, m = batch, max_rules, n_inputs, n_outputs
        brd, brm, br = b * r * d, b * r * m, b * r
        size = cls.state_size(b, r, d, m)
        if v.size != size:
            raise ValueError(f"vector must have length {size}, got {v.size}")
        if not copy:
            v = v.view()
            v.flags.writeable = False
        c = v[:brd].reshape(b, r, d)
        s = v[brd : 2 * brd].reshape(b, r, d)
        w = v[2 * brd : 2 * brd + brm].reshape(b, r, m)
        tail = 2 * brd + brm
        q = v[tail + br : tail + br + b]
        if copy:
            c, s, w, q = c.copy(), s.copy(), w.copy(), q.copy()
        return cls(c, s, w, v[tail : tail + br].reshape(b, r) > 0.5, q, int(round(float(v[-1]))))


def _as_vector(value: Any, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr.copy()


def check_int(value: Any, name: str, minimum: int) -> None:
    """ValueError naming ``name`` unless ``value`` is an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def check_choices(obj: Any, *choices: tuple[str, tuple[str, ...]]) -> None:
    """ValueError for the first ``(name, options)`` whose attribute of ``obj`` is not one of
    ``options``."""
    for name, options in choices:
        if getattr(obj, name) not in options:
            raise ValueError(f"{name} must be one of {options}, got {getattr(obj, name)!r}")


def check_ranges(obj: Any, *ranges: tuple[str, Callable[[Any], bool], str]) -> None:
    """ValueError for the first ``(label, valid, bounds)`` whose attribute of ``obj`` (the
    label's first word) is not a real number with ``valid(value)``."""
    for label, valid, bounds in ranges:
        value = getattr(obj, label.split()[0])
        if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and valid(value)):
            raise ValueError(f"{label} must be {bounds}, got {value!r}")


def _finite_positive(value: float) -> bool:
    return 0.0 < value < math.inf


def _finite_nonnegative(value: float) -> bool:
    return 0.0 <= value < math.inf


@dataclass(frozen=True, kw_only=True, eq=False)
class FuzzyParameters:
    """The inference settings and the paper's options of the self-organizing IT2 fuzzy network
    (eqs. (27)-(38); the cycle's own: :class:`~sot2_drake.core.fuzzy.options.EvolvingParameters`).
    The paper prints no numerical default: these are placeholders the ``fuzzy:`` presets set.

    Attributes:
        n_inputs, n_outputs, batch: ``d`` and ``m`` of each of ``B`` independent networks.
        initial_width: ``θ_M`` per input dimension, ``(d,)`` or scalar, ``> 0``.
        footprint: ``Δσ`` of (27), scalar or ``(d,)``, ``0 <= Δσ < θ_M`` (0: type-1).
        max_rules: ``R >= 1``, the bank's capacity.
        min_width_margin: ``> 0``; after every update ``σ_ij >= Δσ_i + margin·θ_M,i`` (a floor
            below ``θ_M``).
        q, type_reducer: q of (30) in ``[0, 1]``; ``"q_factor"`` (30), ``"nie_tan"`` or
            ``"karnik_mendel"``.
        index: (33) read as ``"ratio"`` ``k_d = ρ1/(ρ1+ρ2+ε)``, ``"literal"``
            ``k_d = (K-1)² ln²T_g / (2 K T_g)``, or a callable
            ``index(num_rules (B,), T_g (float, guarded), rho2 (B,)) -> k_d (B,)``.
        alpha_grow, alpha_prune: grow when ``k_d < α1``, prune when ``k_d > α2``,
            ``0 < α1 < α2 < 1``.
        eta_center, eta_width, eta_weight: ``η_c, η_θ, η_ω`` per control cycle (38).
        new_rule_width: ``"preset"`` (``θ_M``) or ``"newest"`` (the newest rule's), (35).
        epsilon: ``ε > 0`` of the ratio index.
        at_capacity: ``"skip"`` or ``"replace_least_active"``.
        new_rule_weight, weight_limit: the paper's new consequent (``"error"``, (35), or
            ``"output_plus_error"``) and ``|ω| <= weight_limit``; the cycle reads its own.
        experience_scale: ``e_s > 0``: the index sees ``ρ2 = ½ Σ (e/e_s)²`` (ρ1 (31) is a pure
            number, ρ2 (32) in rad²; ``e_s = 1`` is the paper's literal ρ2); the index only.
        kernel: ``"auto"`` (compiled where :func:`kernel_unsupported_reason` allows, else
            NumPy), ``"numpy"`` or ``"numba"`` (``ValueError`` where it cannot run); the same
            results to round-off.
    """

    n_inputs: int
    n_outputs: int
    initial_width: Any
    footprint: Any
    batch: int = 1
    max_rules: int = 10
    min_width_margin: float = 1e-3
    q: float = 0.5
    type_reducer: str = "q_factor"
    index: str | IndexFunction = "ratio"
    alpha_grow: float = 0.25
    alpha_prune: float = 0.75
    eta_center: float = 1e-3
    eta_width: float = 1e-3
    eta_weight: float = 1e-2
    new_rule_width: str = "preset"
    epsilon: float = 1e-12
    at_capacity: str = "skip"
    new_rule_weight: str = "error"
    experience_scale: float = 1.0
    weight_limit: float = math.inf
    kernel: str = "auto"
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("n_inputs", "n_outputs", "batch", "max_rules"):
            check_int(getattr(self, name), name, 1)
        d = int(self.n_inputs)
        theta = _as_vector(self.initial_width, d, "initial_width (θ_M)")
        if np.any(theta <= 0):
            raise ValueError(f"initial_width (θ_M) must be > 0, got {theta}")
        dsig = _as_vector(self.footprint, d, "footprint (Δσ)")
        if np.any(dsig < 0):
            raise ValueError(f"footprint (Δσ) must be >= 0, got {dsig}")
        if np.any(dsig >= theta):
            raise ValueError(f"footprint (Δσ) must be < every initial_width, got footprint "
                             f"{dsig} and initial_width {theta}")
        check_ranges(
            self, ("min_width_margin", _finite_positive, "a finite number > 0"),
            ("q", lambda v: 0.0 <= v <= 1.0, "in [0, 1]"),
            ("alpha_grow (α1)", lambda v: 0.0 < v < 1.0, "in (0, 1)"),
            ("alpha_prune (α2)", lambda v: 0.0 < v < 1.0, "in (0, 1)"),
            *((name, _finite_nonnegative, "a finite number >= 0")
              for name in ("eta_center", "eta_width", "eta_weight")),
            ("epsilon", _finite_positive, "a finite number > 0"),
            ("weight_limit", lambda v: v > 0, "> 0 (inf for none)"),
            ("experience_scale", _finite_positive, "a finite number > 0"))
        floor = dsig + self.min_width_margin * theta
        if np.any(floor >= theta):
            raise ValueError("min_width_margin too large: the width floor Δσ + margin·θ_M must "
                             f"stay below initial_width, got floor {floor} and initial_width "
                             f"{theta}")
        if not (callable(self.index) or self.index in INDEX_READINGS):
            raise ValueError(f"index must be one of {INDEX_READINGS} or a callable, got "
                             f"{self.index!r}")
        a1, a2 = self.alpha_grow, self.alpha_prune
        if not a1 < a2:
            raise ValueError(f"alpha_grow (α1) must be < alpha_prune (α2), got {a1!r} >= {a2!r}")
        check_choices(self, ("type_reducer", TYPE_REDUCERS), ("new_rule_width", NEW_RULE_WIDTHS),
                      ("at_capacity", AT_CAPACITY), ("new_rule_weight", NEW_RULE_WEIGHTS),
                      ("kernel", KERNELS))
        if self.kernel == "numba":
            reason = kernel_unsupported_reason(self)
            if reason is not None:
                raise ValueError(f"kernel='numba' cannot be used: {reason}")

        # Derived constants for the hot path (read-only; pre-broadcast to full shapes because
        # same-shape NumPy operations are much cheaper than broadcasting ones on tiny arrays).
        b, r = int(self.batch), int(self.max_rules)
        pm = np.stack((dsig, -dsig))[:, None, :]  # ±Δσ for the (upper, lower) branches
        constants = {"theta": theta, "footprint": dsig,
                     "floor": np.ascontiguousarray(np.broadcast_to(floor, (b, r, d))),
                     "pm": np.ascontiguousarray(np.broadcast_to(pm, (b, 2, r, d)))}
        for arr in constants.values():
            arr.flags.writeable = False
        self._cache.update(constants)
        self._cache["shape"] = (b, r, d)

    @property
    def footprint_vector(self) -> np.ndarray:
        """``Δσ`` as a ``(d,)`` array."""
        return self._cache["footprint"].copy()

    @property
    def initial_width_vector(self) -> np.ndarray:
        """``θ_M`` as a ``(d,)`` array."""
        return self._cache["theta"].copy()

    @property
    def width_floor(self) -> np.ndarray:
        """``(d,)`` lower bound ``Δσ + min_width_margin·θ_M`` applied to ``σ`` after updates."""
        return self._cache["floor"][0, 0].copy()

    def new_bank(self) -> RuleBank:
        """An empty bank of the configured shape (inactive widths = ``θ_M``, q = ``self.q``)."""
        return RuleBank.empty(self.batch, self.max_rules, self.n_inputs, self.n_outputs, self.q,
                              self._cache["theta"])


class PackedEvolvingResult(NamedTuple):
    """:func:`sot2_drake.core.fuzzy.cycle.evolving_step_packed`'s result: the bank in
    :meth:`RuleBank.pack` layout, the activity ``(B·R,)``, the output ``(B, m)``, the index,
    the change (int8) and the rule counts (floats)."""

    vector: np.ndarray
    activity: np.ndarray
    y: np.ndarray
    k_d: np.ndarray
    change: np.ndarray
    num_rules: np.ndarray
    covariance: np.ndarray | None = None
    """``(B·(R+G)·P·P,)`` the covariances with ``residual_learning`` (else None)."""
    fit: np.ndarray | None = None
    """``(B·(R+G)·P·m,)`` the fitted consequents, likewise."""


def numba_available() -> bool:
    """Whether numba can be imported (the compiled kernel can run at all)."""
    return AVAILABLE


def kernel_unsupported_reason(params: FuzzyParameters) -> str | None:
    """``None`` if the compiled kernels can run ``params``, else why not: numba missing, or a
    callable ``index`` (they implement every other option)."""
    if not AVAILABLE:
        return "numba is not installed (pip install 'numba>=0.60')"
    if callable(params.index):
        return f"index={params.index!r} is not supported by the kernel ({INDEX_READINGS})"
    return None
