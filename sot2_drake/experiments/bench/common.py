"""What every part of the bench shares: its settings, statistics and interleaved timing,
the banks and parameters it times, and the scenario it runs."""

from __future__ import annotations

import dataclasses
import gc
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, System
from pydrake.systems.primitives import ConstantVectorSource

from sot2_drake.core.fuzzy.cycle import evolving_step_packed
from sot2_drake.core.fuzzy.network import FuzzyParameters, RuleBank
from sot2_drake.core.fuzzy.options import EvolvingParameters
from sot2_drake.core.paper_model import PaperArmParameters
from sot2_drake.scenario.plant_config import MetricsConfig, PaperArmConfig, SerialChainConfig
from sot2_drake.scenario.schema import Scenario, load_scenario, with_overrides
from sot2_drake.systems.arm import PaperArm, SerialChain, serial_chain_links
from sot2_drake.systems.controller_model import ControllerModel

SCENARIO_FILE = "paper_5_2_jitter_interference.yaml"
CLOSED_LOOP_CONTROLLERS: tuple[str, ...] = ("smc", "t2", "idc")
"""The controllers of part 2; ``idc`` (Drake's InverseDynamicsController, the compiled
friction: no Python system in its diagram) is the reference every wall time is divided by."""
ARMS: dict[str, int] = {"paper_3dof": 3, "chain_7dof": 7}
ROBOT_ARMS: dict[str, tuple[str, int]] = {"panda_7dof": ("robots/panda.yaml", 7)}
"""Real arms whose SMC and T2 updates part 1 also times: (scenario under ``--diagrams``, DOF);
skipped, with a note, without example-robot-data (the extra ``robots``)."""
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


def timing_stats(samples_us: np.ndarray) -> dict[str, float]:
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
    params: EvolvingParameters | FuzzyParameters, features: np.ndarray, active: int,
    rng: np.random.Generator,
) -> RuleBank:
    """A bank with exactly ``active`` rules in its first slots: centres within ~θ_M of
    ``features``, widths θ_M·U[0.8, 1.2], consequents N(0, 0.5²), ``cycle`` = BANK_CYCLE.

    With :class:`~sot2_drake.core.fuzzy.options.EvolvingParameters` (what a compensator
    runs) the bank is ``params.new_bank()``, weights ``(B, R, P·m)``; with the inference
    settings alone (:class:`~sot2_drake.core.fuzzy.network.FuzzyParameters`, for
    ``network_output``) weights ``(B, R, m)``. With constant consequents (P = 1) both draw
    the same bank from the same ``rng``."""
    base = params.base if isinstance(params, EvolvingParameters) else params
    if not 1 <= active <= base.max_rules:
        raise ValueError(f"active rules must be in [1, {base.max_rules}], got {active}")
    bank = params.new_bank()
    b, k, d, width = base.batch, active, base.n_inputs, bank.weights.shape[-1]
    theta = base.initial_width_vector
    bank.centers[:, :k] = features[:, None, :] + rng.normal(0.0, 0.7, (b, k, d)) * theta
    bank.widths[:, :k] = theta * rng.uniform(0.8, 1.2, (b, k, d))
    bank.weights[:, :k] = rng.normal(0.0, 0.5, (b, k, width))
    bank.active[:, :k] = True
    bank.cycle = BANK_CYCLE
    return bank


def bench_model(arm: str) -> ControllerModel:
    """The controllers' model of a bench arm (:data:`ARMS`): the paper arm or the chain, with
    their scenarios' Coulomb friction."""
    if arm == "paper_3dof":
        recipe, friction = PaperArm(PaperArmParameters()), PaperArmConfig().coulomb_friction
    else:
        recipe = SerialChain(tuple(serial_chain_links(ARMS[arm])))
        friction = SerialChainConfig().coulomb_friction
    return ControllerModel(recipe, coulomb_friction=tuple(friction))


def steady_parameters(
    params: EvolvingParameters, bank: RuleBank, features: np.ndarray, error: np.ndarray,
    regressors: np.ndarray | None = None,
) -> EvolvingParameters:
    """``params`` with α1 = k_d/2 and α2 = (1 + k_d)/2 around the index k_d that one cycle
    (:func:`~sot2_drake.core.fuzzy.cycle.evolving_step_packed`, a zero activity) computes
    for this bank and input (k_d does not depend on the thresholds), so with growth and
    pruning on the index (the paper preset) the cycle changes no structure.
    ``regressors``: ξ, ``(B, P − 1)`` (none with constant consequents)."""
    base = params.base
    if regressors is None:
        regressors = np.zeros((base.batch, params.n_regressors - 1))
    activity = np.zeros(base.batch * base.max_rules)
    kd = evolving_step_packed(bank.pack(), activity, features, error, regressors, params).k_d
    low, high = float(np.min(kd)), float(np.max(kd))
    alpha_grow, alpha_prune = 0.5 * low, 0.5 * (1.0 + high)
    if not (0.0 < alpha_grow < alpha_prune < 1.0):
        raise RuntimeError(f"bench: rule index {kd} leaves no room for the thresholds")
    steady = dataclasses.replace(base, alpha_grow=alpha_grow, alpha_prune=alpha_prune)
    return dataclasses.replace(params, base=steady)


def in_diagram(system: System, inputs: dict[str, np.ndarray]) -> tuple[Diagram, Context]:
    """``system`` with every named input fed by a constant source; the root context."""
    builder = DiagramBuilder()
    builder.AddSystem(system)
    for name, value in inputs.items():
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), system.GetInputPort(name))
    diagram = builder.Build()
    return diagram, diagram.CreateDefaultContext()


def periodic_update(diagram: Diagram, context: Context) -> Callable[[], object]:
    """One Drake-dispatched periodic discrete update of ``diagram`` (computed, not applied).

    Setting the time invalidates the cached update and every output whose prerequisites are
    Drake's default (all sources, time included), so a compiled controller's chain is
    recomputed too, as from a new state (measured: within 0.4 µs of writing a new state into
    the source each time)."""
    set_time, evaluate = context.SetTime, diagram.EvalUniquePeriodicDiscreteUpdate

    def update() -> object:
        set_time(1.0)
        return evaluate(context)

    return update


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
