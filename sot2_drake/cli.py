"""The ``sot2-drake`` command.

Exit codes: 0 success, 1 a simulation that failed (diverged), 2 bad input (a missing file, an
unknown key, a value out of range); errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from sot2_drake.core.checks import ReportError, ScenarioError
from sot2_drake.scenario.learned_memory import (
    LearnedMemory,
    learning_systems,
    load_memory,
    warm_start,
)
from sot2_drake.scenario.overrides import ScenarioOverrides
from sot2_drake.scenario.schema import load_scenario, with_overrides
from sot2_drake.scenario.wiring import (
    BuiltDiagram,
    RunResult,
    SimulationError,
    build_diagram,
    simulate,
)
from sot2_drake.systems.arm import ArmError
from sot2_drake.views.graphviz import write_graph

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(Exception):
    """A bad command-line argument."""


def _nonnegative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not (value > 0.0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


def _add_engine_arguments(parser: argparse.ArgumentParser, *aliases: str) -> None:
    """--scheduler, --workers (and ``aliases``), --dashboard, --timeout: where the runs run
    (sot2_drake.experiments.engine), the same for paper, suite and sweep."""
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="a running Dask scheduler, e.g. tcp://host:8786 (default: a "
                             "LocalCluster on this machine)")
    parser.add_argument("--workers", *aliases, dest="workers", type=_positive_int, default=None,
                        metavar="N", help="LocalCluster worker processes (default: one per "
                                          "core; 1: in this process, no cluster)")
    parser.add_argument("--dashboard", action="store_true",
                        help="start the LocalCluster's dashboard (its address is printed)")
    parser.add_argument("--timeout", type=_positive_float, default=10.0,
                        help="seconds to wait for --scheduler (10)")


def _add_grid_arguments(parser: argparse.ArgumentParser, out: str, quick: str) -> None:
    """--seeds, --out, --quick and the engine's: what every scenario × controller × seed grid
    takes (--jobs is the old name of --workers)."""
    parser.add_argument("--seeds", type=_positive_int, default=5, help="seeds per run (5)")
    _add_engine_arguments(parser, "--jobs")
    parser.add_argument("--out", default=out, help=f"output directory ({out})")
    parser.add_argument("--quick", action="store_true", help=quick)


def _add_override_arguments(parser: argparse.ArgumentParser, grid: bool = False) -> None:
    """--scenario-text and --set (sot2_drake.scenario.overrides): the scenario's keys from the
    command line, the same for run, graph, cosim, paper and suite."""
    files = "every scenario file of the grid" if grid else "the scenario file"
    which = "of every scenario of the grid " if grid else ""
    parser.add_argument("--scenario-text", default="", metavar="YAML",
                        help=f"YAML layered over {files}, as Drake's hardware_sim does, e.g. "
                             "'{fuzzy: {preset: paper}}'")
    parser.add_argument("--set", dest="sets", action="append", default=[],
                        metavar="KEY=VALUE",
                        help=f"set a key {which}by its dotted name, the value as YAML, e.g. "
                             "duration=2.5, smc.surface_gain=[5,5,3] (repeatable; after "
                             "--scenario-text)")


def _add_memory_arguments(parser: argparse.ArgumentParser) -> None:
    """--load-memory and --save-memory (sot2_drake.scenario.learned_memory), for run and
    cosim."""
    parser.add_argument("--load-memory", metavar="FILE",
                        help="warm-start the compensator from this learned-memory file (one "
                             "--save-memory wrote, for the same arm, joint count, control "
                             "period and compensator configuration)")
    parser.add_argument("--save-memory", metavar="FILE",
                        help="write the compensator's learned memory at the end of the run to "
                             "this file (.npz)")


def _overrides(args: argparse.Namespace) -> ScenarioOverrides:
    return ScenarioOverrides(getattr(args, "scenario_text", "") or "",
                             tuple(getattr(args, "sets", None) or ()))


def _engine_options(args: argparse.Namespace) -> dict[str, object]:
    return {"jobs": args.workers, "scheduler": args.scheduler, "dashboard": args.dashboard,
            "timeout": args.timeout}


def format_rmse_table(result: RunResult) -> str:
    """The per-joint RMSE table printed by ``sot2-drake run``."""
    m = result.metrics
    lines = [
        f"{'joint':>5}  {'RMSE (rad)':>12}  {f'RMSE t>={m.transient:g}s':>14}  {'max |e|':>12}",
    ]
    for j in range(m.rmse.size):
        lines.append(
            f"{j + 1:>5}  {m.rmse[j]:>12.6f}  {m.rmse_after_transient[j]:>14.6f}  "
            f"{m.max_abs_error[j]:>12.6f}"
        )
    return "\n".join(lines)


def _load(args: argparse.Namespace):
    scenario = _overrides(args).apply(load_scenario(args.scenario))
    return with_overrides(
        scenario,
        controller=getattr(args, "controller", None),
        seed=getattr(args, "seed", None),
        duration=getattr(args, "duration", None),
    )


def _memory_options(args: argparse.Namespace, built: BuiltDiagram) -> LearnedMemory | None:
    """--load-memory read (the file's own errors, before the run) and --save-memory checked
    (the controller must learn something); returns the memory to load, if any."""
    if args.save_memory and not learning_systems(built.diagram):
        raise UsageError(f"--save-memory: controller {built.scenario.controller} has no "
                         "learned memory to save (t1 and t2 have)")
    return load_memory(args.load_memory) if args.load_memory else None


def command_run(args: argparse.Namespace) -> int:
    scenario = _load(args)
    wanted = scenario.logging.signals
    # --html replays the state log, whatever logging.signals keeps
    built = build_diagram(scenario, [*wanted, "state"] if wanted and args.html else None)
    memory = _memory_options(args, built)
    result = simulate(scenario, built, initial_memory=memory)
    summary = result.summary()
    if result.diverged and args.save_memory:
        print(f"sot2-drake: {args.save_memory} not written: the run diverged", file=sys.stderr)
    if result.diverged:
        if args.json:  # the record says diverged, with null metrics: not a number
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
        print(
            f"sot2-drake: {scenario.source or summary['scenario']}: diverged at t = "
            f"{result.diverged_at:.3f} s ({result.message}); no RMSE reported",
            file=sys.stderr,
        )
        return EXIT_FAILED
    compiling = (f"; not counting {result.compile_time_s:.1f} s compiling kernels (once)"
                 if result.compile_time_s > 0.0 else "")
    print(
        f"{summary['scenario']}: controller {scenario.controller}, seed {scenario.seed}, "
        f"{scenario.duration:g} s simulated in {result.wall_time_s:.2f} s "
        f"({result.realtime_factor:.1f}x real time{compiling})"
    )
    print(format_rmse_table(result))
    saturated = result.saturated_fraction
    if saturated is not None and np.any(saturated > 0.0):
        print("time at the effort limit (fraction, per joint): "
              + " ".join(f"{value:.3f}" for value in saturated))
    if result.rate_limited_periods:
        periods = round(scenario.duration / scenario.control_period)
        print(f"the command's torque rate was limited in {result.rate_limited_periods} of "
              f"{periods} periods (driver.torque_rate_limit)")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        stem = f"{summary['scenario']}_{scenario.controller}_seed{scenario.seed}"
        arrays = {}
        for name, (times, data) in result.logs.items():
            arrays[f"{name}/times"] = times
            arrays[f"{name}/data"] = data
        np.savez_compressed(out / f"{stem}_logs.npz", **arrays)
        from sot2_drake.views.plots import plot_tracking_errors

        times, error = result.logs["tracking_error"]
        n = result.metrics.rmse.size
        plot_tracking_errors(
            [(scenario.controller, times, error[:n])],
            out / f"{stem}_error.png",
            title=f"{summary['scenario']}: tracking error",
            transient=scenario.metrics.transient,
        )
        print(f"wrote {out / (stem + '_logs.npz')} and {out / (stem + '_error.png')}")
        if result.streamed:
            print(f"note: the logs keep one sample every {result.log_period:g} s (logging.mode "
                  f"{scenario.logging.mode}: the metrics were kept as running sums over every "
                  "sample; --set logging.mode=full keeps every sample)")
    if args.save_memory:
        path = result.memory.save(args.save_memory)
        print(f"wrote {path} (the learned memory of {', '.join(result.memory.memories)} at "
              f"t = {scenario.duration:g} s)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    if args.html:
        from sot2_drake.views.replay import write_state_replay

        recipe = scenario.arm.recipe(scenario.base_directory)
        print(f"wrote {write_state_replay(args.html, recipe, *result.logs['state'])}")
    return EXIT_OK


def export_graph(
    scenario_path: str | Path, out: str | Path, controller: str | None = None,
    overrides: ScenarioOverrides | None = None,
) -> list[Path]:
    """Writes the scenario's diagram as ``NAME.dot`` (and ``NAME.svg`` when ``dot`` exists),
    with ``overrides`` layered on the file first."""
    scenario = load_scenario(scenario_path)
    if overrides:
        scenario = overrides.apply(scenario)
    scenario = with_overrides(scenario, controller=controller)
    return write_graph(build_diagram(scenario).diagram, out, Path(scenario_path).stem)


def command_graph(args: argparse.Namespace) -> int:
    written = export_graph(args.scenario, args.out, args.controller, _overrides(args))
    for path in written:
        print(f"wrote {path}")
    if len(written) == 1:
        print(
            "note: no SVG, the Graphviz 'dot' program is not installed "
            "(Debian/Ubuntu: apt-get install graphviz)"
        )
    return EXIT_OK


def command_paper(args: argparse.Namespace) -> int:
    from sot2_drake.experiments.paper import run_paper

    records, table = run_paper(
        Path(args.diagrams), Path(args.out), seeds=args.seeds, quick=args.quick,
        overrides=_overrides(args), **_engine_options(args),
    )
    print(table)
    print(f"wrote {Path(args.out) / 'table2.md'}, results.json and fig7-fig11.png "
          f"({len(records)} runs)")
    return EXIT_OK


def command_suite(args: argparse.Namespace) -> int:
    from sot2_drake.experiments.suite import DEFAULT_GLOB, run_suite

    controllers = None
    if args.controllers is not None:
        controllers = [name.strip() for name in args.controllers.split(",") if name.strip()]
    pattern = args.scenarios or (None if args.family else DEFAULT_GLOB)
    records, table = run_suite(
        Path(args.out), pattern, controllers, seeds=args.seeds,
        quick=args.quick, variants=args.variant, overrides=_overrides(args),
        family=args.family, **_engine_options(args),
    )
    print(table)
    diverged = sum(record.diverged for record in records)
    print(f"wrote {Path(args.out) / 'suite.md'}, results.json and figures ({len(records)} runs, "
          f"{diverged} diverged)")
    return EXIT_OK


def command_family(args: argparse.Namespace) -> int:
    from sot2_drake.scenario.family import load_family, write_members

    family = load_family(args.family)
    members = family.members()
    for scenario in members:
        print(f"{scenario.name}: {scenario.description}")
    if args.write:
        note = (f"A member of the family {args.family}; written by sot2-drake family "
                f"{args.family} --write {args.write}")
        written = write_members(members, args.write, note)
        print(f"wrote {len(written)} scenario files into {args.write} (sot2-drake run "
              f"{written[0]})")
    else:
        print(f"{len(members)} members; --write DIR writes them as scenario files")
    return EXIT_OK


def command_sweep(args: argparse.Namespace) -> int:
    from sot2_drake.experiments.sweep import run_sweep

    outcome = run_sweep(
        args.study, args.out, scheduler=args.scheduler, workers=args.workers,
        resume=args.resume, dashboard=args.dashboard, timeout=args.timeout,
        keep_stale=args.keep_stale, retry_failed=args.retry_failed,
    )
    records = list(outcome.records.values())
    counts = {s: sum(r["status"] == s for r in records) for s in ("ok", "diverged", "failed")}
    print(outcome.written[-1].read_text())
    notes = [f"{outcome.executed} run now", f"{outcome.skipped} already stored"]
    if outcome.stale:
        notes[-1] += f" ({outcome.stale} of them kept stale: stored by other code)"
    if outcome.retried:
        notes.append(f"{outcome.retried} failed run again")
    print(f"{len(records)} runs ({', '.join(notes)}): "
          f"{counts['ok']} ok, {counts['diverged']} diverged, {counts['failed']} failed; wrote "
          + ", ".join(str(p) for p in outcome.written))
    return EXIT_OK


def command_bench(args: argparse.Namespace) -> int:
    from sot2_drake.experiments.bench.report import format_table, write_outputs
    from sot2_drake.experiments.bench.run import run_bench

    results = run_bench(
        quick=args.quick,
        diagrams=Path(args.diagrams),
        log=lambda message: print(message, file=sys.stderr, flush=True),
    )
    print(format_table(results))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.out:
        written = write_outputs(results, Path(args.out))
        print("wrote " + " and ".join(str(path) for path in written))
    return EXIT_OK


def command_cosim(args: argparse.Namespace) -> int:
    from sot2_drake.deploy.cosim import CosimOptions, format_summary, run_cosim
    from sot2_drake.deploy.messages import check_lcm_url

    scenario = _load(args)
    built = build_diagram(scenario)  # compiles (or loads) the kernels before the processes
    memory = _memory_options(args, built)
    if memory is not None:  # refused here, before the processes start, when made otherwise
        warm_start(scenario, built.diagram, built.plant, built.diagram.CreateDefaultContext(),
                   memory)
    options = CosimOptions(
        lcm_url=check_lcm_url(args.lcm), command_timeout=args.command_timeout,
        meshcat=args.meshcat, rt_priority=args.rt_priority, pin_cpus=args.pin_cpus,
        overrides=_overrides(args), load_memory=args.load_memory,
        save_memory=args.save_memory, arm_side=args.arm_side,
    )
    result = run_cosim(scenario, options)
    print(format_summary(result.summary))
    if args.save_memory:
        print(f"wrote {args.save_memory} (the controller's learned memory at the end)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result.summary, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.html:
        from sot2_drake.views.replay import write_state_replay

        print(f"wrote {write_state_replay(args.html, result.recipe, *result.logs['state'])}")
    return EXIT_OK


def command_warm_up(args: argparse.Namespace) -> int:
    from sot2_drake.scenario.warmup import warm_up_kernels

    print("compiling (or loading from numba's cache) every kernel a run may use:", flush=True)
    report = warm_up_kernels(
        starting=lambda label: print(f"  {label} …", end="", flush=True),
        done=lambda label, status, seconds: print(f" {status} in {seconds:.2f} s", flush=True),
    )
    if not report.items:
        print("numba is not installed: every kernel runs as Python (pip install numba)")
    elif report.compiled:
        print(f"ready in {report.seconds:.1f} s ({report.compiled} kernel functions compiled; "
              "numba cached them, so runs load them from now on)")
    else:
        print(f"ready in {report.seconds:.1f} s (every kernel loaded from numba's cache)")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sot2-drake",
        description="SOT2-FNNEC (Sun, Zhao & Liu, Entropy 2023) on Drake: run the experiments.",
    )
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="simulate one scenario and print per-joint RMSE")
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument("--controller", help="controller name (overrides the scenario's)")
    run.add_argument("--seed", type=_nonnegative_int, help="random seed (overrides)")
    run.add_argument("--duration", type=_positive_float, help="simulated seconds (overrides)")
    _add_override_arguments(run)
    run.add_argument("--out", help="directory for the logs (.npz) and the error plot (.png)")
    run.add_argument("--json", help="write a JSON summary of the run to this file")
    run.add_argument("--html", help="write a self-contained 3-D replay (Meshcat) to this file")
    _add_memory_arguments(run)
    run.set_defaults(handler=command_run)

    graph = commands.add_parser("graph", help="export the scenario's diagram as Graphviz")
    graph.add_argument("scenario", help="scenario YAML file")
    graph.add_argument("--out", required=True, help="output directory")
    graph.add_argument("--controller", help="controller name (overrides the scenario's)")
    _add_override_arguments(graph)
    graph.set_defaults(handler=command_graph)

    paper = commands.add_parser(
        "paper", help="the paper's Section 5: every scenario x controller x seed, table, figures"
    )
    _add_grid_arguments(paper, "out/paper", "one seed, 4 s runs: a smoke test")
    paper.add_argument("--diagrams", default="diagrams",
                       help="folder with the paper_5_*.yaml scenarios (diagrams)")
    _add_override_arguments(paper, grid=True)
    paper.set_defaults(handler=command_paper)

    suite = commands.add_parser(
        "suite", help="beyond the paper: the robustness suite, every scenario x controller x seed"
    )
    _add_grid_arguments(suite, "out/suite", "one seed, 3 s runs: a smoke test of the pipeline")
    suite.add_argument("--controllers", default=None,
                       help="comma-separated controllers or variants (default: smc,smc_i,t1,"
                            "t2,t2_one_rule,t2_integral,t2_paper,idc,pid,adaptive); the first "
                            "is the reference of the ratios")
    suite.add_argument("--variant", action="append", default=[], metavar="LABEL=CTRL:YAML",
                       help="an extra column: CTRL with YAML layered on every scenario, e.g. "
                            "'fast=t2:{fuzzy: {eta_weight: 10.0}}' (repeatable)")
    suite.add_argument("--scenarios", default=None,
                       help="glob of scenario files (default: diagrams/suite/*.yaml, none "
                            "with --family)")
    suite.add_argument("--family", default=None, metavar="FILE",
                       help="a family file (family: {arms: 24, seed: 1}, e.g. "
                            "diagrams/family/family.yaml): its generated members run beside "
                            "--scenarios, written to OUT/members/, with a per-kind summary")
    _add_override_arguments(suite, grid=True)
    suite.set_defaults(handler=command_suite)

    family = commands.add_parser(
        "family", help="list the members a family file generates, or write them as scenarios")
    family.add_argument("family", help="family YAML file (e.g. diagrams/family/family.yaml)")
    family.add_argument("--write", default=None, metavar="DIR",
                        help="write every member as DIR/NAME.yaml (for sot2-drake run)")
    family.set_defaults(handler=command_family)

    sweep = commands.add_parser(
        "sweep", help="a study (scenarios x parameters x controllers x seeds) on Dask"
    )
    sweep.add_argument("study", help="study YAML file (see examples/studies/)")
    _add_engine_arguments(sweep)
    sweep.add_argument("--out", default=None,
                       help="output directory (default: out/sweeps/STUDY_NAME)")
    sweep.add_argument("--resume", action="store_true",
                       help="run only the runs not stored in --out yet by this code (a run "
                            "stored before a source edit runs again)")
    sweep.add_argument("--keep-stale", action="store_true",
                       help="with --resume: keep the records other code stored (an edited "
                            "source, another Drake), reported as stale, instead of running "
                            "them again (implies --resume)")
    sweep.add_argument("--retry-failed", action="store_true",
                       help="with --resume: run the failed records again (implies --resume)")
    sweep.set_defaults(handler=command_sweep)

    warm = commands.add_parser(
        "warm-up", help="compile (or load) every kernel a run may use, once, with their times")
    warm.set_defaults(handler=command_warm_up)

    bench = commands.add_parser(
        "bench", help="timing: controller updates, scenario 5.2 real-time factor, pyit2fls, scaling"
    )
    bench.add_argument("--quick", action="store_true",
                       help="few repetitions, 2 s runs: a smoke test (numbers only indicative)")
    bench.add_argument("--json", help="write every measurement to this JSON file")
    bench.add_argument("--out", help="directory for bench.md (the table) and bench_scaling.png")
    bench.add_argument("--diagrams", default="diagrams",
                       help="folder with paper_5_2_jitter_interference.yaml (diagrams)")
    bench.set_defaults(handler=command_bench)

    from sot2_drake.deploy.messages import DEFAULT_COMMAND_TIMEOUT, DEFAULT_LCM_URL

    cosim = commands.add_parser(
        "cosim", help="co-simulate the arm and the controller as two processes over LCM"
    )
    cosim.add_argument("scenario", help="scenario YAML file")
    cosim.add_argument("--controller", help="controller name (overrides the scenario's)")
    cosim.add_argument("--seed", type=_nonnegative_int, help="random seed (overrides)")
    cosim.add_argument("--duration", type=_positive_float, help="simulated seconds (overrides)")
    _add_override_arguments(cosim)
    cosim.add_argument("--lcm", default=DEFAULT_LCM_URL,
                       help=f"LCM URL ({DEFAULT_LCM_URL}); memq:// runs both in one process")
    cosim.add_argument("--command-timeout", type=_positive_float,
                       default=DEFAULT_COMMAND_TIMEOUT,
                       help="seconds without a valid command before the arm applies zero "
                            f"torque ({DEFAULT_COMMAND_TIMEOUT:g})")
    cosim.add_argument("--json", help="write the summary and the measurements to this file")
    cosim.add_argument("--html", help="write a self-contained 3-D replay (Meshcat) to this file")
    cosim.add_argument("--meshcat", action="store_true",
                       help="show the arm live in Meshcat on localhost (the URL is printed)")
    cosim.add_argument("--rt-priority", type=_nonnegative_int, default=0, metavar="N",
                       help="run both processes under SCHED_FIFO at priority N (1-99; needs "
                            "CAP_SYS_NICE; default 0: normal scheduling)")
    cosim.add_argument("--arm-side", choices=("lockstep", "drake-iiwa"), default="lockstep",
                       help="the arm: ours (lockstep: paced each period) or Drake's simulated "
                            "iiwa driver stack (drake-iiwa: BuildIiwaControl torque_only, "
                            "free-running in real time; a 7-joint arm, driver.messages iiwa, "
                            "control_period 0.005; with --lcm memq:// stepped in lockstep)")
    cosim.add_argument("--pin-cpus", action="store_true",
                       help="run the arm and the controller each on a CPU of its own")
    _add_memory_arguments(cosim)
    cosim.set_defaults(handler=command_cosim)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except (ScenarioError, ArmError, UsageError, ValueError) as error:
        print(f"sot2-drake: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SimulationError as error:
        print(f"sot2-drake: simulation failed: {error}", file=sys.stderr)
        return EXIT_FAILED
    except ReportError as error:
        print(f"sot2-drake: report failed: {error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("sot2-drake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
