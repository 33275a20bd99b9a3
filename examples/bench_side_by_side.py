"""Side by side: the compensator's Drake-dispatched update (paper preset and defaults, K=1,
paper arm) on two source trees, in alternating subprocesses (what a change costs per update,
measured in one run on a shared machine; `sot2-drake bench` times one tree).

    git worktree add --detach ../old REV
    python examples/bench_side_by_side.py ../old . [rounds] [samples]

Each child builds the bench's cases (experiments.bench: compensator_case for the paper preset of
scenario 5.2, evolving_case for the defaults; the same public calls in both trees), times
``samples`` Drake periodic updates of each (interleaved, per-call perf_counter_ns) and prints
the medians; the parent alternates old/new children ``rounds`` times and reports the median of
the rounds' medians and new/old.
"""

import json
import os
import subprocess
import sys

PY = sys.executable


def child(samples: int) -> None:
    from sot2_drake.experiments.bench.common import bench_model, interleaved, scenario_path
    from sot2_drake.experiments.bench.evolving import evolving_case
    from sot2_drake.experiments.bench.updates import compensator_case
    from sot2_drake.scenario.schema import load_scenario

    tree = os.environ["PYTHONPATH"]
    scenario = load_scenario(scenario_path(os.path.join(tree, "diagrams")))
    capacity = max(1, scenario.fuzzy.resolved()["max_rules"])
    paper = compensator_case(scenario, 3, True, 1, capacity, seed=101)
    default = evolving_case(scenario, bench_model("paper_3dof").arm_model(), 1, seed=201)
    cases = {"paper_k1": paper.simulator_update, "default_k1": default["simulator"]}
    times = interleaved(cases, samples, 500, seed=1, warmup=200)
    paper.check_structure()
    import numpy as np
    print(json.dumps({k: float(np.median(v)) for k, v in times.items()}))


def main() -> None:
    old, new = (os.path.abspath(path) for path in sys.argv[1:3])
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 6
    samples = int(sys.argv[4]) if len(sys.argv) > 4 else 20000
    results = {"old": [], "new": []}
    for r in range(rounds):
        order = ("old", "new") if r % 2 == 0 else ("new", "old")
        for label in order:
            tree = old if label == "old" else new
            env = dict(os.environ, PYTHONPATH=tree)
            out = subprocess.run([PY, __file__, "--child", str(samples)], env=env,
                                 capture_output=True, text=True, check=True, cwd=tree)
            line = out.stdout.strip().splitlines()[-1]
            results[label].append(json.loads(line))
            print(r, label, line, flush=True)
    import statistics
    for case in results["old"][0]:
        o = statistics.median(x[case] for x in results["old"])
        n = statistics.median(x[case] for x in results["new"])
        print(f"{case}: old {o:.2f} µs, new {n:.2f} µs, new/old {n / o:.3f}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(int(sys.argv[2]))
    else:
        main()
