"""The per-kind table of several family runs pooled: what docs/fuzzy.md shows for the defaults.

``sot2-drake suite --family FILE`` writes one family's table (suite.md, "ratio to smc per member
kind"); this prints the same table for the members of several such runs together (e.g. three
family seeds), from their ``results.json``, with the same code (``experiments.suite``), and per
controller the geometric mean of its ratio to the reference over every (member, joint) pair,
the pairs where it is worse and its diverged runs:

    for s in 1 2 3; do printf 'family: {arms: 8, seed: %s}\\n' $s > fam$s.yaml
      sot2-drake suite --family fam$s.yaml --seeds 1 --out out/fam$s \\
        --controllers smc,t1,t2,t2_one_rule,smc_i,adaptive,idc; done
    python examples/family_table.py out/fam1/results.json out/fam2/results.json \\
        out/fam3/results.json
"""

import argparse
import json
import math
from pathlib import Path

from sot2_drake.experiments.runner import RunRecord
from sot2_drake.experiments.suite import (
    format_family,
    geometric_mean,
    left_out_members,
    pair_ratios,
    ratios_to_reference,
)


def pooled(paths: list[Path]) -> tuple[list[RunRecord], list[str], dict]:
    """The runs, the controllers (in the first file's order) and the merged family header."""
    records, controllers, members, seeds, arms = [], [], {}, [], 0
    config: dict = {}
    for path in paths:
        saved = json.loads(path.read_text())
        family = saved.get("family")
        if not family:
            raise SystemExit(f"{path}: not a family run (no 'family' in its results.json)")
        members.update(family["members"])
        config = dict(family["config"])
        seeds.append(config["seed"])
        arms += config["arms"]
        records += [RunRecord(r["scenario"], r["controller"], r["seed"], r) for r in saved["runs"]]
        controllers += [c for c in saved["controllers"] if c not in controllers]
    config.update(arms=arms, seed=", ".join(str(s) for s in seeds))
    return records, controllers, {"file": ", ".join(str(p) for p in paths), "config": config,
                                  "members": members}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="+", type=Path, help="results.json of family runs")
    args = parser.parse_args(argv)
    records, controllers, family = pooled(args.results)
    ratios = ratios_to_reference(records, controllers, controllers[0])
    print("\n".join(format_family(records, controllers, ratios, family)).strip())
    kept = [m for m in family["members"]
            if m not in left_out_members(records, controllers[0], list(family["members"]))]
    print(f"\n| controller | geometric mean of ratio to {controllers[0]} | pairs worse | "
          "diverged runs |\n|---|---|---|---|")
    for controller in controllers[1:]:
        values = [v for v in pair_ratios(ratios[controller], kept) if math.isfinite(v)]
        diverged = sum(1 for r in records if r.controller == controller and r.diverged)
        print(f"| {controller} | {geometric_mean(values):.4g} | "
              f"{sum(v > 1 for v in values)} of {len(values)} | {diverged} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
