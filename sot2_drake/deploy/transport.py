"""How the co-simulation's sides reach LCM: one small interface (:class:`LcmLink`: publish,
subscribe, handle with a timeout in seconds) and two implementations.

- :class:`DrakeLcmLink`: a ``DrakeLcm`` (``memq://`` for the in-process runner and the tests,
  and any URL when a message is too large for one datagram). A ``DrakeLcm`` subscription
  queues *one* message and keeps the oldest (measured: of 5 datagrams that arrived between two
  ``HandleSubscriptions`` calls, only the first is delivered), its waits are in whole
  milliseconds, and its receive thread is one more wake-up between the socket and the handler.
- :class:`UdpmLink`: LCM's own UDP multicast wire format (LCM 1.x "short" messages: the magic
  ``LC02``, a sequence number, the channel name, NUL, the payload; up to 1400 bytes a
  datagram) on a plain socket, for ``udpm://`` URLs in the two processes. It speaks with any
  LCM participant on the URL (``DrakeLcm``, ``lcm-spy``, a robot's driver), and every datagram
  the kernel queued is handled, in order, so the newest message is always seen and none is
  dropped by a one-slot queue; :meth:`UdpmLink.handle` waits on the socket itself, with a
  timeout in seconds (µs resolution): the arm paces its period in it and stamps a command's
  arrival when it wakes. It reads an LC02 datagram of any size (LCM sends a message of up to
  65499 bytes as one, 1435 on macOS) and sends at most :data:`SHORT_MESSAGE_MAX` bytes (no IP
  fragments); a fragment (LC03: a message over LCM's limit) is counted and dropped, and a side
  whose messages do not fit gets a :class:`DrakeLcmLink`. Tested both ways against LCM's
  reference implementation, the ``lcm`` package.

Why not the ``lcm`` package (``lcm.LCM(url)``: a socket to wait on, ``fileno()``, and a queue
per subscription): its receive thread is one more wake-up between the socket and the handler,
and measured side by side (``examples/bench_lcm_links.py``, docs/cosim.md) it costs the loop:
a round trip 1.4 times as long (median; p99 4 times), ~15 % more CPU a period on either side,
and in ``sot2-drake cosim`` a controller cycle whose p99 wall time is ~4 ms (one scheduler
tick here, HZ = 250) where ours is 1.3–1.7 ms. Nor does its Python API give the kernel's
receive time.

:func:`make_link` picks the implementation for a URL and the largest message a side sends or
receives.
"""

from __future__ import annotations

import math
import re
import select
import socket
import struct
import sys
import time
from collections.abc import Callable

from pydrake.lcm import DrakeLcm

_SHORT_MAGIC = 0x4C433032  # "LC02": a whole message in one datagram
_LONG_MAGIC = 0x4C433033  # "LC03": a fragment of a larger one
_HEADER = struct.Struct(">II")  # magic, sequence number
_SO_TIMESTAMPNS = 35  # Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS); not in Python's socket
_TIMESPEC = struct.Struct("qq")
SHORT_MESSAGE_MAX = 1400
"""LCM's limit for a message in one datagram (header, channel, NUL and payload)."""
_UDPM = re.compile(
    r"^udpm://(?P<group>(\d{1,3}\.){3}\d{1,3}):(?P<port>\d{1,5})(\?ttl=(?P<ttl>\d+))?$"
)


class LcmLink:
    """What a co-simulation side needs of LCM (see the module docstring)."""

    def publish(self, channel: str, data: bytes) -> None:
        raise NotImplementedError

    def subscribe(self, channel: str, handler: Callable[[bytes], None]) -> None:
        """``handler(payload)`` for each message on ``channel``, called from :meth:`handle`."""
        raise NotImplementedError

    def handle(self, timeout: float = 0.0) -> int:
        """Handles every message waiting; if there is none, waits up to ``timeout`` s for one
        (and then handles all that are waiting). Returns how many were handled."""
        raise NotImplementedError

    def arrival_time(self) -> float:
        """When the message being handled arrived (``time.perf_counter()`` clock): called
        from a handler. Here: now."""
        return time.perf_counter()

    def close(self) -> None:
        """Releases the socket (the link is unusable afterwards)."""


class DrakeLcmLink(LcmLink):
    """A ``DrakeLcm`` as an :class:`LcmLink` (waits rounded up to whole milliseconds)."""

    def __init__(self, lcm: DrakeLcm) -> None:
        self.lcm = lcm

    def publish(self, channel: str, data: bytes) -> None:
        self.lcm.Publish(channel, data)

    def subscribe(self, channel: str, handler: Callable[[bytes], None]) -> None:
        self.lcm.Subscribe(channel, handler)

    def handle(self, timeout: float = 0.0) -> int:
        return self.lcm.HandleSubscriptions(max(math.ceil(timeout * 1e3 - 1e-9), 0))

    def close(self) -> None:
        self.lcm = None


def parse_udpm_url(url: str) -> tuple[str, int, int]:
    """(group, port, ttl) of ``udpm://GROUP:PORT[?ttl=N]`` (ttl 0 when absent, as in LCM)."""
    match = _UDPM.match(url)
    if not match:
        raise ValueError(f"not a udpm:// URL: {url!r}")
    return match["group"], int(match["port"]), int(match["ttl"] or 0)


class UdpmLink(LcmLink):
    """LCM over UDP multicast on a plain socket (see the module docstring).

    Like LCM's udpm provider it binds the URL's port with ``SO_REUSEADDR`` (so other
    LCM participants on this host share it), joins the group and sends with the URL's ttl and
    multicast loopback on; it receives its own messages, like LCM, and drops those of channels
    it does not subscribe to. With ``timestamps``, :meth:`arrival_time` is the kernel's
    receive time of the datagram (``SO_TIMESTAMPNS``), not when the process got to it: a
    round trip measured with it does not include a stall of the receiving process.
    ``foreign_datagrams`` counts datagrams that are not LCM short
    messages (a fragment of a message larger than :data:`SHORT_MESSAGE_MAX`, or not LCM at
    all): they are dropped. A message too large to publish in one datagram raises
    ``ValueError`` (use :class:`DrakeLcmLink`, which fragments; :func:`make_link` does).
    """

    def __init__(self, url: str, timestamps: bool = False) -> None:
        self.url = url
        group, port, ttl = parse_udpm_url(url)
        self._address = (group, port)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if sys.platform == "darwin" or sys.platform.startswith("freebsd"):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)  # as LCM does there
            sock.bind(("", port))
            membership = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("0.0.0.0"))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            if timestamps:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self._socket = sock
        self._timestamps = timestamps
        self._arrival: float | None = None
        self._handlers: dict[bytes, list[Callable[[bytes], None]]] = {}
        self._sequence = 0
        self.foreign_datagrams = 0

    def publish(self, channel: str, data: bytes) -> None:
        name = channel.encode()
        if _HEADER.size + len(name) + 1 + len(data) > SHORT_MESSAGE_MAX:
            raise ValueError(f"a {len(data)}-byte message on {channel} needs LCM fragments")
        packet = _HEADER.pack(_SHORT_MAGIC, self._sequence) + name + b"\0" + data
        self._sequence = (self._sequence + 1) & 0xFFFFFFFF
        self._socket.sendto(packet, self._address)

    def subscribe(self, channel: str, handler: Callable[[bytes], None]) -> None:
        self._handlers.setdefault(channel.encode(), []).append(handler)

    def _dispatch(self, packet: bytes) -> bool:
        if len(packet) < _HEADER.size or _HEADER.unpack_from(packet)[0] != _SHORT_MAGIC:
            self.foreign_datagrams += 1
            return False
        end = packet.find(b"\0", _HEADER.size)
        if end < 0:
            self.foreign_datagrams += 1
            return False
        handlers = self._handlers.get(packet[_HEADER.size:end])
        if handlers is None:
            return False
        data = packet[end + 1:]
        for handler in handlers:
            handler(data)
        return True

    def _drain(self) -> int:
        handled = 0
        receive, receive_stamped = self._socket.recv, self._socket.recvmsg
        # CLOCK_REALTIME (the kernel's stamps) to perf_counter's clock, now
        offset = time.time() - time.perf_counter() if self._timestamps else 0.0
        while True:
            try:
                if self._timestamps:
                    packet, ancillary, _, _ = receive_stamped(65536, 64)
                    self._arrival = _stamp(ancillary, offset)
                else:
                    packet = receive(65536)
            except (BlockingIOError, InterruptedError):
                return handled
            except ConnectionRefusedError:  # an ICMP error queued on the socket: not a message
                continue
            handled += self._dispatch(packet)
            self._arrival = None

    def arrival_time(self) -> float:
        return self._arrival if self._arrival is not None else time.perf_counter()

    def handle(self, timeout: float = 0.0) -> int:
        handled = self._drain()
        if handled or timeout <= 0.0:
            return handled
        deadline = time.perf_counter() + timeout
        while (remaining := deadline - time.perf_counter()) > 0.0:
            readable, _, _ = select.select([self._socket], [], [], remaining)
            if not readable:
                return 0
            handled = self._drain()
            if handled:  # else only datagrams of other channels (e.g. our own): wait on
                return handled
        return 0

    def close(self) -> None:
        self._socket.close()


def _stamp(ancillary: list[tuple[int, int, bytes]], offset: float) -> float | None:
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= 16:
            seconds, nanoseconds = _TIMESPEC.unpack_from(data)
            return seconds + nanoseconds * 1e-9 - offset
    return None


def make_link(url: str, largest_message: int, lcm: DrakeLcm | None = None,
              timestamps: bool = False) -> LcmLink:
    """The link for ``url``: :class:`UdpmLink` (with ``timestamps``) for ``udpm://`` when
    ``largest_message`` (bytes, the largest payload this side sends or receives, with its
    channel name) fits one datagram, else a :class:`DrakeLcmLink` (``lcm``, or a new
    ``DrakeLcm(url)``)."""
    if url.startswith("udpm://") and largest_message + _HEADER.size + 1 <= SHORT_MESSAGE_MAX:
        return UdpmLink(url, timestamps)
    return DrakeLcmLink(lcm if lcm is not None else DrakeLcm(url))


def as_link(lcm: DrakeLcm | LcmLink) -> LcmLink:
    """``lcm`` as an :class:`LcmLink` (a ``DrakeLcm`` is wrapped)."""
    return lcm if isinstance(lcm, LcmLink) else DrakeLcmLink(lcm)
