"""The revisiting task of docs/fuzzy.md ("Memory: does the structure pay on a revisiting task?").

Minimum-jerk moves among a FIXED small set of K waypoints in joint space, visited in a random
order with repeats, so that every region of the workspace (and every path between two of
them) comes back many times, under the controller's masses -30 % (a state-dependent model
error). A local rule should remember a region that a single rule must re-learn on each visit;
the RMSE over the last third of the run (``metrics.transient`` = 2/3 of the duration) measures
what is left of that.

    python examples/memory_task.py write   # (re)writes diagrams/memory/*.yaml (deterministic)
    python examples/memory_task.py run [--out out/memory] [--workers 2]
        # sot2-drake suite on those files (smc, t2, t2_one_rule and the arm-unit rate at
        # several max_rules), then the rule counts over time from the suite's logs
    python examples/memory_task.py rules out/memory   # only the tables of a finished run

The waypoints are drawn once with ``numpy.random.default_rng(SEED)`` (:func:`draw_task`) and
written into the YAML, so the scenario files need no script to run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT_DIR = ROOT / "diagrams" / "memory"
SEED = 26
"""The numpy seed of every draw (issue 26)."""
NUM_POINTS = 5
"""K: the waypoints the task moves among."""
SPAN = 1.0
"""Each waypoint's joint angles are uniform in [-SPAN, SPAN] rad."""
MIN_SEPARATION = 0.8
"""Any two waypoints at least this far apart (rad, Euclidean): more than the antecedents' width
θ_M 0.5 rad, so they are distinct regions for the rules."""
MOVE_TIME = (1.5, 2.5)
"""Each move's duration (s), uniform."""
MANY_POINTS = 15
"""K of the third file (revisit15_*): more regions, so that max_rules can bind."""
DWELL = 0.3
"""Rest at each waypoint (s)."""
DURATION = 150.0
"""The run (s); the RMSE window is its last third."""


class Task(NamedTuple):
    points: np.ndarray
    """(K, n) the waypoint set (rad)."""
    order: list[int]
    """The visited waypoints' indices, the first the start."""
    durations: list[float]
    """One per move (s)."""


def draw_task(num_joints: int, seed: int = SEED, num_points: int = NUM_POINTS,
              duration: float = DURATION, separation: float = MIN_SEPARATION) -> Task:
    """K points in [-SPAN, SPAN]^n at least MIN_SEPARATION apart (rejection), then a random
    walk among them (the next point uniform among the other K - 1) with move times uniform in
    MOVE_TIME, until the moves and rests cover ``duration``. Rounded as written in the YAML."""
    rng = np.random.default_rng(seed)
    points: list[np.ndarray] = []
    while len(points) < num_points:
        candidate = np.round(rng.uniform(-SPAN, SPAN, num_joints), 3)
        if all(np.linalg.norm(candidate - p) >= separation for p in points):
            points.append(candidate)
    order = [int(rng.integers(num_points))]
    durations: list[float] = []
    elapsed = DWELL
    while elapsed < duration:
        step = int(rng.integers(1, num_points))
        order.append((order[-1] + step) % num_points)
        durations.append(round(float(rng.uniform(*MOVE_TIME)), 2))
        elapsed += durations[-1] + DWELL
    return Task(np.array(points), order, durations)


def _vector(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def scenario_yaml(name: str, description: str, arm: str, task: Task, note: str,
                  separation: float = MIN_SEPARATION) -> str:
    """The scenario file: each waypoint written once as a YAML anchor (&pK) at its first
    visit, then referred to (*pK), so the file shows the K points and the order."""
    seen: set[int] = set()
    visits = []
    for index in task.order:
        if index in seen:
            visits.append(f"*p{index}")
        else:
            seen.add(index)
            visits.append(f"&p{index} {_vector(task.points[index])}")
    rows, row = [], []
    for visit in visits:
        if row and len(", ".join(row + [visit])) > 76:
            rows.append(", ".join(row))
            row = []
        row.append(visit)
    rows.append(", ".join(row))
    waypoints = ",\n              ".join(rows)
    durations = ", ".join(f"{d:g}" for d in task.durations)
    durations = "\n".join(_wrap(durations, 90, "              "))
    points = "\n".join(f"#   p{i} = {_vector(p)}" for i, p in enumerate(task.points))
    counts = np.bincount(task.order, minlength=len(task.points))
    transient = round(2.0 * DURATION / 3.0, 6)
    return (
        f"# Memory (docs/fuzzy.md, 'Memory: does the structure pay on a revisiting task?'):\n"
        f"# {DURATION:g} s of minimum-jerk moves among K = {len(task.points)} fixed waypoints "
        f"in joint space,\n"
        f"# visited in a random order with repeats, {note}.\n"
        f"# Drawn by examples/memory_task.py (numpy.random.default_rng({SEED})): each point "
        f"uniform in\n"
        f"# [-{SPAN:g}, {SPAN:g}] rad per joint, any two >= {separation:g} rad apart; "
        f"the next point uniform among the\n"
        f"# other K - 1; moves {MOVE_TIME[0]:g}-{MOVE_TIME[1]:g} s (uniform), rests "
        f"{DWELL:g} s.\n# Regenerate: python examples/memory_task.py write\n"
        f"{points}\n"
        f"# visits per point: {', '.join(f'p{i} {c}' for i, c in enumerate(counts))} "
        f"({len(task.durations)} moves).\n"
        f"# RMSE window: the last third, t >= {transient:g} s.\n"
        f"name: {name}\n"
        f"description: {description}\n"
        f"arm: {arm}\n"
        f"reference: !MinimumJerkConfig\n"
        f"  waypoints: [{waypoints}]\n"
        f"  durations: [{durations.lstrip()}]\n"
        f"  dwell: [{DWELL:g}]\n"
        f"initial_state: {{on_reference: true}}\n"
        f"controller: t2\n"
        f"controller_model: {{mass_scale: 0.7}}\n"
        f"duration: {DURATION:g}\n"
        f"metrics: {{transient: {transient:g}}}\n"
        f"logging: {{model_residual: true}}\n"
    )


def _wrap(text: str, width: int, indent: str) -> list[str]:
    lines, line = [], ""
    for word in text.split(" "):
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = indent + word
        else:
            line = f"{line} {word}" if line else indent + word
    return lines + [line]


CHAIN = "!SerialChainConfig {num_links: 4, rotor_inertia: [0.5]}"
"""The second arm: a generated 4-link chain (5 kg, 0.4 m links, axes z / -y alternating) with
0.5 kg·m² rotors."""


def scenarios() -> dict[str, str]:
    """File name → YAML of every memory scenario."""
    return {
        "revisit_mass_under_30.yaml": scenario_yaml(
            "revisit_mass_under_30",
            "Minimum-jerk moves revisiting 5 fixed waypoints for 150 s, controller masses -30 %.",
            "!PaperArmConfig {}", draw_task(3),
            "on the paper arm, controller masses -30 %"),
        "revisit_chain4_mass_under_30.yaml": scenario_yaml(
            "revisit_chain4_mass_under_30",
            "A 4-link chain with rotors revisiting 5 fixed waypoints for 150 s, masses "
            "-30 %.",
            CHAIN, draw_task(4),
            "on a generated 4-link chain\n# (5 kg, 0.4 m links, axes z / -y alternating, "
            "rotors 0.5 kg·m²), controller masses -30 %"),
        "revisit15_mass_under_30.yaml": scenario_yaml(
            "revisit15_mass_under_30",
            "Minimum-jerk moves revisiting 15 fixed waypoints for 150 s, controller masses "
            "-30 %.",
            "!PaperArmConfig {}", draw_task(3, num_points=MANY_POINTS, separation=0.5),
            "on the paper arm, controller masses -30 %:\n# more regions than rules the "
            "5-point task grows, to see max_rules bind", separation=0.5),
    }


def write(directory: Path = OUT_DIR) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in scenarios().items():
        (directory / name).write_text(text)
        paths.append(directory / name)
    return paths


MU = "learning_fraction: 0.5, weight_rate: regressor_normalized"
"""The compensator's rate in the arm's units (docs/fuzzy.md, "Gains in the arm's units")."""
VARIANTS = {
    "mu5": MU,
    "mu5_one_rule": f"{MU}, max_rules: 1",
    "mu5_r3": f"{MU}, max_rules: 3",
    "mu5_r10": f"{MU}, max_rules: 10",
    "mu5_r20": f"{MU}, max_rules: 20",
    "mu5_r80": f"{MU}, max_rules: 80",
}
"""Beside smc, t2 (the default: raw η_ω 10, max_rules 40) and t2_one_rule; mu5 is max_rules 40."""
CONTROLLERS = ["smc", "t2", "t2_one_rule", *VARIANTS]


def suite_command(out: Path, workers: int, scenarios: str = "diagrams/memory/*.yaml",
                  controllers: list[str] | None = None) -> list[str]:
    """The ``sot2-drake suite`` line: ``controllers`` (default :data:`CONTROLLERS`) on the
    files of ``scenarios``, one seed (nothing in them is random), each variant given."""
    controllers = controllers or CONTROLLERS
    command = ["sot2-drake", "suite", "--scenarios", scenarios, "--controllers",
               ",".join(controllers), "--seeds", "1", "--workers", str(workers),
               "--out", str(out)]
    for label, keys in VARIANTS.items():
        if label in controllers:
            command += ["--variant", f"{label}=t2:{{fuzzy: {{{keys}}}}}"]
    return command


ONE_RULE = {"t2": "t2_one_rule", **{label: "mu5_one_rule" for label in VARIANTS}}
"""Each structured net's own one-rule version (the ratio the task is about)."""


def ratios(out: Path) -> list[str]:
    """From the suite's ``results.json``: per scenario and joint, each controller's RMSE over
    the last third (rad), its ratio to smc and, for a structured net, to its own one-rule net
    (``×1 rule``: < 1 means the structure pays) — suite.md's ×smc has two decimals only."""
    import json

    runs = json.loads((out / "results.json").read_text())["runs"]
    rmse = {(r["scenario"], r["controller"]): r["rmse_after_transient"] for r in runs
            if r["status"] == "ok"}
    lines = []
    for scenario in sorted({s for s, _ in rmse}):
        present = [c for c in CONTROLLERS if (scenario, c) in rmse]
        lines += ["", f"{scenario}: RMSE over t >= {runs[0]['transient']:g} s (rad), "
                  "×smc, ×1 rule", "",
                  "| joint | " + " | ".join(present) + " |", "|---|" + "---|" * len(present)]
        for joint in range(len(rmse[(scenario, present[0])])):
            cells = []
            for controller in present:
                value = rmse[(scenario, controller)][joint]
                text = f"{value:.3g}"
                if controller != "smc" and (scenario, "smc") in rmse:
                    text += f" ×{value / rmse[(scenario, 'smc')][joint]:.2g}"
                one = ONE_RULE.get(controller)
                if one and one != controller and (scenario, one) in rmse:
                    text += f" **{value / rmse[(scenario, one)][joint]:.3f}**"
                cells.append(text)
            lines.append(f"| {joint + 1} | " + " | ".join(cells) + " |")
    return lines + [""]


def rules(out: Path) -> list[str]:
    """Per scenario and fuzzy controller, from the suite's logs of seed 0 (thinned: one sample
    per 8 ms on a 150 s run): the rule count at the end of each third and the most held in it,
    and per third the mean over joints of the RMSE of the logged position error."""
    lines = ["| scenario | controller | rules at 50 / 100 / 150 s (max in each third) | "
             "RMSE per third, mean over joints (rad) |", "|---|---|---|---|"]
    named = [(_names(path.name), path) for path in (out / "logs").glob("*_seed0_logs.npz")]
    order = {c: i for i, c in enumerate(CONTROLLERS)}
    for (scenario, controller), path in sorted(named, key=lambda item: (
            item[0][0], order.get(item[0][1], len(order)))):
        logs = np.load(path)
        if "num_rules/data" not in logs:
            continue
        times, count = logs["num_rules/times"], logs["num_rules/data"][0]
        joints = logs["compensation/data"].shape[0]  # tracking_error is [e; ė]: e only
        e_times, error = logs["tracking_error/times"], logs["tracking_error/data"][:joints]
        edges = np.linspace(0.0, times[-1], 4)
        at, most, rmse = [], [], []
        for low, high in zip(edges[:-1], edges[1:], strict=True):
            inside = (times >= low) & (times <= high)
            at.append(int(count[inside][-1]))
            most.append(int(count[inside].max()))
            window = (e_times >= low) & (e_times < high) if high < edges[-1] else e_times >= low
            rmse.append(float(np.mean(np.sqrt(np.mean(error[:, window] ** 2, axis=1)))))
        lines.append(f"| {scenario} | {controller} | "
                     + " / ".join(f"{a} ({m})" for a, m in zip(at, most, strict=True))
                     + " | " + " / ".join(f"{v:.3g}" for v in rmse) + " |")
    return lines


def _names(filename: str) -> tuple[str, str]:
    stem = filename.removesuffix("_seed0_logs.npz")
    for controller in sorted(CONTROLLERS, key=len, reverse=True):
        if stem.endswith("_" + controller):
            return stem[: -len(controller) - 1], controller
    return stem, "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("write", help="(re)write diagrams/memory/*.yaml")
    run = sub.add_parser("run", help="the comparison (sot2-drake suite), then the rule counts")
    run.add_argument("--out", type=Path, default=Path("out/memory"))
    run.add_argument("--workers", type=int, default=2)
    run.add_argument("--scenarios", default="diagrams/memory/*.yaml")
    run.add_argument("--controllers", default=",".join(CONTROLLERS),
                     help="any of " + ",".join(CONTROLLERS))
    counts = sub.add_parser("rules", help="the ratios and rule counts of a finished run")
    counts.add_argument("out", type=Path)
    args = parser.parse_args()
    if args.command == "write":
        for path in write():
            print(path.relative_to(ROOT))
        return
    if args.command == "run":
        command = suite_command(args.out, args.workers, args.scenarios,
                                args.controllers.split(","))
        print(" ".join(f"'{c}'" if " " in c or "*" in c else c for c in command), flush=True)
        subprocess.run([sys.executable, "-m", "sot2_drake.cli", *command[1:]], check=True,
                       cwd=ROOT)
        print((ROOT / args.out / "suite.md").read_text() if not args.out.is_absolute()
              else (args.out / "suite.md").read_text())
        out = args.out if args.out.is_absolute() else ROOT / args.out
    else:
        out = args.out
    print("\n".join(ratios(out) + rules(out)))


if __name__ == "__main__":
    main()
