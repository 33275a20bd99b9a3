"""``sweep.md`` and the figures of a sweep: configurations sorted by the study's objective.

A configuration is (scenario, controller, parameter point); its objective is the mean over its
finished seeds of the study's metric averaged over joints (lower is better). Diverged and
failed runs are counted, never averaged. For a 2-D grid, a heatmap per scenario and controller
(``NAME_CONTROLLER_heatmap.png``) marks the cells where a run diverged or failed: a stability map.
A random search gets per scenario ``NAME_marginals.png``: the objective of every configuration
against each sampled parameter, one panel per parameter, one colour per controller, the
configurations with a diverged or failed run drawn × at the top of their panel.
"""

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sot2_drake.experiments.study import Study
from sot2_drake.experiments.sweep_store import mean_objective


def configurations(tasks: Sequence[Any],
                   records: Mapping[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (scenario, controller, parameter point), with its records (``records``:
    by task key, e.g. :func:`~sot2_drake.experiments.sweep.task_results`)."""
    rows: dict[tuple, dict[str, Any]] = {}
    for task in tasks:
        ident = (task.scenario_path, task.label, task.params)
        row = rows.setdefault(ident, {"scenario": Path(task.scenario_path).stem,
                                      "controller": task.label, "params": dict(task.params),
                                      "records": [], "seeds": 0})
        row["seeds"] += 1
        if task.key in records:
            row["records"].append(records[task.key])
    for row in rows.values():
        records = row["records"]
        row["objective"] = mean_objective(records)
        row["ok"] = sum(r["status"] == "ok" for r in records)
        row["diverged"] = sum(r["status"] == "diverged" for r in records)
        row["failed"] = sum(r["status"] == "failed" for r in records)
    return list(rows.values())


def _value(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def format_report(study: Study, rows: Sequence[dict[str, Any]], stale: int = 0) -> str:
    """The markdown of ``sweep.md``: per scenario, configurations by objective, best first;
    ``stale``: how many of the records other code stored (kept with ``--keep-stale``)."""
    keys = list(study.grid) + sorted(study.random.parameters)
    lines = [f"# Sweep {study.name or Path(study.source).stem}: {study.objective} "
             "(mean over joints and finished seeds, rad; lower is better)", ""]
    if study.description:
        lines += [study.description, ""]
    runs = sum(len(r["records"]) for r in rows)
    total = sum(r["seeds"] for r in rows)
    lines += [f"{runs}/{total} runs stored; produced by `sot2-drake sweep {study.source}`.", ""]
    if stale:
        lines += [f"**{stale} of them kept stale**: stored by other code (an edited source, "
                  "another Drake or NumPy) and not run again (`--keep-stale`); a `--resume` "
                  "without it runs them with this code.", ""]
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        mine = sorted((r for r in rows if r["scenario"] == scenario),
                      key=lambda r: (not math.isfinite(r["objective"]), r["objective"]))
        best = mine[0]
        lines += [f"## {scenario}", ""]
        if math.isfinite(best["objective"]):
            point = ", ".join(f"{k} = {_value(v)}" for k, v in best["params"].items())
            lines += [f"Best: {best['controller']}" + (f" with {point}" if point else "")
                      + f": {best['objective']:.6g}", ""]
        header = ["controller", *keys, study.objective, "ok", "diverged", "failed"]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for row in mine:
            objective = f"{row['objective']:.6g}" if math.isfinite(row["objective"]) else "—"
            cells = [row["controller"], *(_value(row["params"].get(k, "")) for k in keys),
                     objective, str(row["ok"]), str(row["diverged"]), str(row["failed"])]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_heatmaps(study: Study, rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
    """For a 2-D grid (and no random search): the objective over the grid per scenario and
    controller, diverged or failed cells marked ×."""
    if len(study.grid) != 2 or study.random.parameters:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    (xkey, xs), (ykey, ys) = study.grid.items()
    written = []
    for scenario, controller in dict.fromkeys((r["scenario"], r["controller"]) for r in rows):
        cells = {(r["params"][xkey], r["params"][ykey]): r for r in rows
                 if r["scenario"] == scenario and r["controller"] == controller}
        xv = list(dict.fromkeys(k[0] for k in cells))
        yv = list(dict.fromkeys(k[1] for k in cells))
        grid = np.full((len(yv), len(xv)), np.nan)
        figure, axes = plt.subplots(figsize=(1.2 * len(xv) + 3, 0.8 * len(yv) + 2))
        for (x, y), row in cells.items():
            grid[yv.index(y), xv.index(x)] = row["objective"]
        image = axes.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
        for (x, y), row in cells.items():
            i, j = yv.index(y), xv.index(x)
            if row["diverged"] or row["failed"]:
                axes.text(j, i, "×", ha="center", va="center", color="red", fontsize=16)
            elif math.isfinite(row["objective"]):
                axes.text(j, i, f"{row['objective']:.3g}", ha="center", va="center",
                          color="white", fontsize=8)
        axes.set_xticks(range(len(xv)), [_value(v) for v in xv])
        axes.set_yticks(range(len(yv)), [_value(v) for v in yv])
        axes.set_xlabel(xkey)
        axes.set_ylabel(ykey)
        axes.set_title(f"{scenario}, {controller}: {study.objective} (× diverged/failed)")
        figure.colorbar(image, ax=axes)
        figure.tight_layout()
        path = out / f"{scenario}_{controller}_heatmap.png"
        figure.savefig(path, dpi=100)
        plt.close(figure)
        written.append(path)
    return written


def write_marginals(study: Study, rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
    """For a random search: per scenario, the objective against each sampled parameter (see
    the module docstring); a log axis for ``log_uniform`` draws and for the objective."""
    names = sorted(study.random.parameters)
    if not names:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    colours = {c: f"C{i % 10}" for i, c in enumerate(controllers)}
    written = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == scenario]
        finite = [r["objective"] for r in mine if math.isfinite(r["objective"])]
        top = max(finite) * 1.5 if finite else 1.0
        figure, panels = plt.subplots(1, len(names), figsize=(4.0 * len(names) + 1, 3.6),
                                      squeeze=False, sharey=True)
        for panel, name in zip(panels[0], names, strict=True):
            distribution = study.random.parameters[name]
            labels = [_value(v) for v in distribution.choice]
            for controller in controllers:
                for bad in (False, True):
                    chosen = [r for r in mine if r["controller"] == controller
                              and bool(r["diverged"] or r["failed"]
                                       or not math.isfinite(r["objective"])) == bad]
                    if not chosen:
                        continue
                    xs = [labels.index(_value(r["params"][name])) if labels
                          else r["params"][name] for r in chosen]
                    ys = [top if bad else r["objective"] for r in chosen]
                    panel.scatter(xs, ys, color=colours[controller], marker="x" if bad else "o",
                                  s=36 if bad else 18,
                                  label=None if bad else controller)
            if labels:
                panel.set_xticks(range(len(labels)), labels, rotation=20)
            elif distribution.log_uniform:
                panel.set_xscale("log")
            panel.set_yscale("log")
            panel.set_xlabel(name)
            panel.grid(True, alpha=0.3)
        panels[0][0].set_ylabel(f"{study.objective} (× diverged/failed)")
        panels[0][0].legend(fontsize=8)
        figure.suptitle(f"{scenario}: random search, {study.random.samples} samples")
        figure.tight_layout()
        path = out / f"{scenario}_marginals.png"
        figure.savefig(path, dpi=100)
        plt.close(figure)
        written.append(path)
    return written


def write_report(study: Study, tasks: Sequence[Any], records: Mapping[str, dict[str, Any]],
                 out: Path, stale: int = 0) -> Path:
    """Writes ``sweep.md`` (and the heatmaps of a 2-D grid, the marginal plots of a random
    search) from the tasks' ``records`` (by task key; ``stale`` of them kept from other code);
    returns the markdown's path."""
    out.mkdir(parents=True, exist_ok=True)
    rows = configurations(tasks, records)
    path = out / "sweep.md"
    path.write_text(format_report(study, rows, stale))
    write_heatmaps(study, rows, out)
    write_marginals(study, rows, out)
    return path
