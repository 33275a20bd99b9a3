"""Which signals a built scenario logs, and how often (the ``logging:`` block).

:func:`~sot2_drake.scenario.wiring.build_diagram` names every signal of its diagram worth
logging; :func:`select_signals` keeps the ones asked for (``logging.signals``, or the ``logs``
argument of ``build_diagram`` / ``simulate``; none asked: every one) and :func:`add_loggers`
gives each a ``VectorLogSink`` sampling every ``logging.period`` (0: the control period).

The loggers only read: whatever is logged, the run is the same. A log period is a whole number
of control periods (:func:`~sot2_drake.scenario.schema.validate_scenario` checks it), so its
samples fall on the controller's update times and the simulator takes the same steps; a period
between two updates would cut the fixed RK3 steps there and change the trajectory (3.7e-10 rad
on scenario 5.2 at 2.5 ms). For a few multiples (9, 11, 13 … periods of 1 ms) ``k·p`` and
``(k·m)·h`` differ by one ulp, which costs one extra step of ~1e-18 s at those samples: the
trajectory then agrees to round-off (3e-15 rad), not bit for bit.

The metrics are over the logged samples: with ``logging.period`` > h the RMSE, max |e|, the
saturated fraction and the rule counts are those of the decimated log (the paper and the suite
keep the scenario's period, one sample per control period by default).

``logging.mode`` (``auto``: past ``logging.auto_threshold`` simulated seconds) can keep the
metrics without the samples: :func:`add_metrics_sink` adds a
:class:`~sot2_drake.systems.metrics_sink.MetricsSink` sampling at the logging period (the same
samples the full log would hold), and the loggers then sample every
:func:`decimated_period`, a power-of-two multiple of it that keeps each log within
``logging.max_samples``: the memory of a run no longer grows with its length. A power of two
times the period gives sample times that are exactly the period's own (no extra step).
"""

import math
from collections.abc import Collection, Mapping

import numpy as np
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from sot2_drake.core.checks import ScenarioError
from sot2_drake.systems.metrics_sink import MetricsSink

LOG_SIGNALS: dict[str, str] = {
    "state": "the plant's state [q; q̇]",
    "desired_state": "the reference [q_d; q̇_d]",
    "tracking_error": "[e; ė] = desired − plant state (always logged: the metrics read it)",
    "controller_torque": "the controller's joint torque",
    "actuation": "the torque at the plant's actuation port, actuator order (the saturated "
    "fraction reads it)",
    "estimated_state": "the measured state (with ``measurement_noise``)",
    "base_jitter": "the base-jitter torque (``disturbances.base_jitter``)",
    "signal_interference": "the interference torque (``disturbances.signal_interference``)",
    "viscous_friction": "−b q̇ (``plant_uncertainty.viscous_friction``)",
    "model_residual": "the torque the controllers' model misses (``logging.model_residual``)",
    "acceleration": "the plant's q̈ (``logging.model_residual``)",
    "sliding_surface": "s of the SMC (smc, smc_i, t1, t2, adaptive)",
    "smc_torque": "the SMC's own torque (smc_i, t1, t2)",
    "compensation": "u_c of the compensator or integral (smc_i, t1, t2)",
    "num_rules": "rules per network (t1, t2)",
    "index": "the index function k_d per network (t1, t2)",
    "parameter_estimate": "the Slotine–Li estimate (adaptive)",
    "command": "the torque sent to the arm (co-simulation, controller side)",
}
"""Every signal name the project's wiring and controllers log, with what it is. A name asked
for that this diagram lacks (``num_rules`` of ``smc``) is skipped; a name that is neither here
nor in this diagram is an error (a registered controller's own diagnostic is known to the
diagrams that have it)."""

ALWAYS_LOGGED: tuple[str, ...] = ("tracking_error",)
"""Logged whatever is asked: the metrics and the divergence check of the log read it."""

SUMMARY_LOGS: tuple[str, ...] = ("tracking_error", "actuation", "num_rules")
"""What :meth:`~sot2_drake.scenario.run_metrics.RunResult.summary` reads (the metrics, the
saturated fraction, the rule counts): what a study that keeps only summaries asks for."""


def select_signals(
    signals: Mapping[str, OutputPort], wanted: Collection[str] | None, where: str
) -> dict[str, OutputPort]:
    """The signals of ``signals`` (in their order) named in ``wanted``, plus
    :data:`ALWAYS_LOGGED`; all of them when ``wanted`` is None. Names this diagram lacks but
    :data:`LOG_SIGNALS` knows are skipped; any other name is a ScenarioError that names it
    (``where`` says who asked)."""
    if wanted is None:
        return dict(signals)
    if isinstance(wanted, str):
        raise ScenarioError(f"{where}: expected a list of signal names, got {wanted!r}")
    unknown = [name for name in wanted if name not in signals and name not in LOG_SIGNALS]
    if unknown:
        known = list(signals) + [name for name in LOG_SIGNALS if name not in signals]
        raise ScenarioError(
            f"{where}: unknown signal(s) {', '.join(repr(name) for name in unknown)}; "
            f"expected some of {', '.join(known)}"
        )
    keep = set(wanted) | set(ALWAYS_LOGGED)
    return {name: port for name, port in signals.items() if name in keep}


def add_loggers(
    builder: DiagramBuilder, signals: Mapping[str, OutputPort], period: float
) -> dict[str, VectorLogSink]:
    """A ``VectorLogSink`` named ``log_NAME`` on each signal, sampling every ``period`` s."""
    loggers = {}
    for name, port in signals.items():
        logger = LogVectorOutput(port, builder, period)
        logger.set_name(f"log_{name}")
        loggers[name] = logger
    return loggers


def decimated_period(period: float, duration: float, max_samples: int) -> float:
    """``2^j · period`` for the smallest j >= 0 that keeps a log of ``duration`` s (samples at
    0, p, 2p, … up to ``duration``) within ``max_samples`` samples."""
    factor = 1
    while math.floor(duration / (factor * period) + 1e-9) + 1 > max_samples:
        factor *= 2
    return factor * period


def add_metrics_sink(
    builder: DiagramBuilder,
    signals: Mapping[str, OutputPort],
    num_joints: int,
    period: float,
    transient: float,
    effort_limits: np.ndarray,
) -> MetricsSink:
    """A :class:`~sot2_drake.systems.metrics_sink.MetricsSink` named ``metrics`` on
    ``signals["tracking_error"]``, sampling every ``period`` from 0, and on ``actuation``
    (against ``effort_limits``, actuator order) and ``num_rules`` when ``signals`` has them
    (what the full logs' metrics would read)."""
    actuation = signals.get("actuation")
    rules = signals.get("num_rules")
    sink = builder.AddNamedSystem("metrics", MetricsSink(
        num_joints, period, transient,
        effort_limits=None if actuation is None else effort_limits,
        num_networks=0 if rules is None else rules.size()))
    builder.Connect(signals["tracking_error"], sink.GetInputPort("tracking_error"))
    if actuation is not None:
        builder.Connect(actuation, sink.GetInputPort("actuation"))
    if rules is not None:
        builder.Connect(rules, sink.GetInputPort("num_rules"))
    return sink
