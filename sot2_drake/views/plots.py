"""Figures from logged runs (matplotlib with the Agg backend: no screen needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(figure: plt.Figure, path: Path) -> Path:
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def plot_tracking_errors(
    runs: Sequence[tuple[str, np.ndarray, np.ndarray]],
    path: str | Path,
    title: str = "",
    transient: float | None = None,
) -> Path:
    """One panel per joint of e = q_d − q against time, one curve per labelled run.

    ``runs`` holds (label, times, error) with error shaped (joints, samples).
    """
    path = Path(path)
    num_joints = runs[0][2].shape[0]
    figure, axes = plt.subplots(num_joints, 1, sharex=True, figsize=(8, 1.9 * num_joints + 0.8))
    axes = np.atleast_1d(axes)
    for label, times, error in runs:
        for joint, axis in enumerate(axes):
            axis.plot(times, error[joint], linewidth=0.9, label=label)
    for joint, axis in enumerate(axes):
        axis.set_ylabel(f"e{joint + 1} (rad)")
        axis.grid(True, alpha=0.3)
        if transient:
            axis.axvline(transient, color="0.5", linestyle=":", linewidth=0.8)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(loc="upper right", fontsize="small")
    if title:
        axes[0].set_title(title)
    return _save(figure, path)


def plot_rule_counts(
    panels: Sequence[tuple[str, Sequence[tuple[str, np.ndarray, np.ndarray]]]],
    path: str | Path,
    title: str = "",
) -> Path:
    """Rule count K against time (summed over networks): one panel per (subtitle, runs),
    one step curve per labelled run (label, times, rules)."""
    path = Path(path)
    figure, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels) + 0.6),
                                sharex=True)
    axes = np.atleast_1d(axes)
    for axis, (subtitle, runs) in zip(axes, panels, strict=True):
        for label, times, rules in runs:
            axis.step(times, np.asarray(rules).sum(axis=0), where="post", label=label)
        axis.set_ylabel("number of rules")
        axis.set_title(subtitle, fontsize="medium")
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    if title:
        figure.suptitle(title)
    return _save(figure, path)


def plot_index(
    times: np.ndarray,
    index: np.ndarray,
    alpha_grow: float,
    alpha_prune: float,
    path: str | Path,
    title: str = "",
) -> Path:
    """The rule index k_d of (33) against time, with the growth and pruning thresholds."""
    path = Path(path)
    figure, axis = plt.subplots(figsize=(8, 3.2))
    values = np.asarray(index)
    for row, series in enumerate(values):
        label = "k_d" if values.shape[0] == 1 else f"k_d, network {row + 1}"
        axis.plot(times, series, linewidth=0.8, label=label)
    axis.axhline(alpha_grow, color="tab:green", linestyle="--", label=f"α1 = {alpha_grow:g}, grow")
    axis.axhline(alpha_prune, color="tab:red", linestyle="--", label=f"α2 = {alpha_prune:g}, prune")
    axis.set_xlabel("time (s)")
    axis.set_ylabel("index k_d")
    axis.set_ylim(-0.02, 1.02)
    axis.grid(True, alpha=0.3)
    axis.legend(loc="lower right", fontsize="small")
    if title:
        axis.set_title(title)
    return _save(figure, path)


def plot_compensation_vs_residual(
    runs: Sequence[tuple[str, np.ndarray, np.ndarray]],
    residual: tuple[np.ndarray, np.ndarray] | None,
    rules: Sequence[tuple[str, np.ndarray, np.ndarray]],
    path: str | Path,
    title: str = "",
) -> Path:
    """Per joint, each labelled compensator's output u_c (label, times, (joints, samples)) over
    the torque the controller's model misses (``model_residual``: times, data), and a last
    panel with the rule counts (label, times, rules): does the network learn what it should?"""
    path = Path(path)
    num_joints = (runs[0][2] if runs else residual[1]).shape[0]
    panels = num_joints + (1 if rules else 0)
    figure, axes = plt.subplots(panels, 1, sharex=True, figsize=(8, 1.9 * panels + 0.8))
    axes = np.atleast_1d(axes)
    for joint in range(num_joints):
        axis = axes[joint]
        if residual is not None:
            axis.plot(residual[0], residual[1][joint], color="k", linewidth=1.2,
                      label="model residual")
        for label, times, data in runs:
            axis.plot(times, data[joint], linewidth=0.8, label=label)
        axis.set_ylabel(f"τ{joint + 1} (N·m)")
        axis.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    if rules:
        axis = axes[-1]
        for label, times, counts in rules:
            axis.step(times, np.asarray(counts).sum(axis=0), where="post", label=label)
        axis.set_ylabel("rules")
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    if title:
        axes[0].set_title(title)
    return _save(figure, path)
