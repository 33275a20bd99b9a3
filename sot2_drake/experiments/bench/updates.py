"""Part 1 of the bench: the cost of one controller update (SMC, T1, T2), inside the Simulator
and as the core step alone, and the breakdown of the T2 and the SMC update. Every timed call
is public: Drake's dispatch, the systems' ports and methods, the core's functions."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.systems.framework import Context, Diagram

from sot2_drake.core.fuzzy.cycle import evolving_step_packed
from sot2_drake.core.fuzzy.inference import network_output
from sot2_drake.core.fuzzy.network import PackedEvolvingResult, RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.sliding_mode_kernel import law_constants, sliding_mode_period
from sot2_drake.experiments.bench.common import (
    ACTIVE_RULES,
    ARMS,
    ROBOT_ARMS,
    BenchSettings,
    bench_model,
    fill_bank,
    in_diagram,
    interleaved,
    periodic_update,
    reference_state,
    steady_parameters,
    timing_stats,
)
from sot2_drake.experiments.bench.evolving import EVOLVING_RULES, case_paths, evolving_case
from sot2_drake.scenario.controller_config import resolve_feedback_gain
from sot2_drake.scenario.schema import Scenario, load_scenario
from sot2_drake.systems.arm import ArmError
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.controller_model import ControllerModel
from sot2_drake.systems.smc import (
    ArmModel,
    SlidingModeController,
    SlidingModeControllerDiagram,
    SlidingModeControllerReference,
    make_sliding_mode_controller,
)


@dataclasses.dataclass
class CompensatorCase:
    """A compensator with a fixed bank: its simulator-path and core-path update, and its
    compiled period alone."""

    n: int
    active: int
    params: EvolvingParameters
    compensator: FuzzyCompensator
    diagram: Diagram
    context: Context
    bank: RuleBank
    features: np.ndarray
    error: np.ndarray
    regressors: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    vector: np.ndarray
    """The bank packed as the compensator's discrete state holds it."""
    activity: np.ndarray
    period: Callable[[], np.ndarray] | None
    """:meth:`FuzzyCompensator.period_call`: the compiled period alone (None on the NumPy
    path)."""

    @property
    def simulator_update(self) -> Callable[[], object]:
        return periodic_update(self.diagram, self.context)

    def core_update(self) -> PackedEvolvingResult:
        """One cycle on arrays: :func:`~sot2_drake.core.fuzzy.cycle.evolving_step_packed`
        on the packed bank (the compiled cycle, or the NumPy reference with ``kernel:
        numpy``)."""
        return evolving_step_packed(self.vector, self.activity, self.features, self.error,
                                    self.regressors, self.params)

    def check_structure(self) -> None:
        """The timed updates changed no structure (every path)."""
        result = self.core_update()
        k = self.active
        if np.any(result.change != 0) or np.any(result.num_rules != k):
            raise RuntimeError(f"bench: the cycle changed the structure of a {k}-rule bank")
        values = self.simulator_update()
        rules = np.asarray(values.get_vector(2).value())  # group 2: num_rules
        if np.any(rules != k):
            raise RuntimeError(f"bench: the compensator update changed {k} rules to {rules}")
        if self.period is not None:
            memory = self.period()
            rules = memory[self.compensator.learning_slice("num_rules")]
            if np.any(rules != k):
                raise RuntimeError(f"bench: the compiled period changed {k} rules to {rules}")


def compensator_case(
    scenario: Scenario, n: int, type2: bool, active: int, max_rules: int, seed: int, **overrides
) -> CompensatorCase:
    """A compensator of the scenario's fuzzy configuration (capacity ``max_rules``; the paper
    preset in scenario 5.2) in a small diagram, holding a bank of exactly ``active`` rules
    whose structure its update keeps (:func:`~sot2_drake.experiments.bench.common.
    steady_parameters`: the thresholds around the bank's index)."""
    rng = np.random.default_rng(seed)
    x, x_d, _ = reference_state(n, rng)
    fuzzy = dataclasses.replace(scenario.fuzzy, max_rules=max_rules, **overrides)
    params, structure = fuzzy.parameters(n, type2)
    probe = FuzzyCompensator(n, params, scenario.control_period, structure)
    features, error = probe.network_input(x, x_d)
    regressors = probe.regressor_input(x, x_d)
    bank = fill_bank(params, features, active, rng)
    params = steady_parameters(params, bank, features, error, regressors)
    compensator = FuzzyCompensator(n, params, scenario.control_period, structure)
    diagram, context = in_diagram(compensator, {"estimated_state": x, "desired_state": x_d})
    local = compensator.GetMyMutableContextFromRoot(context)
    compensator.set_rule_bank(local, bank)
    activity = compensator.learning_part(local, "activity")
    return CompensatorCase(
        n, active, params, compensator, diagram, context, bank, features, error, regressors,
        x, x_d, bank.pack(), activity, compensator.period_call(local),
    )


@dataclasses.dataclass
class SmcCase:
    """The SMC the scenarios wire (the compiled LeafSystem), the Diagram of Drake systems and
    the Python reference (same model, gains and inputs), each alone in a diagram with constant
    inputs."""

    n: int
    model: ArmModel
    smc: SlidingModeController | SlidingModeControllerDiagram
    diagram: Diagram
    context: Context
    drake_systems_diagram: Diagram
    drake_systems_context: Context
    reference: SlidingModeControllerReference
    reference_diagram: Diagram
    reference_context: Context
    x: np.ndarray
    x_d: np.ndarray
    a_d: np.ndarray

    @property
    def simulator_update(self) -> Callable[[], object]:
        return periodic_update(self.diagram, self.context)

    @property
    def drake_systems_update(self) -> Callable[[], object]:
        return periodic_update(self.drake_systems_diagram, self.drake_systems_context)

    @property
    def reference_update(self) -> Callable[[], object]:
        return periodic_update(self.reference_diagram, self.reference_context)

    def core_update(self) -> object:
        return self.smc.compute(self.x, self.x_d, self.a_d)

    def compiled_law(self) -> Callable[[], object]:
        """The compiled SMC's law alone (:func:`~sot2_drake.core.sliding_mode_kernel.
        sliding_mode_period` on arrays, its constants from the model's tree and the SMC's
        gains as the controller forms them), or the law on arrays when the SMC is the
        Diagram."""
        if not isinstance(self.smc, SlidingModeController):
            return self.core_update
        constants = law_constants(self.model.tree, self.smc.surface_gain, self.smc.feedback_gain)
        x, x_d, a_d = self.x, self.x_d, self.a_d
        torque, surface, law = np.empty(self.n), np.empty(self.n), sliding_mode_period

        def run() -> object:
            return law(*constants, x, x_d, a_d, torque, surface)

        return run


def smc_case(scenario: Scenario, arm: str, seed: int, model: ControllerModel | None = None
             ) -> SmcCase:
    """The scenario's SMC on ``arm`` (its P resolved from ``smc.feedback_bandwidth`` on that
    arm's model, as a run resolves it); ``model``: the arm's, else the paper arm's or the
    chain's by the name."""
    if model is None:
        model = bench_model(arm)
    config = resolve_feedback_gain(scenario.smc, model)
    arm_model = model.arm_model()
    n = arm_model.plant.num_velocities()
    gains = (config.surface_gain, config.feedback_gain, scenario.control_period)
    x, x_d, a_d = reference_state(n, np.random.default_rng(seed))
    inputs = {"estimated_state": x, "desired_state": x_d, "desired_acceleration": a_d}
    smc = make_sliding_mode_controller(arm_model, *gains)
    reference = SlidingModeControllerReference(arm_model, *gains)
    diagram, context = in_diagram(smc, inputs)
    drake_systems = in_diagram(SlidingModeControllerDiagram(arm_model, *gains), inputs)
    reference_diagram, reference_context = in_diagram(reference, inputs)
    return SmcCase(n, arm_model, smc, diagram, context, *drake_systems, reference,
                   reference_diagram, reference_context, x, x_d, a_d)


def robot_scenarios(diagrams: str | Path) -> tuple[dict[str, Scenario], str]:
    """The scenarios of :data:`ROBOT_ARMS` found under ``diagrams``, and a note on those
    skipped (example-robot-data missing, or no file)."""
    found, skipped = {}, []
    for arm, (name, _) in ROBOT_ARMS.items():
        path = Path(diagrams) / name
        if not path.is_file():
            path = Path(__file__).resolve().parents[3] / "diagrams" / name
        try:
            scenario = load_scenario(path)
            robot_model(scenario).plant_and_context()  # ArmError when the package is missing
        except (ArmError, OSError) as error:
            skipped.append(f"{arm}: {str(error).splitlines()[0]}")
            continue
        found[arm] = scenario
    return found, "; ".join(skipped)


def robot_model(scenario: Scenario) -> ControllerModel:
    """The controllers' model of a real-arm scenario (its ``controller_model``)."""
    return scenario.controller_model.model(scenario.arm.recipe(scenario.base_directory))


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
        **timing_stats(samples),
    }


def bench_updates(
    scenario: Scenario, settings: BenchSettings, robots: dict[str, Scenario] | None = None
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Part 1: the per-update cost table, and the decomposition of two of its updates.

    ``robots`` (:func:`robot_scenarios`): real arms timed beside the chain, interleaved with
    the other cases: their scenario's SMC (its model, its P resolved from the bandwidth) and
    T2 with the general defaults (``t2_default``, as their scenarios run it)."""
    cases: dict[str, Callable[[], object]] = {}
    labels: dict[str, tuple] = {}
    fuzzy_cases: list[CompensatorCase] = []
    smcs: dict[str, SmcCase] = {}
    robot_t2: list[dict[str, Any]] = []
    for arm_index, (arm, robot) in enumerate((robots or {}).items()):
        smc = smc_case(robot, arm, seed=20 + arm_index, model=robot_model(robot))
        n = smc.n
        for key, fn in _smc_paths(smc).items():
            cases[f"{key[0]}/{arm}/{key[1]}"] = fn
            labels[f"{key[0]}/{arm}/{key[1]}"] = (key[0], arm, n, None, None, key[1])
        for k in EVOLVING_RULES["chain_7dof"]:  # its scenario's T2: the general defaults
            case = evolving_case(robot, smc.model, k, seed=300 + k + arm_index)
            robot_t2.append(case)
            for path, call in case_paths(case).items():
                cases[f"t2_default/{arm}/{k}/{path}"] = call
                labels[f"t2_default/{arm}/{k}/{path}"] = ("t2_default", arm, n, k,
                                                          case["capacity"], path)
    for arm_index, (arm, n) in enumerate(ARMS.items()):
        smc = smc_case(scenario, arm, seed=10 + arm_index)
        smcs[arm] = smc
        for key, fn in _smc_paths(smc).items():
            cases[f"{key[0]}/{arm}/{key[1]}"] = fn
            labels[f"{key[0]}/{arm}/{key[1]}"] = (key[0], arm, n, None, None, key[1])
        for k in ACTIVE_RULES:
            capacity = max(k, scenario.fuzzy.resolved()["max_rules"])
            for controller, type2, options in (
                ("t2", True, {}), ("t1", False, {}), ("t2_numpy", True, {"kernel": "numpy"})
            ):
                case = compensator_case(
                    scenario, n, type2, k, capacity, seed=100 + k + arm_index, **options
                )
                fuzzy_cases.append(case)
                paths = {"simulator": case.simulator_update, "core": case.core_update}
                if case.period is not None:  # the compiled period alone (not on NumPy)
                    paths["period"] = case.period
                for path, fn in paths.items():
                    key = f"{controller}/{arm}/{k}/{path}"
                    cases[key] = fn
                    labels[key] = (controller, arm, n, k, capacity, path)
    times = interleaved(cases, settings.update_samples, settings.block, seed=1)
    for case in fuzzy_cases:
        case.check_structure()
    for case in robot_t2:
        if np.any(case["core"]().num_rules != case["active"]):
            raise RuntimeError(f"bench: the {case['active']}-rule default bank changed")
    records = [_record(*labels[key], times[key]) for key in cases]
    t2 = next(c for c in fuzzy_cases
              if c.n == 3 and c.active == 10 and c.params.base.footprint_vector.any()
              and c.period is not None)
    breakdown = bench_breakdown(t2, smcs["paper_3dof"], settings)
    return records, breakdown


def _smc_paths(smc: SmcCase) -> dict[tuple[str, str], Callable[[], object]]:
    """(controller, path) → the timed call: ``smc`` is the compiled LeafSystem the scenarios
    wire (core: its compiled law alone), ``smc_diagram`` the Diagram of Drake systems it
    replaced and ``smc_reference`` the Python LeafSystem before that (before/after, side by
    side; their core path: the law on arrays with Drake's terms,
    :func:`~sot2_drake.systems.smc.sliding_mode_law`)."""
    return {("smc", "simulator"): smc.simulator_update, ("smc", "core"): smc.compiled_law(),
            ("smc_diagram", "simulator"): smc.drake_systems_update,
            ("smc_diagram", "core"): smc.core_update,
            ("smc_reference", "simulator"): smc.reference_update,
            ("smc_reference", "core"): smc.core_update}


T2_PARTS: tuple[str, ...] = (
    "input Eval (2 ports: estimated_state, desired_state)",
    "the compiled period (FuzzyCompensator.period_call: the inputs, the checks, one cycle)",
)
T2_REST = ("Drake's dispatch and the adapter (whole − compiled period: the dispatch into "
           "Python, the port reads, Drake's buffer, the state writes)")
SMC_PARTS: tuple[str, ...] = (
    "input Eval (3 ports)",
    "finite check of the state",
    "e, s, q̇_r, q̈_r",
    "ArmModel.terms (H, C·q̇_r, G from the plant)",
    "τ = H q̈_r + C q̇_r + G + F + P s",
    "set_value (2 groups)",
)


def _compensator_inputs(case: CompensatorCase) -> Callable[[], object]:
    """The compensator's two input ports evaluated in its context, as its update reads them
    (the ports' public ``Eval``; the sources' outputs are recomputed after each ``SetTime``
    of the whole-update case, cached in between)."""
    comp = case.compensator
    context = comp.GetMyContextFromRoot(case.context)
    est, des = comp.GetInputPort("estimated_state"), comp.GetInputPort("desired_state")

    def run() -> object:
        return est.Eval(context), des.Eval(context)

    return run


def _smc_pass(case: SmcCase, values: Any, log: list) -> Callable[[], None]:
    """The statements of ``SlidingModeControllerReference._update`` and
    :func:`~sot2_drake.systems.smc.sliding_mode_law` (as written)."""
    smc, model, n = case.reference, case.model, case.n
    context = smc.GetMyContextFromRoot(case.reference_context)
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
    """Where the time of one T2 and one Python SMC update goes.

    T2 (public calls only): the whole Drake-dispatched update, the compiled period alone
    (:meth:`~sot2_drake.systems.compensator.FuzzyCompensator.period_call`), the two input
    ports' ``Eval`` and the forward pass alone (``network_output``), interleaved; whole −
    period is Drake's dispatch and the adapter around the period (the port reads included).
    SMC: the statements of ``SlidingModeControllerReference``'s update and of the law (public
    calls, in sequence, a timestamp after each) beside the whole update; whole − direct call
    is Drake's event dispatch into Python. (Parts timed alone, in a tight loop, come out
    faster: warm caches.)"""
    if case.period is None:
        raise RuntimeError("bench: the breakdown needs the compensator's compiled period")
    smc_log: list = []
    cases = {
        "t2 whole": case.simulator_update,
        "t2 period": case.period,
        "t2 inputs": _compensator_inputs(case),
        "t2 forward": lambda: network_output(case.bank, case.features, case.params.base),
        "smc whole": smc.reference_update,
        "smc direct": _smc_pass(smc, smc.reference.AllocateDiscreteVariables(), smc_log),
        "smc compiled": smc.simulator_update,
        "smc drake systems": smc.drake_systems_update,
    }
    times = interleaved(cases, settings.update_samples, settings.block, seed=2)
    med = {k: float(np.median(t)) for k, t in times.items()}

    def row(part: str, us: float, whole: float) -> dict[str, Any]:
        return {"part": part, "median_us": us, "share": us / whole}

    whole = med["t2 whole"]
    rest = max(whole - med["t2 period"], 0.0)
    t2 = {"whole_median_us": whole, "period_median_us": med["t2 period"],
          "parts": [row(T2_PARTS[0], med["t2 inputs"], whole),
                    row(T2_PARTS[1], med["t2 period"], whole), row(T2_REST, rest, whole)],
          "forward_pass_alone_us": med["t2 forward"]}
    smc_whole = med["smc whole"]
    parts_us = np.median(np.array(smc_log, dtype=float), axis=0) / 1000.0
    smc_rows = [row(p, float(u), smc_whole) for p, u in zip(SMC_PARTS, parts_us, strict=True)]
    direct = med["smc direct"]
    smc_rows.append(row("Drake event dispatch into Python (whole − direct call)",
                        max(smc_whole - direct, 0.0), smc_whole))
    return {
        "t2": {"dof": case.n, "active_rules": case.active,
               "max_rules": case.params.base.max_rules, **t2},
        "smc": {"dof": smc.n, "whole_median_us": smc_whole, "direct_call_median_us": direct,
                "parts": smc_rows, "compiled_whole_median_us": med["smc compiled"],
                "drake_systems_whole_median_us": med["smc drake systems"]},
    }


# --------------------------------------------------------------------------------------------
# Part 2: the closed loop of scenario 5.2
