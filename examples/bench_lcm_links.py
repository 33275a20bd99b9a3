"""Side by side: the co-simulation's LCM link (sot2_drake.deploy.transport.UdpmLink, LCM's UDPM
wire format on a socket) and LCM's reference implementation, the ``lcm`` package
(``pip install lcm``; ``LcmPackageLink`` below: ``lcm.LCM(url)``, its receive thread and
per-subscription queues, waited on through ``fileno()``), on a fresh ``udpm://`` URL (ttl 0)
for each measurement, the two kinds in alternating order, round after round, what the arm's
loop does:

- publish: the cost of one publish of a status-sized (3-joint) message, nobody listening;
- paced ping-pong at 1 ms (the arm's pattern): at each tick publish a "status", wait in
  handle(until the next tick) while an echo process (the same link kind; it answers from its
  handler, like the controller) answers; round trip = the answer's handler time - publish;
  wake-up lateness = how late handle(timeout) returned past the tick; CPU = this process's
  CPU time (all threads) per period; the echo's CPU per answer;
- burst: the echo publishes 2000 messages back to back while we do not handle for 0.3 s; then
  we handle all and count what arrived.

    python examples/bench_lcm_links.py [rounds] [periods]    (from the repository's root)

It prints each measurement, then the median over the rounds of each figure and lcm/ours.
Measured on a loaded 2-CPU machine: see docs/cosim.md ("Why not the lcm package").
"""

import json
import re
import select
import statistics
import subprocess
import sys
import time
from pathlib import Path

import lcm
import numpy as np

from sot2_drake.deploy.realtime import fine_timer_slack
from sot2_drake.deploy.transport import LcmLink, UdpmLink

ROOT = Path(__file__).resolve().parents[1]


class LcmPackageLink(LcmLink):
    """``lcm.LCM(url)`` as an LcmLink: its receive thread reads the socket and queues the
    messages of the channels subscribed to, each subscription's queue unbounded
    (``set_queue_capacity(0)``; LCM's default, 30, drops the newest when full); ``handle``
    waits on ``fileno()`` (µs resolution, ``handle_timeout`` has ms) and dispatches every
    queued message in order (``lcm.handle`` dispatches one)."""

    def __init__(self, url: str) -> None:
        self.lcm = lcm.LCM(url)
        self._fileno = self.lcm.fileno()
        self._subscriptions = []
        self._handled = 0

    def publish(self, channel, data):
        self.lcm.publish(channel, data)

    def subscribe(self, channel, handler):
        def on_message(_channel, data):
            self._handled += 1
            handler(data)

        subscription = self.lcm.subscribe(re.escape(channel), on_message)
        subscription.set_queue_capacity(0)
        self._subscriptions.append(subscription)

    def _drain(self):
        before, handle = self._handled, self.lcm.handle_timeout
        while handle(0):
            pass
        return self._handled - before

    def handle(self, timeout=0.0):
        handled = self._drain()
        if handled or timeout <= 0.0:
            return handled
        deadline = time.perf_counter() + timeout
        while (remaining := deadline - time.perf_counter()) > 0.0:
            if not select.select([self._fileno], [], [], remaining)[0]:
                return 0
            if handled := self._drain():
                return handled
        return 0

    def close(self):
        self._subscriptions.clear()
        self.lcm = None


KINDS = {"ours": UdpmLink, "lcm": LcmPackageLink}
SIZE = 20 + 8 * 7 * 3 + len("IIWA_STATUS")  # ~200 bytes
BURST = 2000


def make(kind, url):
    return KINDS[kind](url)


def echo(kind, url):
    fine_timer_slack()
    link = make(kind, url)
    answered = [0]
    stop = [False]

    def on_ping(data):
        link.publish("PONG", data)
        answered[0] += 1

    def on_control(data):
        if data == b"burst":
            for i in range(BURST):
                link.publish("BURSTDATA", i.to_bytes(4, "little") + bytes(SIZE - 4))
        else:
            stop[0] = True

    link.subscribe("PING", on_ping)
    link.subscribe("CONTROL", on_control)
    link.handle(0.0)
    print("ready", flush=True)
    cpu0 = time.process_time()
    while not stop[0]:
        link.handle(0.01)
    cpu = time.process_time() - cpu0
    print(json.dumps({"answered": answered[0], "cpu_us_per_answer":
                      1e6 * cpu / max(answered[0], 1)}), flush=True)
    link.close()


def measure(kind, url, periods):
    link = make(kind, url)
    child = subprocess.Popen([sys.executable, __file__, "echo", kind, url],
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "ready"
    arrivals = {}
    burst = []
    link.subscribe("PONG", lambda data: arrivals.setdefault(
        int.from_bytes(data[:4], "little"), time.perf_counter()))
    link.subscribe("BURSTDATA", lambda data: burst.append(int.from_bytes(data[:4], "little")))
    link.handle(0.0)
    time.sleep(0.2)
    # publish cost (nobody subscribes to NOBODY)
    payload = bytes(SIZE)
    costs = []
    for _ in range(20):
        start = time.perf_counter()
        for _ in range(100):
            link.publish("NOBODY", payload)
        costs.append((time.perf_counter() - start) / 100)
    link.handle(0.0)
    # paced ping-pong
    sent, late = {}, []
    period = 1e-3
    cpu0 = time.process_time()
    tick = time.perf_counter() + period
    for k in range(periods):
        sent[k] = time.perf_counter()
        link.publish("PING", k.to_bytes(4, "little") + bytes(SIZE - 4))
        tick += period
        while (remaining := tick - time.perf_counter()) > 0.0:
            link.handle(remaining)
        late.append(time.perf_counter() - tick)
    cpu = time.process_time() - cpu0
    link.handle(0.05)
    round_trips = [arrivals[k] - sent[k] for k in sent if k in arrivals]
    # burst
    link.publish("CONTROL", b"burst")
    time.sleep(0.3)
    while link.handle(0.05):
        pass
    link.publish("CONTROL", b"stop")
    echo_report = json.loads(child.stdout.readline())
    child.wait()
    link.close()
    rt = np.array(round_trips) * 1e6
    lat = np.array(late) * 1e6
    return {
        "publish_us": 1e6 * statistics.median(costs),
        "rt_us_median": float(np.median(rt)), "rt_us_p99": float(np.percentile(rt, 99)),
        "rt_us_max": float(rt.max()), "unanswered": periods - len(round_trips),
        "late_us_median": float(np.median(lat)), "late_us_p99": float(np.percentile(lat, 99)),
        "late_us_max": float(lat.max()),
        "cpu_us_per_period": 1e6 * cpu / periods,
        "echo_cpu_us_per_answer": echo_report["cpu_us_per_answer"],
        "burst_received": len(burst), "burst_in_order": burst == sorted(burst),
    }


def main():
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    periods = int(sys.argv[2]) if len(sys.argv) > 2 else 2000
    sys.path.insert(0, str(ROOT / "tests"))
    from cosim_helpers import random_udpm_url

    fine_timer_slack()
    results = {kind: [] for kind in KINDS}
    for r in range(rounds):
        order = list(KINDS) if r % 2 == 0 else list(KINDS)[::-1]
        for kind in order:
            results[kind].append(measure(kind, random_udpm_url(), periods))
            print(r, kind, json.dumps({k: round(v, 1) if isinstance(v, float) else v
                                       for k, v in results[kind][-1].items()}), flush=True)
    keys = [k for k in results["ours"][0] if k != "burst_in_order"]
    print(f"\nmedian of {rounds} rounds ({periods} periods each), lcm/ours:")
    print(f"{'':24} {'ours':>9} {'lcm':>9} {'lcm/ours':>8}")
    for key in keys:
        ours = statistics.median(r[key] for r in results["ours"])
        theirs = statistics.median(r[key] for r in results["lcm"])
        ratio = theirs / ours if ours else float("nan")
        print(f"{key:24} {ours:9.1f} {theirs:9.1f} {ratio:8.2f}")
    print("burst in order:", {k: all(r["burst_in_order"] for r in v) for k, v in results.items()})


if __name__ == "__main__":
    if sys.argv[1:2] == ["echo"]:
        echo(sys.argv[2], sys.argv[3])
    else:
        main()
