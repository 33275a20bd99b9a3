"""``sot2-drake bench``: how fast the controllers are, measured side by side in one run.

Four parts, each timed with interleaved repetitions (machines are shared and noisy: every case
of a part is run in short blocks, round-robin in a shuffled order, so slow phases of the
machine hit all cases alike, and ratios are taken between cases of the same run):

1. **Controller updates** (median and p99, µs): the SMC, the T2 and the T1 compensator, on the
   paper's 3-DOF arm and a 7-DOF chain, with 1, 10 and 50 active rules, along two paths:

   * ``simulator``: the periodic discrete update as Drake dispatches it. The system sits in a
     small Diagram with its inputs fed by ``ConstantVectorSource`` s; each repetition sets the
     root context's time (which invalidates the cached update) and calls
     ``Diagram.EvalUniquePeriodicDiscreteUpdate``, which runs the same event dispatch as the
     Simulator (Diagram → LeafSystem → the Python callback, its input-port ``Eval`` s through the
     diagram and its ``DiscreteValues`` writes). The update is computed, not applied, so the
     context, and with it the rule bank, is the same at every repetition.
   * ``core``: the step alone, ``fuzzy.step`` on arrays (``SlidingModeController.compute``
     for the SMC). ``t1``/``t2`` use the compiled kernel (``kernel: auto``); ``t2_numpy`` is
     the same T2 network on the NumPy reference path (``kernel: numpy``), measured in the same
     run: the before/after of the kernel.

   Banks hold exactly K active rules (filled directly: centres near the input, widths near
   θ_M, random consequents, ``cycle`` = 5000) in a capacity R = max(K, the scenario's
   ``max_rules``). The growth/pruning thresholds are set to α1 = k_d/2 and α2 = (1 + k_d)/2
   around the index k_d of that bank and input, so no timed update changes the structure; this
   is checked after timing (``change == 0`` and ``num_rules == K``).
   A decomposition of the 3-DOF, 10-rule T2 update (and of the 3-DOF SMC update) into its parts
   says where the time goes.
2. **Closed loop** of scenario 5.2 (``diagrams/paper_5_2_jitter_interference.yaml``): the
   real-time factor of ``smc``, ``t2`` and ``idc`` over rounds of (smc, t2, idc) (the order
   rotates each round; medians reported) and t2's wall time over idc's per round. One more t2
   run wraps ``FuzzyCompensator._update`` and ``SlidingModeController._update`` (patched for
   the systems of that run only) to record every update's wall and thread-CPU time: the
   longest, against the paper's 2 ms, with the garbage collections that fell inside it. A last
   t2 run with both callbacks replaced by no-ops gives the floor: the diagram's cost (plant
   integration, friction, disturbances, loggers, event dispatch) without the controllers' work.
3. **IT2 inference against pyit2fls** (optional: ``pip install 'sot2-drake[bench]'``): the same
   rule base as a pyit2fls ``IT2TSK`` (``IT2FS_Gaussian_UncertStd`` memberships with standard
   deviations σ ± Δσ, product t-norm, constant consequents = our weights). pyit2fls's IT2 TSK
   type-reduces with EIASC (an exact Karnik-Mendel algorithm) and outputs (y_l + y_r)/2: our
   ``karnik_mendel`` reducer. Swapping its ``algorithm`` for its own ``NT_algorithm`` gives our
   ``nie_tan``. Our ``q_factor`` (q = 0.5: the mean of the normalised upper and lower outputs)
   has no pyit2fls counterpart; its distance from KM is shown for information only.
4. **Scaling** of the T2 update (core and simulator) with the DOF (3, 7, 12; 10 rules) and the
   number of rules (R = K = 10, 50, 200; 3 DOF), with fitted power-law exponents, as a table
   and a PNG plot.

Speed is measured here, never in tests; ``--quick`` is a smoke run whose numbers are only
indicative.
"""

from __future__ import annotations

import dataclasses
import gc
import importlib.metadata
import itertools
import math
import os
import platform
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from sot2_drake.core.fuzzy import network_output
from sot2_drake.core.fuzzy_learning import step, step_packed
from sot2_drake.core.fuzzy_types import FuzzyParameters, RuleBank
from sot2_drake.scenario.schema import (
    MetricsConfig,
    PaperArmConfig,
    Scenario,
    SerialChainConfig,
    load_scenario,
    with_overrides,
)
from sot2_drake.scenario.wiring import build_diagram, simulate
from sot2_drake.systems.arm import paper_arm_plant, serial_chain_plant
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.smc import ArmModel, SlidingModeController

SCENARIO_FILE = "paper_5_2_jitter_interference.yaml"
CLOSED_LOOP_CONTROLLERS: tuple[str, ...] = ("smc", "t2", "idc")
ARMS: dict[str, int] = {"paper_3dof": 3, "chain_7dof": 7}
ACTIVE_RULES: tuple[int, ...] = (1, 10, 50)
SCALING_DOF: tuple[int, ...] = (3, 7, 12)
SCALING_DOF_RULES = 10
SCALING_RULES: tuple[int, ...] = (10, 50, 200)
SCALING_RULES_DOF = 3
BANK_CYCLE = 5000
"""``RuleBank.cycle`` of the benchmark banks (5 s into a 1 kHz run)."""
PAPER_UPDATE_BUDGET_US = 2000.0
"""The paper's 2 ms."""
LONGEST_UPDATE_TARGET_US = 200.0
""""Longest update ≪ 2 ms" is read as at most a tenth of it."""
PYIT2FLS_HINT = "pip install 'sot2-drake[bench]'"


@dataclasses.dataclass(frozen=True)
class BenchSettings:
    """How much of everything to run."""

    update_samples: int
    block: int
    duration: float
    rounds: int
    pyit2fls_samples: int
    agreement_inputs: int
    scaling_samples: int

    @classmethod
    def make(cls, quick: bool) -> BenchSettings:
        if quick:
            return cls(
                update_samples=300,
                block=25,
                duration=2.0,
                rounds=3,
                pyit2fls_samples=8,
                agreement_inputs=8,
                scaling_samples=200,
            )
        return cls(
            update_samples=2000,
            block=50,
            duration=20.0,
            rounds=3,
            pyit2fls_samples=60,
            agreement_inputs=50,
            scaling_samples=1000,
        )


# --------------------------------------------------------------------------------------------
# Timing


def _stats(samples_us: np.ndarray) -> dict[str, float]:
    a = np.asarray(samples_us, dtype=float)
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "mean_us": float(a.mean()),
        "min_us": float(a.min()),
        "samples": int(a.size),
    }


def interleaved(
    cases: dict[str, Callable[[], object]],
    samples: int,
    block: int,
    seed: int = 0,
    warmup: int = 10,
) -> dict[str, np.ndarray]:
    """Per-call times (µs) of every case, ``samples`` each, in round-robin blocks of ``block``
    calls with a freshly shuffled case order each round (so drifts of a shared machine hit all
    cases alike). Each call is timed on its own with ``perf_counter_ns``."""
    rng = np.random.default_rng(seed)
    names = list(cases)
    for name in names:
        for _ in range(warmup):
            cases[name]()
    out = {name: np.empty(samples) for name in names}
    clock = time.perf_counter_ns
    gc.collect()
    for start in range(0, samples, block):
        stop = min(start + block, samples)
        for index in rng.permutation(len(names)):
            name = names[index]
            fn, buffer = cases[name], out[name]
            for i in range(start, stop):
                t0 = clock()
                fn()
                buffer[i] = clock() - t0
    return {name: values / 1000.0 for name, values in out.items()}


# --------------------------------------------------------------------------------------------
# Benchmark fixtures: states, banks, systems in small diagrams


def reference_state(n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """(x, x_d, a_d): a point on a sinusoidal reference and a state slightly off it."""
    phase = 0.7 + 0.3 * np.arange(n)
    x_d = np.concatenate([np.sin(phase), np.cos(phase)])
    a_d = -np.sin(phase)
    x = x_d + rng.normal(0.0, 1.0, 2 * n) * np.repeat([0.01, 0.05], n)
    return x, x_d, a_d


def fill_bank(
    params: FuzzyParameters, features: np.ndarray, active: int, rng: np.random.Generator
) -> RuleBank:
    """A bank with exactly ``active`` rules in its first slots: centres within ~θ_M of
    ``features``, widths θ_M·U[0.8, 1.2], consequents N(0, 0.5²), ``cycle`` = BANK_CYCLE."""
    if not 1 <= active <= params.max_rules:
        raise ValueError(f"active rules must be in [1, {params.max_rules}], got {active}")
    bank = params.new_bank()
    b, k, d, m = params.batch, active, params.n_inputs, params.n_outputs
    theta = params.initial_width_vector
    bank.centers[:, :k] = features[:, None, :] + rng.normal(0.0, 0.7, (b, k, d)) * theta
    bank.widths[:, :k] = theta * rng.uniform(0.8, 1.2, (b, k, d))
    bank.weights[:, :k] = rng.normal(0.0, 0.5, (b, k, m))
    bank.active[:, :k] = True
    bank.cycle = BANK_CYCLE
    return bank


def steady_parameters(
    params: FuzzyParameters, bank: RuleBank, features: np.ndarray, error: np.ndarray
) -> FuzzyParameters:
    """``params`` with α1 = k_d/2 and α2 = (1 + k_d)/2 around the index k_d that ``step``
    computes for this bank and input (k_d does not depend on the thresholds), so the step
    changes no structure."""
    kd = step(bank, features, error, params).k_d
    low, high = float(np.min(kd)), float(np.max(kd))
    alpha_grow, alpha_prune = 0.5 * low, 0.5 * (1.0 + high)
    if not (0.0 < alpha_grow < alpha_prune < 1.0):
        raise RuntimeError(f"bench: rule index {kd} leaves no room for the thresholds")
    return dataclasses.replace(params, alpha_grow=alpha_grow, alpha_prune=alpha_prune)


def _in_diagram(system: LeafSystem, inputs: dict[str, np.ndarray]) -> tuple[Diagram, Context]:
    """``system`` with every named input fed by a constant source; the root context."""
    builder = DiagramBuilder()
    builder.AddSystem(system)
    for name, value in inputs.items():
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), system.GetInputPort(name))
    diagram = builder.Build()
    return diagram, diagram.CreateDefaultContext()


def _periodic_update(diagram: Diagram, context: Context) -> Callable[[], object]:
    """One Drake-dispatched periodic discrete update of ``diagram`` (computed, not applied)."""
    set_time, evaluate = context.SetTime, diagram.EvalUniquePeriodicDiscreteUpdate

    def update() -> object:
        set_time(1.0)  # invalidates the cached update: the next Eval runs the handlers again
        return evaluate(context)

    return update


@dataclasses.dataclass
class CompensatorCase:
    """A compensator with a fixed bank: its simulator-path and core-path update."""

    n: int
    active: int
    params: FuzzyParameters
    compensator: FuzzyCompensator
    diagram: Diagram
    context: Context
    bank: RuleBank
    features: np.ndarray
    error: np.ndarray
    x: np.ndarray
    x_d: np.ndarray

    @property
    def simulator_update(self) -> Callable[[], object]:
        return _periodic_update(self.diagram, self.context)

    def core_update(self) -> object:
        return step(self.bank, self.features, self.error, self.params)

    def check_structure(self) -> None:
        """The timed updates changed no structure (both paths)."""
        result = self.core_update()
        k = self.active
        if np.any(result.change != 0) or np.any(result.bank.num_rules != k):
            raise RuntimeError(f"bench: fuzzy.step changed the structure of a {k}-rule bank")
        values = self.simulator_update()
        rules = np.asarray(values.get_vector(2).value())  # group 2: num_rules
        if np.any(rules != k):
            raise RuntimeError(f"bench: the compensator update changed {k} rules to {rules}")


def compensator_case(
    scenario: Scenario, n: int, type2: bool, active: int, max_rules: int, seed: int, **overrides
) -> CompensatorCase:
    """A compensator of the scenario's fuzzy configuration (capacity ``max_rules``) in a small
    diagram, holding a bank of exactly ``active`` rules whose structure its update keeps."""
    rng = np.random.default_rng(seed)
    x, x_d, _ = reference_state(n, rng)
    fuzzy = dataclasses.replace(scenario.fuzzy, max_rules=max_rules, **overrides)
    params, structure = fuzzy.parameters(n, type2)
    probe = FuzzyCompensator(n, params, scenario.control_period, structure)
    features, error = probe.network_input(x, x_d)
    bank = fill_bank(params, features, active, rng)
    params = steady_parameters(params, bank, features, error)
    compensator = FuzzyCompensator(n, params, scenario.control_period, structure)
    diagram, context = _in_diagram(compensator, {"estimated_state": x, "desired_state": x_d})
    compensator.set_rule_bank(compensator.GetMyMutableContextFromRoot(context), bank)
    return CompensatorCase(
        n, active, params, compensator, diagram, context, bank, features, error, x, x_d
    )


@dataclasses.dataclass
class SmcCase:
    n: int
    model: ArmModel
    smc: SlidingModeController
    diagram: Diagram
    context: Context
    x: np.ndarray
    x_d: np.ndarray
    a_d: np.ndarray

    @property
    def simulator_update(self) -> Callable[[], object]:
        return _periodic_update(self.diagram, self.context)

    def core_update(self) -> object:
        return self.smc.compute(self.x, self.x_d, self.a_d)


def smc_case(scenario: Scenario, arm: str, seed: int) -> SmcCase:
    n = ARMS[arm]
    if arm == "paper_3dof":
        plant, friction = paper_arm_plant(), PaperArmConfig().coulomb_friction
    else:
        plant, friction = serial_chain_plant(n), SerialChainConfig().coulomb_friction
    model = ArmModel(plant, coulomb_friction=friction)
    smc = SlidingModeController(
        model, scenario.smc.surface_gain, scenario.smc.feedback_gain, scenario.control_period
    )
    x, x_d, a_d = reference_state(n, np.random.default_rng(seed))
    diagram, context = _in_diagram(
        smc, {"estimated_state": x, "desired_state": x_d, "desired_acceleration": a_d}
    )
    return SmcCase(n, model, smc, diagram, context, x, x_d, a_d)


# --------------------------------------------------------------------------------------------
# Part 1: controller updates


def _record(controller: str, arm: str, n: int, active: int | None, max_rules: int | None,
            path: str, samples: np.ndarray) -> dict[str, Any]:
    return {
        "controller": controller,
        "arm": arm,
        "dof": n,
        "active_rules": active,
        "max_rules": max_rules,
        "path": path,
        **_stats(samples),
    }


def bench_updates(
    scenario: Scenario, settings: BenchSettings
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Part 1: the per-update cost table, and the decomposition of two of its updates."""
    cases: dict[str, Callable[[], object]] = {}
    labels: dict[str, tuple] = {}
    fuzzy_cases: list[CompensatorCase] = []
    smcs: dict[str, SmcCase] = {}
    for arm_index, (arm, n) in enumerate(ARMS.items()):
        smc = smc_case(scenario, arm, seed=10 + arm_index)
        smcs[arm] = smc
        for path, fn in (("simulator", smc.simulator_update), ("core", smc.core_update)):
            key = f"smc/{arm}/{path}"
            cases[key] = fn
            labels[key] = ("smc", arm, n, None, None, path)
        for k in ACTIVE_RULES:
            capacity = max(k, scenario.fuzzy.max_rules)
            for controller, type2, options in (
                ("t2", True, {}), ("t1", False, {}), ("t2_numpy", True, {"kernel": "numpy"})
            ):
                case = compensator_case(
                    scenario, n, type2, k, capacity, seed=100 + k + arm_index, **options
                )
                fuzzy_cases.append(case)
                for path, fn in (("simulator", case.simulator_update), ("core", case.core_update)):
                    key = f"{controller}/{arm}/{k}/{path}"
                    cases[key] = fn
                    labels[key] = (controller, arm, n, k, capacity, path)
    times = interleaved(cases, settings.update_samples, settings.block, seed=1)
    for case in fuzzy_cases:
        case.check_structure()
    records = [_record(*labels[key], times[key]) for key in cases]
    t2 = next(
        c for c in fuzzy_cases if c.n == 3 and c.active == 10 and c.params.footprint_vector.any()
    )
    breakdown = bench_breakdown(t2, smcs["paper_3dof"], settings)
    return records, breakdown


T2_PARTS: tuple[str, ...] = (
    "input Eval (2 ports)",
    "finite check of the state",
    "network_input",
    "fuzzy_kernel.step_packed (read state, one cycle)",
    "set_value: rule bank",
    "set_value: y, num_rules, k_d",
)
SMC_PARTS: tuple[str, ...] = (
    "input Eval (3 ports)",
    "finite check of the state",
    "e, s, q̇_r, q̈_r",
    "ArmModel.terms (H, C·q̇_r, G from the plant)",
    "τ = H q̈_r + C q̇_r + G + F + P s",
    "set_value (2 groups)",
)


def _compensator_pass(
    case: CompensatorCase, values: Any, log: list
) -> Callable[[], None]:
    """The statements of ``FuzzyCompensator._update`` (as written), a timestamp after each."""
    comp, params = case.compensator, case.params
    context = comp.GetMyContextFromRoot(case.context)
    est, des = comp.GetInputPort("estimated_state"), comp.GetInputPort("desired_state")
    clock = time.perf_counter_ns

    def run() -> None:
        t0 = clock()
        x, x_d = est.Eval(context), des.Eval(context)
        t1 = clock()
        if not math.isfinite(x.sum()):
            raise RuntimeError("non-finite state")
        t2 = clock()
        features, error = comp.network_input(x, x_d)
        t3 = clock()
        result = step_packed(context.get_discrete_state(0).get_value(), features, error, params)
        t4 = clock()
        values.set_value(0, result.vector)
        t5 = clock()
        values.set_value(1, result.y.reshape(-1))
        values.set_value(2, result.num_rules)
        values.set_value(3, result.k_d)
        t6 = clock()
        log.append((t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5))

    return run


def _smc_pass(case: SmcCase, values: Any, log: list) -> Callable[[], None]:
    """The statements of ``SlidingModeController._update`` and ``compute`` (as written)."""
    smc, model, n = case.smc, case.model, case.n
    context = smc.GetMyContextFromRoot(case.context)
    ports = [smc.GetInputPort(name)
             for name in ("estimated_state", "desired_state", "desired_acceleration")]
    lam, gain = smc.surface_gain, smc.feedback_gain
    clock = time.perf_counter_ns

    def run() -> None:
        t0 = clock()
        x, x_d, a_d = (port.Eval(context) for port in ports)
        t1 = clock()
        if not math.isfinite(x.sum()):
            raise RuntimeError("non-finite state")
        t2 = clock()
        q, v = x[:n], x[n:]
        e, e_dot = x_d[:n] - q, x_d[n:] - v
        s = lam * e + e_dot
        v_r = x_d[n:] + lam * e
        a_r = a_d + lam * e_dot
        t3 = clock()
        H, C_v_r, G = model.terms(q, v, v_r)
        t4 = clock()
        torque = H @ a_r + C_v_r + G + model.friction(v) + gain * s
        t5 = clock()
        values.set_value(0, torque)
        values.set_value(1, s)
        t6 = clock()
        log.append((t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5))

    return run


def bench_breakdown(case: CompensatorCase, smc: SmcCase, settings: BenchSettings) -> dict:
    """Where the time of one T2 and one SMC update goes. The statements of the update callbacks
    (``FuzzyCompensator._update``, ``SlidingModeController._update`` and ``compute``, mirrored
    here as written) run in sequence with a timestamp after each, interleaved with the whole
    Drake-dispatched update; the whole minus the direct call is Drake's event dispatch into
    Python. (Parts timed alone, in a tight loop, come out faster: warm caches.)"""
    t2_log: list = []
    smc_log: list = []
    cases = {
        "t2 whole": case.simulator_update,
        "t2 direct": _compensator_pass(case, case.compensator.AllocateDiscreteVariables(), t2_log),
        "t2 forward": lambda: network_output(case.bank, case.features, case.params),
        "smc whole": smc.simulator_update,
        "smc direct": _smc_pass(smc, smc.smc.AllocateDiscreteVariables(), smc_log),
    }
    times = interleaved(cases, settings.update_samples, settings.block, seed=2)
    med = {k: float(np.median(t)) for k, t in times.items()}

    def table(name: str, parts: Sequence[str], log: list) -> dict[str, Any]:
        whole = med[f"{name} whole"]
        parts_us = np.median(np.array(log, dtype=float), axis=0) / 1000.0
        rows = [{"part": p, "median_us": float(u), "share": float(u) / whole}
                for p, u in zip(parts, parts_us, strict=True)]
        direct = med[f"{name} direct"]
        rest = max(whole - direct, 0.0)
        rows.append({"part": "Drake event dispatch into Python (whole − direct call)",
                     "median_us": rest, "share": rest / whole})
        return {"whole_median_us": whole, "direct_call_median_us": direct, "parts": rows}

    t2 = table("t2", T2_PARTS, t2_log)
    t2["forward_pass_alone_us"] = med["t2 forward"]
    return {
        "t2": {"dof": case.n, "active_rules": case.active, "max_rules": case.params.max_rules,
               **t2},
        "smc": {"dof": smc.n, **table("smc", SMC_PARTS, smc_log)},
    }


# --------------------------------------------------------------------------------------------
# Part 2: the closed loop of scenario 5.2


@contextmanager
def timed_updates() -> Iterator[dict[str, list[tuple[float, int, int, int]]]]:
    """Patches the compensator's and the SMC's update callbacks (for systems built inside the
    ``with``: a LeafSystem binds its callback when constructed) to record (simulated time,
    duration ns, start ns, thread CPU ns) of every call; restores the classes after. A wall
    time well above the CPU time is time the thread was not running (preempted)."""
    records: dict[str, list[tuple[float, int, int, int]]] = {"compensator": [], "smc": []}
    originals = {FuzzyCompensator: FuzzyCompensator._update,
                 SlidingModeController: SlidingModeController._update}
    clock, cpu = time.perf_counter_ns, time.thread_time_ns

    def wrap(original: Callable, log: list) -> Callable:
        def timed(self, context, discrete_state):
            c0 = cpu()
            t0 = clock()
            original(self, context, discrete_state)
            elapsed = clock() - t0
            used = cpu() - c0
            log.append((context.get_time(), elapsed, t0, used))

        return timed

    FuzzyCompensator._update = wrap(originals[FuzzyCompensator], records["compensator"])
    SlidingModeController._update = wrap(originals[SlidingModeController], records["smc"])
    try:
        yield records
    finally:
        for cls, original in originals.items():
            cls._update = original


@contextmanager
def idle_controllers() -> Iterator[None]:
    """Replaces the compensator's and the SMC's update callbacks by no-ops (for systems built
    inside the ``with``): their state, and so the torque, is held at its initial value. The
    diagram's cost without the controllers' work: the floor of the closed loop's wall time."""
    originals = {FuzzyCompensator: FuzzyCompensator._update,
                 SlidingModeController: SlidingModeController._update}

    def idle(self, context, discrete_state) -> None:
        return None

    for cls in originals:
        cls._update = idle
    try:
        yield
    finally:
        for cls, original in originals.items():
            cls._update = original


@contextmanager
def gc_pauses() -> Iterator[list[tuple[int, int, int]]]:
    """Records (start ns, stop ns, generation) of every garbage collection inside the ``with``."""
    pauses: list[tuple[int, int, int]] = []
    clock = time.perf_counter_ns
    started = [0]

    def callback(phase: str, info: dict) -> None:
        if phase == "start":
            started[0] = clock()
        else:
            pauses.append((started[0], clock(), int(info.get("generation", -1))))

    gc.callbacks.append(callback)
    try:
        yield pauses
    finally:
        gc.callbacks.remove(callback)


def _gc_stats(pauses: list[tuple[int, int, int]]) -> dict[str, Any]:
    """Collections per generation, their total and their longest pause."""
    us = np.array([(b - a) / 1000.0 for a, b, _ in pauses])
    return {
        "collections": {str(g): sum(1 for *_, gen in pauses if gen == g) for g in (0, 1, 2)},
        "total_ms": float(us.sum() / 1000.0) if us.size else 0.0,
        "longest_pause_us": float(us.max()) if us.size else 0.0,
    }


def _longest(log: list[tuple], pauses: list[tuple[int, int, int]], count: int = 5) -> list[dict]:
    """The ``count`` longest updates: simulated time, wall and thread-CPU µs, and how much of
    that wall time a garbage collection took."""
    rows = []
    for t, elapsed, start, used in sorted(log, key=lambda r: r[1], reverse=True)[:count]:
        stop = start + elapsed
        gc_ns = sum(min(b, stop) - max(a, start) for a, b, _ in pauses if a < stop and b > start)
        rows.append({"t_s": float(t), "wall_us": elapsed / 1000.0, "cpu_us": used / 1000.0,
                     "gc_us": gc_ns / 1000.0})
    return rows


def _update_stats(log: list[tuple], period: float) -> dict[str, Any]:
    t = np.array([r[0] for r in log])
    us = np.array([r[1] for r in log]) / 1000.0
    cpu = np.array([r[3] for r in log]) / 1000.0
    worst = int(np.argmax(us))
    later = t >= period * 0.5
    return {
        "updates": int(us.size),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "p999_us": float(np.percentile(us, 99.9)),
        "max_us": float(us[worst]),
        "max_at_s": float(t[worst]),
        "max_after_first_period_us": float(us[later].max()) if later.any() else float("nan"),
        "cpu_of_longest_us": float(cpu[worst]),
        "max_cpu_us": float(cpu.max()),
        "total_s": float(us.sum() / 1e6),
    }


def _per_period(records: dict[str, list[tuple]], period: float) -> list[tuple]:
    """SMC + compensator time in each control period (the controller's work per tick)."""
    total: dict[int, list[int]] = {}
    for log in records.values():
        for t, ns, _, used in log:
            entry = total.setdefault(int(round(t / period)), [0, 0])
            entry[0] += ns
            entry[1] += used
    return sorted((key * period, ns, 0, used) for key, (ns, used) in total.items())


def scenario_path(diagrams: str | Path) -> Path:
    """``diagrams/paper_5_2…yaml``; falls back to the repository's own ``diagrams`` folder."""
    path = Path(diagrams) / SCENARIO_FILE
    if path.is_file():
        return path
    fallback = Path(__file__).resolve().parents[1] / "diagrams" / SCENARIO_FILE
    return fallback if fallback.is_file() else path


def closed_loop_scenario(path: Path, controller: str, duration: float) -> Scenario:
    scenario = load_scenario(path)
    if scenario.metrics.transient >= duration:
        scenario = dataclasses.replace(scenario, metrics=MetricsConfig(transient=0.5 * duration))
    return with_overrides(scenario, controller=controller, duration=duration)


def bench_closed_loop(
    path: Path, settings: BenchSettings, log: Callable[[str], None]
) -> dict[str, Any]:
    """Part 2: real-time factors, t2/idc, and the longest single update of a t2 run."""
    controllers = [c for c in CLOSED_LOOP_CONTROLLERS if c in CONTROLLERS]
    skipped = [c for c in CLOSED_LOOP_CONTROLLERS if c not in CONTROLLERS]
    walls: dict[str, list[float]] = {c: [] for c in controllers}
    rules: dict[str, Any] = {}
    duration = settings.duration
    for round_index in range(settings.rounds):
        shift = round_index % len(controllers)
        for controller in controllers[shift:] + controllers[:shift]:
            scenario = closed_loop_scenario(path, controller, duration)
            result = simulate(scenario, build_diagram(scenario))
            walls[controller].append(result.wall_time_s)
            rules.setdefault(controller, result.rule_counts())
            log(f"bench: closed loop round {round_index + 1}/{settings.rounds} {controller}: "
                f"{result.realtime_factor:.1f}x real time")
    out: dict[str, Any] = {
        "scenario": path.stem,
        "duration_s": duration,
        "rounds": settings.rounds,
        "skipped": skipped,
        "controllers": {},
    }
    periods = duration / closed_loop_scenario(path, controllers[0], duration).control_period
    for controller, values in walls.items():
        median = float(np.median(values))
        out["controllers"][controller] = {
            "wall_s": values,
            "median_wall_s": median,
            "realtime_factor": duration / median,
            "wall_per_period_us": median / periods * 1e6,
            **rules.get(controller, {}),
        }
    if "t2" in walls and "idc" in walls:
        ratios = [a / b for a, b in zip(walls["t2"], walls["idc"], strict=True)]
        out["t2_over_idc"] = {"per_round": ratios, "median": float(np.median(ratios))}
    if "smc" in walls and "t2" in walls:
        ratios = [a / b for a, b in zip(walls["t2"], walls["smc"], strict=True)]
        out["t2_over_smc"] = {"per_round": ratios, "median": float(np.median(ratios))}
    if "t2" in CONTROLLERS:
        scenario = closed_loop_scenario(path, "t2", duration)
        with timed_updates() as records:
            built = build_diagram(scenario)
        with gc_pauses() as pauses:
            result = simulate(scenario, built)
        period = scenario.control_period
        combined = _per_period(records, period)
        longest = {name: _update_stats(log_, period) for name, log_ in records.items()}
        longest["smc_plus_compensator"] = _update_stats(combined, period)
        for stats in longest.values():
            stats["share_of_wall"] = stats["total_s"] / result.wall_time_s
        out["longest_update"] = {
            "wall_s": result.wall_time_s,
            "realtime_factor": result.realtime_factor,
            "paper_budget_us": PAPER_UPDATE_BUDGET_US,
            **longest,
            "gc": _gc_stats(pauses),
            "longest_updates": {name: _longest(log_, pauses) for name, log_ in records.items()},
        }
        log(f"bench: instrumented t2 run: longest update "
            f"{longest['smc_plus_compensator']['max_us']:.0f} µs")
        with idle_controllers():
            built = build_diagram(scenario)
        idle = simulate(scenario, built)
        out["t2_diagram_with_idle_controllers"] = {
            "wall_s": idle.wall_time_s,
            "realtime_factor": idle.realtime_factor,
            "wall_per_period_us": idle.wall_time_s / periods * 1e6,
        }
    return out


# --------------------------------------------------------------------------------------------
# Part 3: pyit2fls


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
        ours = {r: dataclasses.replace(fuzzy, type_reducer=r).parameters(n, True)[0]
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
    out["note"] = (
        "pyit2fls IT2TSK: EIASC type reduction, output (y_l + y_r)/2 = our karnik_mendel; "
        "its NT_algorithm (swapped in as IT2TSK.algorithm) = our nie_tan; our q_factor has no "
        "pyit2fls counterpart"
    )
    return out


# --------------------------------------------------------------------------------------------
# Part 4: scaling


def _power_law(x: Sequence[float], y: Sequence[float]) -> dict[str, float]:
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    exponent, log_c = np.polyfit(lx, ly, 1)
    slope, intercept = np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)
    return {"exponent": float(exponent), "coefficient_us": float(math.exp(log_c)),
            "linear_slope_us": float(slope), "linear_intercept_us": float(intercept)}


def bench_scaling(scenario: Scenario, settings: BenchSettings) -> dict[str, Any]:
    """Part 4: the T2 update against the DOF (10 rules) and against R = K (3 DOF)."""
    configs = sorted({(n, SCALING_DOF_RULES) for n in SCALING_DOF}
                     | {(SCALING_RULES_DOF, k) for k in SCALING_RULES})
    cases: dict[str, Callable[[], object]] = {}
    built = []
    for n, k in configs:
        case = compensator_case(scenario, n, True, k, k, seed=200 + n + k)
        built.append(case)
        cases[f"{n}/{k}/simulator"] = case.simulator_update
        cases[f"{n}/{k}/core"] = case.core_update
    times = interleaved(cases, settings.scaling_samples, settings.block, seed=5)
    for case in built:
        case.check_structure()
    med = {key: _stats(t) for key, t in times.items()}

    def sweep(points: Sequence[tuple[int, int]], axis: str) -> dict[str, Any]:
        rows = []
        for n, k in points:
            rows.append({"dof": n, "rules": k, "max_rules": k,
                         "core_median_us": med[f"{n}/{k}/core"]["median_us"],
                         "core_p99_us": med[f"{n}/{k}/core"]["p99_us"],
                         "simulator_median_us": med[f"{n}/{k}/simulator"]["median_us"],
                         "simulator_p99_us": med[f"{n}/{k}/simulator"]["p99_us"]})
        xs = [r[axis] for r in rows]
        return {
            "axis": axis,
            "rows": rows,
            "fit_core": _power_law(xs, [r["core_median_us"] for r in rows]),
            "fit_simulator": _power_law(xs, [r["simulator_median_us"] for r in rows]),
        }

    return {
        "dof": sweep([(n, SCALING_DOF_RULES) for n in SCALING_DOF], "dof"),
        "rules": sweep([(SCALING_RULES_DOF, k) for k in SCALING_RULES], "rules"),
    }


def plot_scaling(scaling: dict[str, Any], path: str | Path) -> Path:
    """Log-log plot of the T2 update cost against DOF and against rules, with the fits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    path = Path(path)
    figure, axes = plt.subplots(1, 2, figsize=(10, 4))
    titles = {"dof": f"T2 update vs DOF ({SCALING_DOF_RULES} rules)",
              "rules": f"T2 update vs rules R = K ({SCALING_RULES_DOF} DOF)"}
    for ax, key in zip(axes, ("dof", "rules"), strict=True):
        sweep = scaling[key]
        xs = np.array([r[key] for r in sweep["rows"]], dtype=float)
        grid = np.geomspace(xs.min(), xs.max(), 50)
        for path_name, marker in (("simulator", "o"), ("core", "s")):
            ys = [r[f"{path_name}_median_us"] for r in sweep["rows"]]
            fit = sweep[f"fit_{path_name}"]
            line = ax.loglog(xs, ys, marker, label=f"{path_name} (exponent {fit['exponent']:.2f})")
            ax.loglog(grid, fit["coefficient_us"] * grid ** fit["exponent"], "-",
                      color=line[0].get_color(), alpha=0.6)
        ax.set_xticks(xs, [f"{v:g}" for v in xs])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(ScalarFormatter())
        ax.set_xlabel(key)
        ax.set_ylabel("median µs per update")
        ax.set_title(titles[key])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


# --------------------------------------------------------------------------------------------
# Targets, the whole run, the table


def _find(records: list[dict], **match: Any) -> dict | None:
    for record in records:
        if all(record.get(k) == v for k, v in match.items()):
            return record
    return None


def _target(name: str, value: float | None, threshold: float, unit: str, higher_is_better: bool,
            note: str = "") -> dict[str, Any]:
    if value is None or not math.isfinite(value):
        met = None
    else:
        met = value >= threshold if higher_is_better else value <= threshold
    return {"target": name, "measured": value, "threshold": threshold, "unit": unit,
            "higher_is_better": higher_is_better, "met": met, "note": note}


def evaluate_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    updates = results["updates"]
    targets = []
    for path in ("simulator", "core"):
        worst = max(
            _find(updates, controller="t2", dof=3, active_rules=k, path=path)["median_us"]
            for k in ACTIVE_RULES if k <= 10
        )
        targets.append(_target(f"T2 update median, 3 DOF, <= 10 rules ({path})", worst, 25.0,
                               "µs", False, "worst of 1 and 10 rules"))
    for path in ("simulator", "core"):
        value = _find(updates, controller="t2", dof=7, active_rules=50, path=path)["median_us"]
        targets.append(_target(f"T2 update median, 7 DOF, 50 rules ({path})", value, 100.0,
                               "µs", False))
    loop = results["closed_loop"]
    t2 = loop["controllers"].get("t2")
    targets.append(_target("scenario 5.2 with t2, real-time factor",
                           t2["realtime_factor"] if t2 else None, 20.0, "x", True))
    ratio = loop.get("t2_over_idc", {}).get("median")
    targets.append(_target("t2 wall time / idc wall time", ratio, 3.0, "x", False,
                           "median of per-round ratios"))
    it2 = results["pyit2fls"]
    if it2.get("available"):
        km = min(r["karnik_mendel_speedup"] for r in it2["cases"])
        qf = min(r["q_factor_speedup"] for r in it2["cases"])
        targets.append(_target("IT2 inference speed-up over pyit2fls (same output: KM vs EIASC)",
                               km, 20.0, "x", True, "worst over the rule bases"))
        targets.append(_target("IT2 inference speed-up over pyit2fls (our q_factor vs EIASC)",
                               qf, 20.0, "x", True, "worst over the rule bases"))
    else:
        targets.append(_target("IT2 inference speed-up over pyit2fls", None, 20.0, "x", True,
                               it2["message"]))
    combined = loop.get("longest_update", {}).get("smc_plus_compensator", {})
    targets.append(_target("longest controller update (SMC + compensator) in the t2 run, wall",
                           combined.get("max_us"), LONGEST_UPDATE_TARGET_US, "µs", False,
                           "≪ 2 ms read as <= 0.2 ms"))
    targets.append(_target("longest controller update in the t2 run, thread CPU time",
                           combined.get("max_cpu_us"), LONGEST_UPDATE_TARGET_US, "µs", False,
                           "without the time the thread was preempted"))
    return targets


def _load_average() -> list[float] | None:
    try:
        return [float(v) for v in os.getloadavg()]
    except OSError:
        return None


def run_bench(
    quick: bool = False,
    diagrams: str | Path = "diagrams",
    log: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """Runs the four parts; returns everything as a JSON-ready dict (see the module doc)."""
    settings = BenchSettings.make(quick)
    path = scenario_path(diagrams)
    scenario = load_scenario(path)
    started = time.perf_counter()
    meta = {
        "quick": quick,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "drake": importlib.metadata.version("drake"),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_start": _load_average(),
        "settings": dataclasses.asdict(settings),
        "simulator_path": (
            "Diagram.EvalUniquePeriodicDiscreteUpdate after Context.SetTime (Drake's event "
            "dispatch into the Python callback; the update is computed, not applied)"
        ),
        "structure": "alpha_grow = k_d/2, alpha_prune = (1 + k_d)/2 around the bank's index; "
                     "checked: change == 0 and num_rules == K after timing",
    }
    log("bench: 1/4 controller updates")
    updates, breakdown = bench_updates(scenario, settings)
    log("bench: 2/4 closed loop of scenario 5.2")
    closed = bench_closed_loop(path, settings, log)
    log("bench: 3/4 IT2 inference against pyit2fls")
    it2 = bench_pyit2fls(scenario, settings)
    if not it2["available"]:
        log(f"bench: {it2['message']}")
    log("bench: 4/4 scaling")
    scaling = bench_scaling(scenario, settings)
    meta["load_average_end"] = _load_average()
    meta["elapsed_s"] = time.perf_counter() - started
    results = {
        "meta": meta,
        "updates": updates,
        "update_ratios": update_ratios(updates),
        "breakdown": breakdown,
        "closed_loop": closed,
        "pyit2fls": it2,
        "scaling": scaling,
    }
    results["targets"] = evaluate_targets(results)
    return results


def update_ratios(updates: list[dict]) -> list[dict[str, Any]]:
    """T2 over T1 and simulator path over core step, per arm and rule count."""
    rows = []
    for arm in ARMS:
        for k in ACTIVE_RULES:
            row: dict[str, Any] = {"arm": arm, "active_rules": k}
            for path in ("simulator", "core"):
                t2 = _find(updates, controller="t2", arm=arm, active_rules=k, path=path)
                t1 = _find(updates, controller="t1", arm=arm, active_rules=k, path=path)
                row[f"t2_over_t1_{path}"] = t2["median_us"] / t1["median_us"]
            for controller in ("t2", "t1"):
                sim = _find(updates, controller=controller, arm=arm, active_rules=k,
                            path="simulator")
                core = _find(updates, controller=controller, arm=arm, active_rules=k,
                             path="core")
                row[f"{controller}_simulator_over_core"] = sim["median_us"] / core["median_us"]
            rows.append(row)
    return rows


def _f(value: Any, digits: int = 1) -> str:
    if value is None:
        return "–"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}"


def format_table(results: dict[str, Any]) -> str:
    """The whole benchmark as Markdown (printed by ``sot2-drake bench``, written as bench.md)."""
    meta = results["meta"]
    lines = [
        "# sot2-drake bench" + (" (--quick: indicative only)" if meta["quick"] else ""),
        "",
        f"{meta['date']}, Python {meta['python']}, NumPy {meta['numpy']}, drake "
        f"{meta['drake']}, {meta['cpus']} CPUs, load average {meta['load_average_start']} → "
        f"{meta['load_average_end']}, {meta['elapsed_s']:.0f} s.",
        "",
        "## 1. One controller update (µs)",
        "",
        "simulator: Drake-dispatched periodic update (EvalUniquePeriodicDiscreteUpdate in a "
        "diagram with constant inputs); core: `fuzzy.step` / `SlidingModeController.compute`. "
        "R = capacity, K = active rules; thresholds around k_d, no structural change (checked). "
        "t1/t2: the compiled kernel; t2_numpy: the same T2 on the NumPy path (before/after).",
        "",
        "| controller | arm | K | R | simulator median | simulator p99 | core median | core p99 |",
        "|---|---|--:|--:|--:|--:|--:|--:|",
    ]
    updates = results["updates"]
    for controller in ("smc", "t2", "t1", "t2_numpy"):
        for arm in ARMS:
            for k in ((None,) if controller == "smc" else ACTIVE_RULES):
                sim = _find(updates, controller=controller, arm=arm, active_rules=k,
                            path="simulator")
                core = _find(updates, controller=controller, arm=arm, active_rules=k,
                             path="core")
                lines.append(
                    f"| {controller} | {arm} | {_f(k, 0) if k else '–'} | "
                    f"{_f(sim['max_rules'], 0) if k else '–'} | {_f(sim['median_us'])} | "
                    f"{_f(sim['p99_us'])} | {_f(core['median_us'])} | {_f(core['p99_us'])} |"
                )
    lines += ["", "| arm | K | T2/T1 simulator | T2/T1 core | T2 simulator/core |",
              "|---|--:|--:|--:|--:|"]
    for row in results["update_ratios"]:
        lines.append(f"| {row['arm']} | {row['active_rules']} | "
                     f"{_f(row['t2_over_t1_simulator'], 2)} | {_f(row['t2_over_t1_core'], 2)} | "
                     f"{_f(row['t2_simulator_over_core'], 2)} |")
    bd = results["breakdown"]
    lines += ["", f"### Where one update goes (T2: {bd['t2']['dof']} DOF, "
              f"K = {bd['t2']['active_rules']}, R = {bd['t2']['max_rules']}; SMC: "
              f"{bd['smc']['dof']} DOF): the callback's statements timed in sequence", "",
              "| update | part | median µs | share |", "|---|---|--:|--:|"]
    for name in ("t2", "smc"):
        lines.append(f"| {name} | **whole update (simulator path)** | "
                     f"{_f(bd[name]['whole_median_us'])} | 100% |")
        lines.append(f"| {name} | direct call of the callback | "
                     f"{_f(bd[name]['direct_call_median_us'])} | "
                     f"{100 * bd[name]['direct_call_median_us'] / bd[name]['whole_median_us']:.0f}"
                     f"% |")
        for part in bd[name]["parts"]:
            lines.append(f"| {name} | {part['part']} | {_f(part['median_us'])} | "
                         f"{100 * part['share']:.0f}% |")
    lines.append(f"\nFor reference, the T2 forward pass alone (`network_output`, warm loop): "
                 f"{_f(bd['t2']['forward_pass_alone_us'])} µs.")

    loop = results["closed_loop"]
    lines += ["", f"## 2. Closed loop: {loop['scenario']}, {loop['duration_s']:g} s simulated, "
              f"{loop['rounds']} interleaved rounds", "",
              "| controller | wall per round (s) | median wall (s) | µs per 1 ms period | "
              "real-time factor | rules |",
              "|---|---|--:|--:|--:|--:|"]
    for controller, row in loop["controllers"].items():
        walls = ", ".join(f"{w:.2f}" for w in row["wall_s"])
        rules = (f"{row['final_rules']} final, {row['max_rules_seen']} max"
                 if "final_rules" in row else "–")
        lines.append(f"| {controller} | {walls} | {row['median_wall_s']:.2f} | "
                     f"{row['wall_per_period_us']:.0f} | {row['realtime_factor']:.1f} | {rules} |")
    if "t2_diagram_with_idle_controllers" in loop:
        idle = loop["t2_diagram_with_idle_controllers"]
        lines.append(f"| t2 diagram, controller callbacks no-ops (floor) | {idle['wall_s']:.2f} | "
                     f"{idle['wall_s']:.2f} | {idle['wall_per_period_us']:.0f} | "
                     f"{idle['realtime_factor']:.1f} | – |")
    if loop["skipped"]:
        lines.append(f"\nnot registered, skipped: {', '.join(loop['skipped'])}")
    for key, label in (("t2_over_idc", "t2 / idc"), ("t2_over_smc", "t2 / smc")):
        if key in loop:
            per = ", ".join(f"{r:.2f}" for r in loop[key]["per_round"])
            lines.append(f"\n{label} wall time: median {loop[key]['median']:.2f} (rounds: {per})")
    if "longest_update" in loop:
        lu = loop["longest_update"]
        lines += ["", f"Every update of one more t2 run, timed by wrapping the update callbacks "
                  f"({lu['realtime_factor']:.1f}x real time with the wrappers; µs, wall clock "
                  f"unless CPU; 'its CPU time' is the thread CPU time of the longest update); "
                  f"paper: {lu['paper_budget_us'] / 1000:g} ms.", "",
                  "| system | updates | median | p99 | p99.9 | max | max at t (s) | "
                  "max after t=0 | its CPU time | max CPU time | share of wall |",
                  "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
        for name in ("smc", "compensator", "smc_plus_compensator"):
            s = lu[name]
            lines.append(f"| {name} | {s['updates']} | {_f(s['median_us'])} | {_f(s['p99_us'])} "
                         f"| {_f(s['p999_us'])} | {_f(s['max_us'])} | {s['max_at_s']:.3f} | "
                         f"{_f(s['max_after_first_period_us'])} | {_f(s['cpu_of_longest_us'])} | "
                         f"{_f(s['max_cpu_us'])} | {100 * s['share_of_wall']:.0f}% |")
        g = lu["gc"]
        lines.append(
            f"\nGarbage collections during the run (gen 0/1/2): {g['collections']['0']}/"
            f"{g['collections']['1']}/{g['collections']['2']}, {g['total_ms']:.1f} ms in all, "
            f"longest {g['longest_pause_us']:.0f} µs. The longest updates (t s: wall/CPU/GC µs):"
        )
        for name, rows in lu["longest_updates"].items():
            items = "; ".join(f"{r['t_s']:.3f}: {r['wall_us']:.0f}/{r['cpu_us']:.0f}/"
                              f"{r['gc_us']:.0f}" for r in rows)
            lines.append(f"- {name}: {items}")

    it2 = results["pyit2fls"]
    lines += ["", "## 3. IT2 inference against pyit2fls", ""]
    if not it2["available"]:
        lines.append(it2["message"])
    else:
        lines += [f"{it2['message']} (C type reduction extension: "
                  f"{'yes' if it2['typereduction_c_extension'] else 'no'}); {it2['note']}.", "",
                  "| arm | inputs | K | R | pyit2fls µs | ours q_factor µs | nie_tan µs | KM µs "
                  "| speed-up q_factor | nie_tan | KM |",
                  "|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
        for r in it2["cases"]:
            lines.append(
                f"| {r['arm']} | {r['inputs']} | {r['rules']} | {r['max_rules']} | "
                f"{_f(r['pyit2fls_median_us'])} | {_f(r['q_factor_median_us'])} | "
                f"{_f(r['nie_tan_median_us'])} | {_f(r['karnik_mendel_median_us'])} | "
                f"{_f(r['q_factor_speedup'])} | {_f(r['nie_tan_speedup'])} | "
                f"{_f(r['karnik_mendel_speedup'])} |")
        ag = it2["agreement_max_abs_diff"]
        lines += ["", f"Agreement over {it2['agreement_inputs']} inputs (max |Δy|): "
                  f"karnik_mendel vs pyit2fls EIASC {ag['karnik_mendel_vs_eiasc']:.2e}; "
                  f"nie_tan vs pyit2fls NT {ag['nie_tan_vs_nt']:.2e}; (q_factor vs EIASC, not "
                  f"the same type reduction: {ag['q_factor_vs_eiasc_not_same_reduction']:.2e})."]

    sc = results["scaling"]
    lines += ["", "## 4. Scaling of the T2 update (R = K)", "",
              "| sweep | DOF | rules | core median µs | core p99 | simulator median µs | "
              "simulator p99 |", "|---|--:|--:|--:|--:|--:|--:|"]
    for key in ("dof", "rules"):
        for r in sc[key]["rows"]:
            lines.append(f"| {key} | {r['dof']} | {r['rules']} | {_f(r['core_median_us'])} | "
                         f"{_f(r['core_p99_us'])} | {_f(r['simulator_median_us'])} | "
                         f"{_f(r['simulator_p99_us'])} |")
    for key, unit in (("dof", "DOF"), ("rules", "rule")):
        fc, fs = sc[key]["fit_core"], sc[key]["fit_simulator"]
        lines.append(f"\nvs {key}: cost ∝ {key}^{fc['exponent']:.2f} (core), "
                     f"^{fs['exponent']:.2f} (simulator); linear: "
                     f"{fc['linear_slope_us']:.2f} µs/{unit} (core), "
                     f"{fs['linear_slope_us']:.2f} µs/{unit} (simulator)")

    lines += ["", "## Targets", "", "| target | measured | threshold | met |", "|---|--:|--:|---|"]
    for t in results["targets"]:
        op = "≥" if t["higher_is_better"] else "≤"
        met = {True: "met", False: "**missed**", None: "n/a"}[t["met"]]
        note = f" ({t['note']})" if t["note"] else ""
        lines.append(f"| {t['target']}{note} | {_f(t['measured'])} {t['unit']} | "
                     f"{op} {t['threshold']:g} {t['unit']} | {met} |")
    return "\n".join(lines)


def write_outputs(results: dict[str, Any], out: str | Path) -> list[Path]:
    """``bench.md`` (the table) and ``bench_scaling.png`` in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "bench.md"
    table.write_text(format_table(results) + "\n")
    return [table, plot_scaling(results["scaling"], out / "bench_scaling.png")]
