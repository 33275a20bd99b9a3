"""Figures from logged runs (matplotlib with the Agg backend: no screen needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path
