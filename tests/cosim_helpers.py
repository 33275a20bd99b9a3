"""What the co-simulation tests share: a short 5.4 scenario, a free multicast port on this
host (ttl = 0: nothing leaves it), and a third LCM participant that listens (and can speak)."""

from __future__ import annotations

import random
import re
import threading
from pathlib import Path

import numpy as np
from drake import lcmt_iiwa_command, lcmt_iiwa_status
from pydrake.lcm import DrakeLcm

from sot2_drake.deploy.messages import COMMAND_CHANNEL, STATUS_CHANNEL, encode_status

ROOT = Path(__file__).resolve().parents[1]
PAPER_5_4 = ROOT / "diagrams" / "paper_5_4_cosim.yaml"


def short_5_4(tmp_path: Path, outage: float, duration: float, transient: float,
              control_period: float = 0.001) -> Path:
    """diagrams/paper_5_4_cosim.yaml with a shorter outage, run and transient window (and,
    where only the protocol is under test, a longer control period)."""
    text = PAPER_5_4.read_text()
    for pattern, value in ((r"outage_until: 2\.0", f"outage_until: {outage}"),
                           (r"^duration: 10\.0", f"duration: {duration}"),
                           (r"transient: 6\.0", f"transient: {transient}"),
                           (r"^control_period: 0\.001", f"control_period: {control_period}")):
        text, count = re.subn(pattern, value, text, flags=re.MULTILINE)
        assert count == 1, pattern
    path = tmp_path / "short_5_4.yaml"
    path.write_text(text)
    return path


def udp_ports_bound() -> set[int]:
    """Local UDP ports with a socket bound on this host (from /proc/net/udp, udp6)."""
    ports = set()
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        ports.update(int(line.split()[1].rsplit(":", 1)[1], 16) for line in lines)
    return ports


def random_udpm_url() -> str:
    bound = udp_ports_bound()
    port = random.choice([p for p in range(30000, 60000) if p not in bound])
    return f"udpm://239.241.129.92:{port}?ttl=0"


class Listener:
    """A third LCM participant on ``url`` in a thread: records the utime of every command
    and counts the statuses it sees; after every ``garbage_every``-th command it publishes a
    garbage datagram on the status channel, and from the ``nan_status_from``-th command on
    (up to 50 times) a status whose state is not finite (events, not wall-clock times, drive
    it)."""

    def __init__(self, url: str, garbage_every: int = 0, nan_status_from: int = 0) -> None:
        self.command_utimes: list[int] = []
        self.statuses = self.garbage_sent = self.nan_sent = 0
        self._garbage_every = garbage_every
        self._nan_from = nan_status_from
        self._stop = threading.Event()
        self._lcm = DrakeLcm(url)
        self._lcm.Subscribe(COMMAND_CHANNEL, self._on_command)
        self._lcm.Subscribe(STATUS_CHANNEL, self._on_status)
        self._lcm.HandleSubscriptions(0)  # joins the group before the processes start
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_command(self, data: bytes) -> None:
        utime = lcmt_iiwa_command.decode(data).utime
        self.command_utimes.append(utime)
        if self._garbage_every and len(self.command_utimes) % self._garbage_every == 0:
            self._lcm.Publish(STATUS_CHANNEL, b"\x00garbage, not an lcmt_iiwa_status")
            self.garbage_sent += 1
        if self._nan_from and len(self.command_utimes) >= self._nan_from and self.nan_sent < 50:
            # A status of 3 joints, 0.1 s ahead (the newest the controller has), q₁ NaN.
            sample = np.zeros(9)
            sample[0] = np.nan
            self._lcm.Publish(STATUS_CHANNEL, encode_status(utime + 100_000, sample))
            self.nan_sent += 1

    def _on_status(self, data: bytes) -> None:
        try:
            message = lcmt_iiwa_status.decode(data)
        except ValueError:
            return  # our own garbage, looped back
        if np.all(np.isfinite(message.joint_position_measured)):  # not our own NaN status
            self.statuses += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            self._lcm.HandleSubscriptions(10)

    def stop(self) -> None:
        """Stops the thread and closes the socket (the DrakeLcm is dropped)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._lcm = None
