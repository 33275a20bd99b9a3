"""How a learning compensator's error evolves: RMSE per time window, and what its basis could fit.

The numbers of docs/fuzzy.md "Where the error floor comes from, and composite learning":

    python examples/learning_windows.py windows diagrams/suite/mass_under_30.yaml 60 \\
        'one_rule=t2:fuzzy: {max_rules: 1}' 't2=t2:' \\
        'composite=t2:fuzzy: {residual_learning: local_rls, initial_covariance: 10.0}'
    python examples/learning_windows.py fit diagrams/suite/mass_under_30.yaml
    python examples/learning_windows.py global diagrams/suite/payload_5kg.yaml \
        'fuzzy: {residual_learning: global_local_rls, residual_regressors: realized,
        residual_filter: 0.01, global_forgetting: 0.98}' --at 8.03,8.05 --window 8.2,8.7

``windows``: each ``LABEL=CONTROLLER:YAML`` (YAML layered on the scenario, as the suite's
``--variant``) run for DURATION s; the position RMSE per joint in the windows [transient, 20),
[20, 40), [40, 60), … up to DURATION (or ``--edges``), and the final rule count. ``fit``: a t2
run of 20 s with the scenario's ``model_residual`` logged, and the least-squares fit of that
residual (after the transient) on the default network's basis — K normalised Gaussians over q
(width 0.5, centres drawn from the visited states) times the TSK regressors [1, q̈_d, q̇_d] — for
K = 1, 9, 27, 81: what a bank of K rules could represent at best. ``global``: a t2 run with the
YAML (``residual_learning: global_local_rls``) recording, each cycle, the sample's r̂ and the
global part's output F_0 ξ̃ (at the times ``--at``), the in-loop r − u in ``--window``, and the
same global RLS (λ_0, p0 and regressors [1, q̈/2, q̇] as the network's) replayed offline on the
logged residual and motion: whether the fit alone could follow where the loop did not.
``long``: one long run of a variant (``long SCENARIO DURATION LABEL=CONTROLLER:YAML``, logging
every 10 ms, only the error and the rule count), the process's resident memory sampled every
0.5 s of wall time while it runs; per minute of simulated time the RMSE per joint, the largest
rule count and the memory at the end of that minute, and the size of the logs themselves (they
grow with the run): whether the bank stays bounded and the memory flat.
"""

from __future__ import annotations

import argparse
import math
import threading
import time

import numpy as np

from sot2_drake import load_scenario
from sot2_drake.scenario.schema import with_overrides, with_text
from sot2_drake.scenario.wiring import simulate

EDGES = (20.0, 40.0, 60.0, 90.0, 120.0, 180.0, 240.0, 300.0, 600.0)


def windows(path: str, duration: float, variants: list[str],
            edges: list[float] | None = None) -> list[str]:
    """One line per variant: RMSE per joint in each window (``edges``, default the
    transient, 20, 40, … s), and the rule count."""
    lines = []
    for variant in variants:
        label, _, rest = variant.partition("=")
        controller, _, text = rest.partition(":")
        scenario = with_overrides(load_scenario(path), controller=controller, duration=duration)
        if text.strip():
            scenario = with_text(scenario, text, label=label)
        result = simulate(scenario)
        t, error = result.logs["tracking_error"]
        n = error.shape[0] // 2
        cuts = edges or ([scenario.metrics.transient] + [e for e in EDGES if e < duration]
                         + [duration])
        cells = []
        for start, end in zip(cuts[:-1], cuts[1:], strict=True):
            inside = (t >= start) & (t < end)
            rmse = np.sqrt((error[:n, inside] ** 2).mean(axis=1))
            cells.append(f"[{start:g}, {end:g}) " + " / ".join(f"{v:.2g}" for v in rmse))
        rules = result.rule_counts()
        lines.append(f"{label}: " + "  ".join(cells)
                     + (f"  rules {rules['final_rules']}" if rules else ""))
    return lines


def fit(path: str, rules: tuple[int, ...] = (1, 9, 27, 81), seed: int = 0) -> list[str]:
    """The residual's RMS and the least-squares fit error of K-rule bases, per joint (N·m)."""
    scenario = with_text(with_overrides(load_scenario(path), controller="t2", duration=20.0),
                         "logging: {model_residual: true}")
    logs = simulate(scenario).logs
    t, state = logs["state"]
    n = state.shape[0] // 2
    q = state[:n].T
    _, desired = logs["desired_state"]
    residual = np.stack([np.interp(t, *_row(logs["model_residual"], j)) for j in range(n)]).T
    acceleration = np.gradient(desired[n:], t, axis=1).T  # q̈_d of the logged reference
    regressors = np.hstack([np.ones((t.size, 1)), acceleration, desired[n:].T])
    after = t >= scenario.metrics.transient
    rng = np.random.default_rng(seed)
    lines = ["residual RMS " + " / ".join(f"{v:.3g}" for v in
                                         np.sqrt((residual[after] ** 2).mean(axis=0)))]
    for k in rules:
        if k == 1:
            phi = np.ones((t.size, 1))
        else:
            centres = q[after][rng.choice(after.sum(), k, replace=False)]
            firing = np.exp(-0.5 * (((q[:, None, :] - centres[None]) / 0.5) ** 2).sum(-1))
            phi = firing / firing.sum(axis=1, keepdims=True)
        basis = (phi[:, :, None] * regressors[:, None, :]).reshape(t.size, -1)
        coefficients, *_ = np.linalg.lstsq(basis[after], residual[after], rcond=None)
        left = np.sqrt(((basis[after] @ coefficients - residual[after]) ** 2).mean(axis=0))
        lines.append(f"{k} rules: fit error " + " / ".join(f"{v:.2g}" for v in left))
    return lines


def global_probe(path: str, text: str, at: list[float], window: list[float]) -> list[str]:
    """What the global part of ``global_local_rls`` holds in the loop vs offline."""
    import sot2_drake.core.fuzzy.period as period
    import sot2_drake.systems.compensator as compensator

    record, original, seen = [], period.evolving_step_packed, {}

    def recording(vector, activity, x, sigma, xi, params, frozen=False, sample=None):
        result = original(vector, activity, x, sigma, xi, params, frozen, sample)
        seen["forgetting"] = params.global_forgetting
        r, p, m = params.base.max_rules, params.n_regressors, params.base.n_outputs
        fit = np.asarray(result.fit).reshape(-1, r + params.global_slots, p * m)[0]
        global_part = fit[r].reshape(p, m).T @ np.concatenate(([1.0], np.reshape(xi, -1)))
        target = (np.full(m, np.nan) if sample is None or sample.target is None
                  else np.reshape(sample.target, -1))
        record.append(np.concatenate((global_part, target)))
        return result

    # the step-by-step period (bit for bit the fused one's) calls evolving_step_packed
    fused = compensator.FuzzyCompensator._make_period
    compensator.FuzzyCompensator._make_period = compensator.FuzzyCompensator._step_period
    period.evolving_step_packed = recording
    try:
        scenario = with_text(with_overrides(load_scenario(path), controller="t2"), text,
                             label="global")
        result = simulate(scenario)
    finally:
        period.evolving_step_packed = original
        compensator.FuzzyCompensator._make_period = fused
    forgetting = seen["forgetting"]
    t, residual = result.logs["model_residual"]
    # one record per period, the last at t = duration − h (counted from the end: the
    # simulation's set-up may evaluate one cycle on a clone of its context before the run)
    record = np.array(record)
    _, u = result.logs["compensation"]
    _, state = result.logs["state"]
    n = residual.shape[0]
    period = scenario.control_period
    lines = []
    for when in at:
        k = len(record) - 1 - int(round((scenario.duration - period - when) / period))
        lines.append(f"t = {when:g}: F_0 ξ̃ " + " / ".join(f"{v:.1f}" for v in record[k, :n])
                     + "  sample r̂ " + " / ".join(f"{v:.1f}" for v in record[k, n:]))
    inside = (t >= window[0]) & (t < window[1])
    lines.append(f"[{window[0]:g}, {window[1]:g}) in-loop r − u " + " / ".join(
        f"{v:.1f}" for v in np.sqrt(((residual - u)[:, inside] ** 2).mean(axis=1))))
    v = state[n:]
    z = np.vstack([np.ones_like(t), np.gradient(v, t, axis=1) / 2.0, v]).T
    p = z.shape[1]
    cov, fit, prediction = 10.0 * np.eye(p), np.zeros((p, n)), np.zeros((t.size, n))
    for k in range(t.size):  # the a-priori prediction of the plain RLS, trace capped
        prediction[k] = z[k] @ fit
        pz = cov @ z[k]
        gain = pz / (forgetting + z[k] @ pz)
        fit += np.outer(gain, residual[:, k] - prediction[k])
        cov = cov - np.outer(gain, pz)
        if np.trace(cov) / forgetting <= 10.0 * p:
            cov /= forgetting
    lines.append(f"[{window[0]:g}, {window[1]:g}) offline RLS λ_0 {forgetting:g}: r − F_0 ξ "
                 + " / ".join(f"{v:.1f}" for v in np.sqrt(
                     ((residual.T - prediction)[inside] ** 2).mean(axis=0))))
    return lines


def _resident_mib() -> float:
    """The process's resident set size (MiB), from /proc/self/statm."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * 4096 / 2**20


def long_run(path: str, duration: float, variant: str, minute: float = 60.0) -> list[str]:
    """``long``: see the module docstring."""
    label, _, rest = variant.partition("=")
    controller, _, text = rest.partition(":")
    scenario = with_overrides(load_scenario(path), controller=controller, duration=duration)
    scenario = with_text(scenario, "logging: {period: 0.01}", label="logging")
    if text.strip():
        scenario = with_text(scenario, text, label=label)
    samples: list[tuple[float, float]] = []
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.5):
            samples.append((time.perf_counter(), _resident_mib()))

    watcher = threading.Thread(target=sample, daemon=True)
    start = time.perf_counter()
    watcher.start()
    try:
        result = simulate(scenario, logs=("tracking_error", "num_rules"))
    finally:
        done.set()
        watcher.join()
    wall = time.perf_counter() - start
    t, error = result.logs["tracking_error"]
    tr, rules = result.logs["num_rules"]
    n = error.shape[0] // 2
    lines = [f"{label}: {duration:g} s in {wall:.0f} s wall, status {result.status}; "
             f"memory sampled {len(samples)}×, first {samples[0][1]:.1f} MiB, "
             f"max {max(m for _, m in samples):.1f} MiB; the logs hold "
             f"{sum(a.nbytes for a in (t, error, tr, rules)) / 2**20:.1f} MiB"
             if samples else f"{label}: no samples"]
    for k in range(int(math.ceil(duration / minute))):
        a, b = k * minute, min(duration, (k + 1) * minute)
        inside = (t >= max(a, scenario.metrics.transient)) & (t < b)
        rmse = np.sqrt((error[:n, inside] ** 2).mean(axis=1))
        top = int(rules[:, (tr >= a) & (tr < b)].sum(axis=0).max())
        # the memory when the simulation passed b, on the wall-time axis by proportion
        when = start + wall * b / duration
        mem = [m for w, m in samples if w <= when]
        lines.append(f"  [{a:g}, {b:g}) s: RMSE " + " / ".join(f"{v:.2g}" for v in rmse)
                     + f"  rules ≤ {top}" + (f"  memory {mem[-1]:.1f} MiB" if mem else ""))
    return lines


def _row(log: tuple[np.ndarray, np.ndarray], j: int) -> tuple[np.ndarray, np.ndarray]:
    return log[0], log[1][j]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("windows")
    w.add_argument("scenario")
    w.add_argument("duration", type=float)
    w.add_argument("variants", nargs="+", help="LABEL=CONTROLLER:YAML")
    w.add_argument("--edges", help="window edges in s, e.g. 4,8,20 (default: the transient, "
                   "20, 40, … up to DURATION)")
    f = sub.add_parser("fit")
    f.add_argument("scenario")
    g = sub.add_parser("global")
    g.add_argument("scenario")
    g.add_argument("yaml", help="the fuzzy options, e.g. 'fuzzy: {residual_learning: ...}'")
    g.add_argument("--at", default="8.03,8.05", help="times (s) to print F_0 ξ̃ and r̂ at")
    g.add_argument("--window", default="8.2,8.7", help="start,end (s) of the RMS window")
    lr = sub.add_parser("long")
    lr.add_argument("scenario")
    lr.add_argument("duration", type=float)
    lr.add_argument("variant", help="LABEL=CONTROLLER:YAML")
    args = parser.parse_args()
    if args.command == "windows":
        edges = None if not args.edges else [float(v) for v in args.edges.split(",")]
        lines = windows(args.scenario, args.duration, args.variants, edges)
    elif args.command == "global":
        lines = global_probe(args.scenario, args.yaml, [float(v) for v in args.at.split(",")],
                             [float(v) for v in args.window.split(",")])
    elif args.command == "long":
        lines = long_run(args.scenario, args.duration, args.variant)
    else:
        lines = fit(args.scenario)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
