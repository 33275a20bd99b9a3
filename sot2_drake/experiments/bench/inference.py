"""Part 3 of the bench: IT2 inference and type reduction against pyit2fls (agreement and
speed)."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sot2_drake.core.fuzzy.inference import network_output
from sot2_drake.core.fuzzy.network import FuzzyParameters, RuleBank, kernel_unsupported_reason
from sot2_drake.experiments.bench.common import (
    ACTIVE_RULES,
    ARMS,
    PYIT2FLS_HINT,
    BenchSettings,
    fill_bank,
    interleaved,
    reference_state,
)
from sot2_drake.scenario.schema import (
    Scenario,
)


def _cycling(fn: Callable, arguments: Sequence[tuple]) -> Callable[[], object]:
    """A call of ``fn`` with the next argument tuple, round and round."""
    it = itertools.cycle(arguments)
    return lambda: fn(*next(it))


def pyit2fls_status() -> tuple[Any, str]:
    """(the pyit2fls module or None, a one-line message)."""
    try:
        import matplotlib

        matplotlib.use("Agg")  # pyit2fls imports pyplot
        import pyit2fls
    except ImportError:
        return None, f"pyit2fls not installed: IT2 comparison skipped ({PYIT2FLS_HINT})"
    version = importlib.metadata.version("pyit2fls")
    return pyit2fls, f"pyit2fls {version}"


def pyit2fls_system(module: Any, bank: RuleBank, params: FuzzyParameters, algorithm=None):
    """Our rule base (network 0 of ``bank``) as a pyit2fls IT2 TSK system: per rule and input
    ``IT2FS_Gaussian_UncertStd`` with mean c, std σ and spread 2Δσ (stds σ ± Δσ, the upper
    membership the wider), product t-norm, constant consequents ω. Returns (system, names)."""
    tsk = module.IT2TSK(module.product_t_norm, module.max_s_norm)
    if algorithm is not None:
        tsk.algorithm = algorithm
    d, m = params.n_inputs, params.n_outputs
    inputs = [f"x{i}" for i in range(d)]
    outputs = [f"y{j}" for j in range(m)]
    for name in inputs:
        tsk.add_input_variable(name)
    for name in outputs:
        tsk.add_output_variable(name)
    domain = np.linspace(-1.0, 1.0, 3)  # only used by pyit2fls for plotting
    spread = 2.0 * params.footprint_vector
    zero_slopes = dict.fromkeys(inputs, 0.0)
    for rule in np.flatnonzero(bank.active[0]):
        c, s, w = bank.centers[0, rule], bank.widths[0, rule], bank.weights[0, rule]
        antecedent = [
            (name, module.IT2FS_Gaussian_UncertStd(domain, [c[i], s[i], spread[i], 1.0]))
            for i, name in enumerate(inputs)
        ]
        consequent = [(name, {"const": float(w[j]), **zero_slopes})
                      for j, name in enumerate(outputs)]
        tsk.add_rule(antecedent, consequent)
    return tsk, inputs, outputs


def bench_pyit2fls(scenario: Scenario, settings: BenchSettings) -> dict[str, Any]:
    """Part 3: our IT2 inference (``network_output``, each reducer) against pyit2fls's IT2 TSK
    on the same rule bases and inputs: times, speed-ups and agreement."""
    module, message = pyit2fls_status()
    out: dict[str, Any] = {"available": module is not None, "message": message}
    if module is None:
        return out
    import pyit2fls.pyit2fls as core

    out["typereduction_c_extension"] = bool(getattr(core, "isThereTypereduction", False))
    reducers = ("q_factor", "nie_tan", "karnik_mendel")

    def nie_tan(intervals, params=()):
        y = core.NT_algorithm(intervals)
        return y, y

    sizes = [(arm, n, k) for arm, n in ARMS.items() for k in ACTIVE_RULES]
    cases: dict[str, Callable[[], object]] = {}
    agreement = {"karnik_mendel_vs_eiasc": 0.0, "nie_tan_vs_nt": 0.0,
                 "q_factor_vs_eiasc_not_same_reduction": 0.0}
    rng = np.random.default_rng(3)
    for arm, n, k in sizes:
        fuzzy = dataclasses.replace(scenario.fuzzy, max_rules=k)  # R = K: the same rule base
        # the inference settings of each reducer (what network_output reads)
        ours = {r: dataclasses.replace(fuzzy, type_reducer=r).parameters(n, True)[0].base
                for r in reducers}
        p = ours["karnik_mendel"]
        x0, x_d, _ = reference_state(n, rng)
        features = np.concatenate([x_d - x0, x0])[None, :]
        bank = fill_bank(p, features, k, rng)
        tsk, names, outputs = pyit2fls_system(module, bank, p)
        tsk_nt, _, _ = pyit2fls_system(module, bank, p, algorithm=nie_tan)
        theta = p.initial_width_vector
        xs, dicts = [], []
        for _ in range(settings.agreement_inputs):
            rule = rng.integers(k)
            x = bank.centers[0, rule] + rng.normal(0.0, 1.0, p.n_inputs) * theta
            xs.append(x[None, :])
            dicts.append({name: float(v) for name, v in zip(names, x, strict=True)})
        for x, inputs in zip(xs, dicts, strict=True):
            theirs = np.array([tsk.evaluate(inputs)[o] for o in outputs], dtype=float)
            theirs_nt = np.array([tsk_nt.evaluate(inputs)[o] for o in outputs], dtype=float)
            y = {r: network_output(bank, x, ours[r])[0] for r in reducers}
            for key, a, b in (("karnik_mendel_vs_eiasc", y["karnik_mendel"], theirs),
                              ("nie_tan_vs_nt", y["nie_tan"], theirs_nt),
                              ("q_factor_vs_eiasc_not_same_reduction", y["q_factor"], theirs)):
                agreement[key] = max(agreement[key], float(np.max(np.abs(a - b))))
        cases[f"pyit2fls/{arm}/{k}"] = _cycling(tsk.evaluate, [(i,) for i in dicts])
        for r in reducers:
            cases[f"{r}/{arm}/{k}"] = _cycling(network_output, [(bank, x, ours[r]) for x in xs])
    times = interleaved(cases, settings.pyit2fls_samples, max(1, settings.pyit2fls_samples // 4),
                        seed=4, warmup=2)
    rows = []
    for arm, n, k in sizes:
        theirs = float(np.median(times[f"pyit2fls/{arm}/{k}"]))
        row = {"arm": arm, "dof": n, "rules": k, "max_rules": k,
               "inputs": 4 * n, "pyit2fls_median_us": theirs}
        for r in reducers:
            ours_t = float(np.median(times[f"{r}/{arm}/{k}"]))
            row[f"{r}_median_us"] = ours_t
            row[f"{r}_speedup"] = theirs / ours_t
        rows.append(row)
    out["cases"] = rows
    out["agreement_inputs"] = settings.agreement_inputs * len(sizes)
    out["agreement_max_abs_diff"] = agreement
    # which path network_output took: the compiled kernel (numba) or the NumPy reference
    out["compiled"] = {r: ours[r].kernel != "numpy" and kernel_unsupported_reason(ours[r]) is None
                       for r in reducers}
    out["note"] = (
        "pyit2fls IT2TSK: EIASC type reduction, output (y_l + y_r)/2 = our karnik_mendel; "
        "its NT_algorithm (swapped in as IT2TSK.algorithm) = our nie_tan; our q_factor has no "
        "pyit2fls counterpart"
    )
    return out


# --------------------------------------------------------------------------------------------
# Part 4: scaling
