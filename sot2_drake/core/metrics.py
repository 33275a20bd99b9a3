"""Tracking metrics from logged trajectories."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrackingMetrics:
    """Per-joint summaries of the tracking error e = q_d − q (rad for revolute joints).

    Attributes:
        rmse: root-mean-square error over every logged sample of the run.
        rmse_after_transient: the same over the samples with t >= ``transient``.
        max_abs_error: max |e| over the run.
        transient: the start of the second window, s.
    """

    rmse: np.ndarray
    rmse_after_transient: np.ndarray
    max_abs_error: np.ndarray
    transient: float


def rmse(error: np.ndarray) -> np.ndarray:
    """Root-mean-square over samples of an error log shaped (joints, samples)."""
    error = np.asarray(error, dtype=float)
    if error.ndim != 2 or error.shape[1] == 0:
        raise ValueError(f"expected an error log shaped (joints, samples), got {error.shape}")
    return np.sqrt(np.mean(error**2, axis=1))


def tracking_metrics(times: np.ndarray, error: np.ndarray, transient: float) -> TrackingMetrics:
    """RMSE over the whole run and after ``transient`` seconds, and max |e|, per joint.

    ``error`` is shaped (joints, samples) as Drake's VectorLog stores it, sampled at ``times``.
    """
    times = np.asarray(times, dtype=float)
    error = np.asarray(error, dtype=float)
    if times.shape != (error.shape[-1],):
        raise ValueError(f"{times.shape[0]} sample times for {error.shape[-1]} samples")
    after = times >= transient
    if not np.any(after):
        raise ValueError(f"no sample at or after the transient window ({transient} s)")
    return TrackingMetrics(
        rmse=rmse(error),
        rmse_after_transient=rmse(error[:, after]),
        max_abs_error=np.max(np.abs(error), axis=1),
        transient=float(transient),
    )


def saturated_fraction(torque: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Per row of ``torque`` (shaped (joints, samples)), the fraction of samples at or beyond
    its limit, |τ_i| >= limit_i (0 for an unlimited row, limit = inf)."""
    torque = np.asarray(torque, dtype=float)
    limits = np.asarray(limits, dtype=float)
    if torque.ndim != 2 or torque.shape[0] != limits.size:
        raise ValueError(f"expected {limits.size} rows of torque samples, got {torque.shape}")
    if torque.shape[1] == 0:
        return np.zeros(limits.size)
    return np.mean(np.abs(torque) >= limits[:, None], axis=1)
