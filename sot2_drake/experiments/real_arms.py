"""Every controller on every real arm: the table of ``docs/robots.md``.

Runs each scenario of ``diagrams/robots/*.yaml`` (one per arm of
:data:`~sot2_drake.systems.robots.ROBOTS`, its disturbances scaled to the arm's effort limits)
with each controller and seed, and reports per arm and controller the RMSE after the
scenario's transient (mean over joints, then mean ± sample standard deviation over the seeds),
the worst joint, the largest fraction of time a joint's torque sat at its URDF effort limit,
and the median real-time factor. Runs go to a process pool (``--jobs``); the real-time factor
is then that of runs sharing the machine.

    python -m sot2_drake.experiments.real_arms --seeds 3 --jobs 2 --out out/real_arms.md

``--arms ur5,panda`` runs only those arms' scenarios; ``--arms-table`` prints the table of the
arms themselves (DOF, mass, effort limits, the scenarios' rotor inertias) instead, from the
loaded plants (:func:`format_arms_table`).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sot2_drake.scenario.schema import load_scenario, with_overrides
from sot2_drake.scenario.wiring import simulate

CONTROLLERS: tuple[str, ...] = ("smc", "smc_i", "t1", "t2", "idc", "pid", "adaptive")
DIAGRAMS = Path(__file__).resolve().parents[2] / "diagrams" / "robots"


@dataclass(frozen=True)
class ArmRun:
    """One run's outcome (``rmse`` and ``saturated`` per joint; empty when it diverged)."""

    arm: str
    controller: str
    seed: int
    status: str
    rmse: tuple[float, ...]
    saturated: tuple[float, ...]
    realtime_factor: float


def run_one(path: str, controller: str, seed: int, duration: float | None = None) -> ArmRun:
    """Simulates the scenario at ``path`` with ``controller`` and ``seed``."""
    scenario = with_overrides(load_scenario(path), controller=controller, seed=seed,
                              duration=duration)
    result = simulate(scenario, logs=("tracking_error", "actuation"))  # what ArmRun reads
    metrics = result.metrics
    arm = scenario.arm.name
    if result.diverged or metrics is None:
        return ArmRun(arm, controller, seed, "diverged", (), (), result.realtime_factor)
    saturated = result.saturated_fraction
    return ArmRun(
        arm, controller, seed, "ok", tuple(metrics.rmse_after_transient.tolist()),
        () if saturated is None else tuple(saturated.tolist()), result.realtime_factor,
    )


def run_table(
    paths: Sequence[Path],
    controllers: Sequence[str] = CONTROLLERS,
    seeds: int = 3,
    jobs: int = 1,
    duration: float | None = None,
) -> list[ArmRun]:
    """Every scenario × controller × seed (0 … seeds-1), in ``jobs`` processes."""
    specs = [(str(p), c, s) for p in paths for c in controllers for s in range(seeds)]
    if jobs <= 1:
        return [run_one(*spec, duration) for spec in specs]
    with concurrent.futures.ProcessPoolExecutor(jobs) as pool:
        futures = [pool.submit(run_one, *spec, duration) for spec in specs]
        return [future.result() for future in futures]


def summarize(runs: Sequence[ArmRun]) -> list[dict[str, object]]:
    """One row per (arm, controller), in the order first seen."""
    groups: dict[tuple[str, str], list[ArmRun]] = {}
    for run in runs:
        groups.setdefault((run.arm, run.controller), []).append(run)
    rows = []
    for (arm, controller), group in groups.items():
        ok = [r for r in group if r.status == "ok"]
        means = np.array([np.mean(r.rmse) for r in ok])
        rows.append({
            "arm": arm,
            "controller": controller,
            "seeds": len(group),
            "diverged": len(group) - len(ok),
            "rmse_mean": float(means.mean()) if ok else math.nan,
            "rmse_sd": float(means.std(ddof=1)) if len(ok) > 1 else math.nan,
            "rmse_worst_joint": max((max(r.rmse) for r in ok), default=math.nan),
            "saturated_max": max((max(r.saturated, default=0.0) for r in ok), default=math.nan),
            "realtime_factor": float(np.median([r.realtime_factor for r in group])),
        })
    return rows


def format_table(rows: Sequence[dict[str, object]]) -> str:
    """The Markdown table of :func:`summarize`'s rows (RMSE in mrad)."""
    lines = [
        "| arm | controller | RMSE after the transient, mrad (mean ± sd over seeds) "
        "| worst joint, mrad | time at the effort limit (max joint) | real-time factor |",
        "|---|---|--:|--:|--:|--:|",
    ]
    for row in rows:
        if row["diverged"]:
            lines.append(f"| {row['arm']} | {row['controller']} | diverged in "
                         f"{row['diverged']} of {row['seeds']} seeds | | | |")
            continue
        sd = "" if math.isnan(row["rmse_sd"]) else f" ± {1e3 * row['rmse_sd']:.3f}"
        lines.append(
            f"| {row['arm']} | {row['controller']} | {1e3 * row['rmse_mean']:.3f}{sd} | "
            f"{1e3 * row['rmse_worst_joint']:.3f} | {100 * row['saturated_max']:.1f} % | "
            f"{row['realtime_factor']:.1f}x |"
        )
    return "\n".join(lines)


def _numbers(values: Sequence[float], digits: str) -> str:
    """``v each`` when every value is the same, else the values, comma-separated."""
    if len(set(values)) == 1:
        return f"{values[0]:{digits}} each"
    return ", ".join(f"{value:{digits}}" for value in values)


def format_arms_table(names: Sequence[str] | None = None) -> str:
    """The Markdown table of the arms of :data:`~sot2_drake.systems.robots.ROBOTS` (all, or
    ``names``): description, DOF, total mass, the URDF's effort limits as the loaded plant
    has them, and the reflected rotor inertias the scenarios set. Needs example-robot-data."""
    from sot2_drake.systems.robots import ROBOTS, robot_info

    lines = [
        "| name | arm | DOF | mass (kg) | effort limits (N·m, URDF) "
        "| rotor inertia (kg·m², scenario) |",
        "|---|---|--:|--:|---|---|",
    ]
    for name in names or ROBOTS:
        spec, info = ROBOTS[name], robot_info(name)
        lines.append(
            f"| `{name}` | {spec.description} | {len(info.joint_names)} | "
            f"{info.total_mass:.2f} | {', '.join(f'{v:g}' for v in info.effort_limits)} | "
            f"{_numbers(spec.rotor_inertia, '.3g')} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sot2_drake.experiments.real_arms",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--diagrams", default=str(DIAGRAMS),
                        help="folder of the arm scenarios (diagrams/robots)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (1: this one)")
    parser.add_argument("--duration", type=float, help="simulated seconds (overrides)")
    parser.add_argument("--arms", help="comma-separated arm names (default: every scenario "
                                       "of --diagrams)")
    parser.add_argument("--arms-table", action="store_true",
                        help="the table of the arms (DOF, mass, limits), no runs")
    parser.add_argument("--out", help="also write the table to this Markdown file")
    args = parser.parse_args(argv)
    arms = args.arms.split(",") if args.arms else None
    if args.arms_table:
        table = format_arms_table(arms)
    else:
        paths = sorted(Path(args.diagrams).glob("*.yaml"))
        if arms is not None:
            paths = [path for path in paths if path.stem in arms]
        if not paths:
            print(f"no scenario in {args.diagrams}"
                  + (f" for {args.arms}" if arms else ""), file=sys.stderr)
            return 2
        runs = run_table(paths, args.controllers.split(","), args.seeds, args.jobs,
                         args.duration)
        table = format_table(summarize(runs))
    print(table)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
