"""A finished run: its :class:`RunResult`, and its metrics from its full logs or from its
running sums.

:func:`from_logs` computes them from the logged samples (``logging.mode`` full);
:func:`from_sums` reads them from the run's
:class:`~sot2_drake.systems.metrics_sink.MetricsSink` (``logging.mode`` metrics, or auto
past its threshold): the same numbers, to summation round-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context

from sot2_drake.core.metrics import TrackingMetrics, saturated_fraction, tracking_metrics
from sot2_drake.scenario.learned_memory import LearnedMemory
from sot2_drake.scenario.schema import Scenario
from sot2_drake.systems.metrics_sink import MetricsSink

Logs = dict[str, tuple[np.ndarray, np.ndarray]]


def run_header(scenario: Scenario) -> dict[str, object]:
    """What every JSON summary of a run starts with: which scenario, controller, seed, window."""
    return {
        "scenario": scenario.name or Path(scenario.source).stem,
        "source": scenario.source,
        "controller": scenario.controller,
        "seed": scenario.seed,
        "duration": scenario.duration,
        "transient": scenario.metrics.transient,
    }


@dataclass
class RunResult:
    """What one simulated run produced: logs by name, metrics, timing."""

    scenario: Scenario
    logs: dict[str, tuple[np.ndarray, np.ndarray]]
    metrics: TrackingMetrics | None
    """None when the run diverged."""
    wall_time_s: float
    status: str = "ok"
    """"ok" or "diverged" (stopped early: see ``diverged_at`` and ``message``)."""
    diverged_at: float | None = None
    message: str = ""
    saturated_fraction: np.ndarray | None = None
    """Per joint, the fraction of logged samples whose actuation is at the effort limit (the
    plant clamps it there); None when the actuation was not logged."""
    log_period: float = 0.0
    """The logs' sample period (s); with :attr:`streamed`, decimated."""
    streamed: bool = False
    """Whether the metrics came from running sums (``logging.mode``), the logs decimated."""
    rules: tuple[int, int] | None = None
    """(final, largest) summed rule count from the running sums (streamed runs)."""
    compile_time_s: float = 0.0
    """Seconds numba spent compiling kernels for this run (building it, or inside it): never
    part of :attr:`wall_time_s`."""
    rate_limited_periods: int | None = None
    """With ``driver.torque_rate_limit`` and ``limit_rate``: the periods in which the controller
    clipped its command's rate before sending (None: no limiter)."""
    memory: LearnedMemory | None = None
    """The learned memory the run ended with (every learning system's, see
    :mod:`~sot2_drake.scenario.learned_memory`; ``memory.save(path)`` writes it, and
    ``simulate(..., initial_memory=path)`` warm-starts a run from it); None when the controller
    learns nothing."""

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    @property
    def realtime_factor(self) -> float:
        return self.scenario.duration / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def summary(self) -> dict[str, object]:
        """The JSON summary of the run (the ``--json`` output); a diverged run has
        ``status: diverged``, ``diverged_at`` (s), ``message`` and null metrics."""
        metrics = self.metrics
        return {
            **run_header(self.scenario),
            "status": self.status,
            **({"diverged_at": self.diverged_at, "message": self.message}
               if self.diverged else {}),
            "rmse": None if metrics is None else metrics.rmse.tolist(),
            "rmse_after_transient": (
                None if metrics is None else metrics.rmse_after_transient.tolist()
            ),
            "max_abs_error": None if metrics is None else metrics.max_abs_error.tolist(),
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.realtime_factor,
            "saturated_fraction": (
                None if self.saturated_fraction is None else self.saturated_fraction.tolist()
            ),
            **self.rule_counts(),
            **({} if self.rate_limited_periods is None
               else {"rate_limited_periods": self.rate_limited_periods}),
        }

    def rule_counts(self) -> dict[str, int]:
        """``final_rules`` and ``max_rules_seen`` (summed over networks), for fuzzy controllers."""
        if self.rules is not None:
            return {"final_rules": self.rules[0], "max_rules_seen": self.rules[1]}
        if "num_rules" not in self.logs:
            return {}
        rules = self.logs["num_rules"][1].sum(axis=0)
        return {"final_rules": int(rules[-1]), "max_rules_seen": int(rules.max())}


@dataclass(frozen=True)
class Outcome:
    """What the metrics of a run say: the metrics (None when the run diverged or its error is
    not finite), the saturated fraction per joint and the rule counts (None when not kept),
    and the time of the last sample when the error is not finite."""

    metrics: TrackingMetrics | None
    saturated: np.ndarray | None
    rules: tuple[int, int] | None
    not_finite_at: float | None = None


def from_logs(plant: MultibodyPlant, logs: Logs, transient: float, diverged: bool) -> Outcome:
    """The metrics of the logged ``tracking_error`` (per joint), the saturated fraction of the
    logged ``actuation`` and, from the logs, no rule counts (``RunResult.rule_counts`` reads
    the ``num_rules`` log itself)."""
    saturated = _saturated_fraction(plant, logs)
    if diverged:
        return Outcome(None, saturated, None)
    times, error = logs["tracking_error"]
    if not np.all(np.isfinite(error)):
        return Outcome(None, saturated, None, float(times[-1]))
    n = plant.num_velocities()
    return Outcome(tracking_metrics(times, error[:n], transient), saturated, None)


def from_sums(plant: MultibodyPlant, sink: MetricsSink, context: Context, transient: float,
              diverged: bool) -> Outcome:
    """The same from the sums ``sink`` holds in the run's final ``context``."""
    totals = sink.totals(context)
    saturated = None
    if totals.at_limit is not None and totals.count:
        saturated = np.abs(plant.MakeActuationMatrix()) @ (totals.at_limit / totals.count)
    rules = None if totals.final_rules is None else (totals.final_rules, totals.max_rules_seen)
    if diverged:
        return Outcome(None, saturated, rules)
    if totals.non_finite:
        return Outcome(None, saturated, rules, totals.last_time)
    metrics = TrackingMetrics(rmse=totals.rmse(),
                              rmse_after_transient=totals.rmse_after_transient(),
                              max_abs_error=totals.max_abs_error, transient=float(transient))
    return Outcome(metrics, saturated, rules)


def _saturated_fraction(plant: MultibodyPlant, logs: Logs) -> np.ndarray | None:
    """Per joint (joint order), the fraction of logged ``actuation`` samples at the effort
    limit (actuator order in the log, mapped through the actuation matrix)."""
    if "actuation" not in logs:
        return None
    by_actuator = saturated_fraction(logs["actuation"][1], plant.GetEffortUpperLimits())
    return np.abs(plant.MakeActuationMatrix()) @ by_actuator
