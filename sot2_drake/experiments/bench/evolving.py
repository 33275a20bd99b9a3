"""Part 1b of the bench: the update of the compensator with the general defaults (the
self-evolving cycle: antecedents over q, TSK consequents in [1, q̈_r, q̇_r], s-driven), inside
the Simulator and as the packed core step alone, on the paper arm and the 7-link chain.

The banks hold exactly K rules around the current input (the best firing above the novelty
threshold, every activity well above the pruning threshold), so the timed update changes no
structure (checked after timing, on both paths).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from sot2_drake.core.fuzzy.composite import CompositeSample
from sot2_drake.core.fuzzy.cycle import evolving_step_packed
from sot2_drake.experiments.bench.common import (
    ARMS,
    BANK_CYCLE,
    BenchSettings,
    bench_model,
    in_diagram,
    interleaved,
    periodic_update,
    reference_state,
    timing_stats,
)
from sot2_drake.scenario.fuzzy_config import FuzzyConfig
from sot2_drake.scenario.schema import Scenario
from sot2_drake.systems.compensator import FuzzyCompensator
from sot2_drake.systems.smc import ArmModel

EVOLVING_RULES: dict[str, tuple[int, ...]] = {"paper_3dof": (1, 10, 40), "chain_7dof": (10, 50)}
"""Active rules K per arm (the capacity is max(K, the preset's 40))."""
EFFORT = 2000.0


class AdapterFloor(LeafSystem):
    """The floor of any Python compensator shaped like ``compensator``: its input ports and
    discrete-state groups, and a periodic update that only reads every input, reads the
    learning memory, takes Drake's buffer for the next one and writes y and k_d — what
    :class:`~sot2_drake.systems.compensator.FuzzyCompensator` does around its compiled period
    (Drake's dispatch into Python and its copy of the state included)."""

    def __init__(self, compensator: FuzzyCompensator, context: Context) -> None:
        super().__init__()
        self._inputs = []
        for index in range(compensator.num_input_ports()):
            port = compensator.get_input_port(index)
            self._inputs.append(self.DeclareVectorInputPort(port.get_name(), port.size()))
        state = context.get_discrete_state()
        for group in range(state.num_groups()):
            self.DeclareDiscreteState(np.array(state.get_value(group)))
        self._output = compensator.learning_slice("output")
        self._index = compensator.learning_slice("index")
        self.DeclarePeriodicDiscreteUpdateEvent(compensator.period, 0.0, self._update)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        for port in self._inputs:
            if port.HasValue(context):
                port.Eval(context)
        context.get_discrete_state().get_value(0)
        memory = discrete_state.get_mutable_value(0)
        discrete_state.set_value(1, memory[self._output])
        discrete_state.set_value(3, memory[self._index])


def evolving_case(scenario: Scenario, model: ArmModel, active: int, seed: int
                  ) -> dict[str, Any]:
    """A default-preset T2 compensator of the arm of ``model`` in a small diagram holding
    ``active`` rules; with the preset's residual fit, ``model`` measures the residual (the
    simulator path) and the core step gets a composite sample (the core path)."""
    n = model.num_joints
    rng = np.random.default_rng(seed)
    x, x_d, a_d = reference_state(n, rng)
    fuzzy = dataclasses.replace(FuzzyConfig(preset="default"), kernel=scenario.fuzzy.kernel,
                                max_rules=max(active, 40))
    lam = np.asarray(scenario.smc.surface_gain, dtype=float)
    compensator = fuzzy.make_compensator(
        n, scenario.control_period, effort_limits=np.full(n, EFFORT), surface_gain=lam,
        feedback_gain=np.asarray(scenario.smc.feedback_gain, dtype=float), model=model)
    params = compensator.params
    features, signal = compensator.network_input(x, x_d, a_d)
    xi = compensator.regressor_input(x, x_d, a_d)
    bank = params.new_bank()
    theta = params.base.initial_width_vector
    bank.centers[0, :active] = features[0] + rng.normal(0.0, 0.3, (active, theta.size)) * theta
    bank.centers[0, 0] = features[0]  # the current input fires rule 0 fully: no novelty
    bank.weights[0, :active] = rng.normal(0.0, 5.0, (active, params.weight_width))
    bank.active[0, :active] = True
    bank.cycle = BANK_CYCLE
    activity = np.zeros(params.base.max_rules)
    activity[:active] = 0.5
    inputs = {"estimated_state": x, "desired_state": x_d, "desired_acceleration": a_d,
              "commanded_torque": np.full(n, 10.0), "reported_torque": np.full(n, 10.0)}
    diagram, context = in_diagram(compensator, inputs)
    local = compensator.GetMyMutableContextFromRoot(context)
    compensator.set_rule_bank(local, bank)
    compensator.set_learning_part(local, "activity", activity)
    for _ in range(2 if "sample" in compensator.learning_parts else 0):
        # the sampler's memory as in a running loop: a period seen, then the filter started
        # (else every update would find no sample, and time no fit)
        memory = compensator.EvalUniquePeriodicDiscreteUpdate(local).get_vector(0).value()
        compensator.set_learning_part(local, "sample", memory[compensator.learning_slice("sample")])
    vector = bank.pack()

    sample = None
    if params.residual_learning != "none":
        sample = CompositeSample(params.new_covariance(), params.new_fit(), features, xi,
                                 rng.normal(0.0, 10.0, (params.base.batch, n)))

    def core() -> object:
        return evolving_step_packed(vector, activity, features, signal, xi, params,
                                    composite=sample)

    case = {"n": n, "active": active, "capacity": params.base.max_rules,
            "simulator": periodic_update(diagram, context), "core": core}
    period = compensator.period_call(local)
    if period is not None:  # the compiled period alone: the rest of "simulator" is the adapter
        case["period"] = period
        floor = AdapterFloor(compensator, local)
        floor_diagram, floor_context = in_diagram(floor, inputs)
        case["adapter_floor"] = periodic_update(floor_diagram, floor_context)
    return case


def case_paths(case: dict[str, Any]) -> dict[str, Callable[[], object]]:
    """The timed calls of an :func:`evolving_case`: ``simulator``, ``core`` and, where the
    period runs compiled, ``period`` and ``adapter_floor`` (:class:`AdapterFloor`)."""
    return {path: case[path] for path in ("simulator", "core", "period", "adapter_floor")
            if path in case}


def bench_evolving(
    scenario: Scenario, settings: BenchSettings
) -> list[dict[str, Any]]:
    """Records like part 1's, controller ``t2_default``, for every arm and K."""
    cases: dict[str, Callable[[], object]] = {}
    labels: dict[str, tuple] = {}
    built = []
    for arm_index, (arm, n) in enumerate(ARMS.items()):
        model = bench_model(arm).arm_model()
        for k in EVOLVING_RULES[arm]:
            case = evolving_case(scenario, model, k, seed=200 + k + arm_index)
            built.append(case)
            for path, call in case_paths(case).items():
                key = f"t2_default/{arm}/{k}/{path}"
                cases[key] = call
                labels[key] = (arm, n, k, case["capacity"], path)
    times = interleaved(cases, settings.update_samples, settings.block, seed=3)
    for case in built:
        rules = case["core"]().num_rules
        values = case["simulator"]()
        if np.any(rules != case["active"]) or np.any(
                np.asarray(values.get_vector(2).value()) != case["active"]):
            raise RuntimeError(f"bench: the {case['active']}-rule default bank changed")
    return [
        {"controller": "t2_default", "arm": arm, "dof": n, "active_rules": k, "max_rules": r,
         "path": path, **timing_stats(times[key])}
        for key, (arm, n, k, r, path) in labels.items()
    ]
