"""A run's metrics kept as running sums, without keeping its samples: :class:`MetricsSink`.

A ``VectorLogSink`` keeps every sample of its signal, so a long run's memory grows with its
length (scenario 5.2 with every logger: ~0.9 MB per simulated second). The metrics need only
running sums: per joint Σe² over the whole run and over t >= the transient, max |e|, the sample
counts, the samples at the effort limit, and the last and largest rule count. This sink holds
them in its state and adds one sample every ``period``, at the times a ``VectorLogSink`` of the
same period samples (0, p, 2p, …): its metrics are those of the full log, up to the order of
summation.

The sink samples in a periodic *unrestricted* update. At a sample time Drake applies every
system's unrestricted updates from the same context, before the discrete updates: the sink sees
the values a logger publishing at that time sees (the controllers' held torques before their
update, the noise sources' samples before their next draw). The last sample, at the run's end
time, is published by a logger but no update follows it: :meth:`MetricsSink.totals` adds it
from the final context.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Context, LeafSystem, State

__all__ = ["MetricsSink", "StreamedTotals"]


@dataclass(frozen=True)
class StreamedTotals:
    """What a :class:`MetricsSink` holds at the end of a run (per joint where an array)."""

    sum_squares: np.ndarray
    """Σ e_i² over every sample."""
    sum_squares_after: np.ndarray
    """Σ e_i² over the samples at t >= ``transient``."""
    max_abs_error: np.ndarray
    """max |e_i| over every sample (NaN once a sample was NaN)."""
    count: int
    count_after: int
    non_finite: int
    """Samples with a non-finite error entry."""
    at_limit: np.ndarray | None
    """Per actuator, the samples with |actuation| >= its effort limit (None: not watched)."""
    final_rules: int | None
    """The rule count (summed over networks) at the last sample (None: not watched)."""
    max_rules_seen: int | None
    last_time: float
    """The time of the last sample (NaN before the first)."""

    def rmse(self) -> np.ndarray:
        """RMSE per joint over every sample."""
        return np.sqrt(self.sum_squares / self.count)

    def rmse_after_transient(self) -> np.ndarray:
        """RMSE per joint over the samples at t >= the transient (ValueError if none)."""
        if self.count_after == 0:
            raise ValueError("no sample at or after the transient window")
        return np.sqrt(self.sum_squares_after / self.count_after)


class MetricsSink(LeafSystem):
    """Running sums of a run's tracking metrics, sampled every ``period`` s from ``t = 0``.

    Inputs: ``tracking_error`` [e; ė] (the first ``num_joints`` entries are summed), and
    optionally ``actuation`` (with ``effort_limits``, actuator order: the samples at the limit
    are counted) and ``num_rules`` (``num_networks`` entries: the summed count's last and
    largest value). Its one discrete-state group holds the sums; it has no output.

    .. pydrake_system::

        name: MetricsSink
        input_ports:
        - tracking_error
        - actuation (optional)
        - num_rules (optional)
    """

    def __init__(
        self,
        num_joints: int,
        period: float,
        transient: float,
        effort_limits: np.ndarray | None = None,
        num_networks: int = 0,
    ) -> None:
        LeafSystem.__init__(self)
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f"MetricsSink: period must be > 0, got {period}")
        n = int(num_joints)
        self._n = n
        self._transient = float(transient)
        self._period = float(period)
        self._error = self.DeclareVectorInputPort("tracking_error", 2 * n)
        self._limits = None
        self._actuation = None
        if effort_limits is not None:
            self._limits = np.asarray(effort_limits, dtype=float).reshape(-1)
            self._actuation = self.DeclareVectorInputPort("actuation", self._limits.size)
        self._rules = None
        if num_networks:
            self._rules = self.DeclareVectorInputPort("num_rules", int(num_networks))
        na = 0 if self._limits is None else self._limits.size
        # layout: Σe² (n), Σe² after (n), max|e| (n), count, count after, non-finite,
        # last time, at the limit (na), final rules, max rules
        self._cuts = np.cumsum([0, n, n, n, 1, 1, 1, 1, na, 1, 1]).tolist()
        initial = np.zeros(self._cuts[-1])
        initial[self._cuts[6]] = math.nan
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._sample)

    @property
    def num_joints(self) -> int:
        return self._n

    def _add(self, sums: np.ndarray, time: float, context: Context) -> None:
        """Adds the inputs' sample at ``time`` to ``sums`` (the state vector, in place)."""
        n, cut = self._n, self._cuts
        e = self._error.Eval(context)[:n]
        squares = e * e
        sums[0:n] += squares
        if time >= self._transient:
            sums[n:2 * n] += squares
            sums[cut[4]] += 1.0
        np.fmax(sums[2 * n:3 * n], np.abs(e), out=sums[2 * n:3 * n])
        if not np.all(np.isfinite(e)):
            sums[cut[5]] += 1.0
            sums[2 * n:3 * n][np.isnan(e)] = math.nan
        sums[cut[3]] += 1.0
        sums[cut[6]] = time
        if self._actuation is not None:
            sums[cut[7]:cut[8]] += np.abs(self._actuation.Eval(context)) >= self._limits
        if self._rules is not None:
            total = float(np.sum(self._rules.Eval(context)))
            sums[cut[8]] = total
            sums[cut[9]] = total if sums[cut[3]] == 1.0 else max(sums[cut[9]], total)

    def _sample(self, context: Context, state: State) -> None:
        sums = state.get_mutable_discrete_state().get_mutable_vector(
            self._state_index).get_mutable_value()
        self._add(sums, context.get_time(), context)

    def totals(self, context: Context) -> StreamedTotals:
        """The sums held in ``context`` (a root context: the diagram's, or this system's own),
        with the sample at the context's time added when that time is a sample time no update
        has taken yet (the run's last sample, which a logger publishes at the end)."""
        mine = self.GetMyContextFromRoot(context)
        sums = np.array(mine.get_discrete_state(self._state_index).get_value())
        time = mine.get_time()
        cut = self._cuts
        steps = time / self._period
        on_grid = abs(steps - round(steps)) <= 1e-9 * max(1.0, steps)
        if on_grid and not sums[cut[6]] == time:  # NaN before the first sample
            self._add(sums, time, mine)
        n = self._n
        count = int(sums[cut[3]])
        return StreamedTotals(
            sum_squares=sums[0:n].copy(),
            sum_squares_after=sums[n:2 * n].copy(),
            max_abs_error=sums[2 * n:3 * n].copy(),
            count=count,
            count_after=int(sums[cut[4]]),
            non_finite=int(sums[cut[5]]),
            at_limit=None if self._actuation is None else sums[cut[7]:cut[8]].copy(),
            final_rules=None if self._rules is None else int(sums[cut[8]]),
            max_rules_seen=None if self._rules is None else int(sums[cut[9]]),
            last_time=float(sums[cut[6]]),
        )
