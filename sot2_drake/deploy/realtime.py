"""What a co-simulation process does to keep its control cycles on time: a fine timer slack
(:func:`fine_timer_slack`), the garbage collector run between cycles, never inside one
(:class:`IdleCollector`), and, when asked, a real-time scheduling class
(:func:`realtime_priority`) and a CPU of its own (:func:`pin_to_cpu`); and a probe of what the
machine itself adds, :func:`wake_up_lateness` (``python -m sot2_drake.deploy.realtime``)."""

from __future__ import annotations

import gc
import os
import resource
import subprocess
import sys
import time


def fine_timer_slack() -> bool:
    """Sets this process's timer slack to 1 µs (Linux), so short sleeps last ~15 µs, not ~65."""
    try:
        import ctypes

        return ctypes.CDLL(None).prctl(29, 1000, 0, 0, 0) == 0  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False


class IdleCollector:
    """Python's garbage collection moved out of the control cycles: made at construction,
    every object (the diagrams, the kernels, the modules) is frozen (``gc.freeze()``: never
    walked again) and automatic collection is off; :meth:`collect_if_due`, called by the loop
    right after a cycle, runs a collection of the young generation when as many containers
    were allocated as would have triggered one (the default threshold, 700), every 10th of
    them of all generations (as the collector's own schedule would). Each is timed."""

    def __init__(self) -> None:
        self._was_enabled = gc.isenabled()
        self._threshold = gc.get_threshold()[0] or 700
        gc.collect()
        gc.freeze()
        gc.disable()
        self.durations: list[float] = []
        self._young = 0

    def collect_if_due(self) -> bool:
        if gc.get_count()[0] < self._threshold:
            return False
        start = time.perf_counter()
        self._young += 1
        gc.collect(2 if self._young % 10 == 0 else 0)
        self.durations.append(time.perf_counter() - start)
        return True

    def stop(self, unfreeze: bool = False) -> None:
        """Automatic collection back on (if it was); ``unfreeze``: the frozen objects back in
        the collector's generations (for a caller that goes on, e.g. a test process)."""
        if self._was_enabled:
            gc.enable()
        if unfreeze:
            gc.unfreeze()

    def report(self) -> dict[str, object]:
        return {"count": len(self.durations), "max_us": max(self.durations, default=0.0) * 1e6}


def realtime_priority(priority: int) -> bool:
    """Puts this process under ``SCHED_FIFO`` at ``priority`` (1–99; Linux, needs
    CAP_SYS_NICE or an rtprio limit): it then runs as soon as it is runnable, ahead of every
    normal process (a CPU hog included), and sleeps only when it waits. Threads started
    afterwards inherit it, so call it before making the LCM link. The kernel's real-time
    throttling (``sched_rt_runtime_us``, 95 % by default) still leaves the others a share.
    Returns whether it was granted (0: nothing asked, False)."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, 99)))
    except (OSError, PermissionError):
        return False
    return True


def scheduling() -> dict[str, object]:
    """This process's scheduling as the kernel sees it: the policy's name, its real-time
    priority (0 for the normal policies) and the CPUs it may run on."""
    names = {getattr(os, name): name for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR",
                                                   "SCHED_BATCH", "SCHED_IDLE")
             if hasattr(os, name)}
    try:
        policy = os.sched_getscheduler(0)
        priority = os.sched_getparam(0).sched_priority
        cpus = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return {"policy": "unknown", "priority": 0, "cpus": []}
    return {"policy": names.get(policy, str(policy)), "priority": priority, "cpus": cpus}


def apply_scheduling(cpu: int | None, priority: int) -> tuple[dict[str, object], list[str]]:
    """Pins this process to ``cpu`` (None: leave it) and puts it under ``SCHED_FIFO`` at
    ``priority`` (0: leave it), before any thread is started. Never raises for what the
    system refuses: returns the scheduling then in force (:func:`scheduling`) and one line
    for each request that was refused, saying why and what runs instead."""
    refused = []
    if cpu is not None and not pin_to_cpu(cpu):
        try:
            allowed = sorted(os.sched_getaffinity(0))
        except AttributeError:
            allowed = []
        refused.append(f"cannot pin to CPU {cpu} (allowed: {allowed or 'unknown'}): running "
                       "on any")
    if priority:
        if not 1 <= priority <= 99:
            refused.append(f"SCHED_FIFO priority {priority} is outside 1-99: running at "
                           "normal priority")
        elif not hasattr(os, "sched_setscheduler"):
            refused.append("SCHED_FIFO is not available on this system: running at normal "
                           "priority")
        else:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except OSError as error:
                refused.append(
                    f"SCHED_FIFO priority {priority} not permitted ({error.strerror or error}:"
                    " it needs CAP_SYS_NICE or an rtprio limit, `ulimit -r`, of at least "
                    f"{priority}): running at normal priority")
    return scheduling(), refused


def page_faults() -> tuple[int, int]:
    """(major, minor) page faults of this process so far."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_majflt, usage.ru_minflt


def pin_to_cpu(cpu: int) -> bool:
    """Restricts this process (and the threads it starts afterwards) to ``cpu`` (Linux)."""
    try:
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError, ValueError):
        return False
    return True


def cosim_cpus() -> tuple[int, int] | None:
    """(the arm's CPU, the controller's CPU): the last two this process may run on, or None
    with fewer than two."""
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except AttributeError:
        return None
    return (allowed[-2], allowed[-1]) if len(allowed) >= 2 else None


def wake_up_lateness(seconds: float = 10.0, period: float = 1e-3) -> list[float]:
    """How late this process wakes for each of ``seconds / period`` periodic deadlines (s), as
    the arm paces itself (a timed wait to the next tick, fine timer slack): what the machine
    itself adds to any real-time loop, like ``cyclictest``."""
    fine_timer_slack()
    late = []
    start = time.perf_counter()
    for k in range(1, round(seconds / period) + 1):
        target = start + k * period
        while (remaining := target - time.perf_counter()) > 0.0:
            time.sleep(remaining)
        late.append(time.perf_counter() - target)
    return late


def main(argv: list[str] | None = None) -> int:
    """``python -m sot2_drake.deploy.realtime [SECONDS] [--rt-priority N]``: one process per
    CPU (pinned) measuring :func:`wake_up_lateness` at 1 kHz, all at once; prints each CPU's
    median, p99 and max lateness and how many wake-ups came more than 1 and 2 ms late."""
    import argparse
    import json

    parser = argparse.ArgumentParser(prog="python -m sot2_drake.deploy.realtime")
    parser.add_argument("seconds", type=float, nargs="?", default=10.0)
    parser.add_argument("--rt-priority", type=int, default=0)
    parser.add_argument("--cpu", type=int, help=argparse.SUPPRESS)  # one probe (a child)
    args = parser.parse_args(argv)
    if args.cpu is not None:
        pin_to_cpu(args.cpu)
        realtime_priority(args.rt_priority)
        late = sorted(wake_up_lateness(args.seconds))
        print(json.dumps({"cpu": args.cpu, "median_ms": late[len(late) // 2] * 1e3,
                          "p99_ms": late[int(0.99 * len(late))] * 1e3, "max_ms": late[-1] * 1e3,
                          "over_1ms": sum(x > 1e-3 for x in late),
                          "over_2ms": sum(x > 2e-3 for x in late), "count": len(late)}))
        return 0
    cpus = sorted(os.sched_getaffinity(0))
    probes = [subprocess.Popen([sys.executable, "-m", "sot2_drake.deploy.realtime",
                                repr(args.seconds), "--rt-priority", str(args.rt_priority),
                                "--cpu", str(cpu)], stdout=subprocess.PIPE, text=True)
              for cpu in cpus]
    for probe in probes:
        result = json.loads(probe.communicate()[0])
        print(f"CPU {result['cpu']}: wake-up late by median {result['median_ms']:.3f} ms, p99 "
              f"{result['p99_ms']:.3f} ms, max {result['max_ms']:.3f} ms; {result['over_1ms']} "
              f"of {result['count']} over 1 ms, {result['over_2ms']} over 2 ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
