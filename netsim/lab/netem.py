"""Radio impairments of one robot link: loss, delay, jitter and a rate limit, both directions.

This kernel has no ``sch_netem`` (``tc qdisc add ... netem`` answers "Specified qdisc kind is
unknown"; CONFIG_NET_SCH_NETEM is not set), so each impairment is made from what it has:

* **loss** p: a classic-BPF filter in direct-action mode on the ``clsact`` egress hook of both
  ends of the veth (robot -> ground on the robot's end, ground -> robot on the bridge port)
  drops a packet when the kernel's random u32 is below ``p * 2**32``.  In the kernel, no daemon.
* **rate**: ``tc tbf`` on both ends (a token bucket: e.g. ``1mbit`` for a 1 Mbit/s radio).
* **delay d, jitter j**: an ``iptables`` NFQUEUE rule in the robot's namespace (OUTPUT on its
  radio, INPUT from it) hands each packet's verdict to :func:`serve` (``python -m
  netsim.lab.netem``), which accepts it after ``d + U(-j, j)`` ms (never below 0), keeping the
  order of each direction (a radio link does not reorder).  One-way: the round trip is 2 d.
  The packet stays in the kernel; only its verdict waits.

The NFQUEUE protocol (nfnetlink_queue) is spoken directly on a netlink socket: bind queue 0,
copy metadata only, read NFQNL_MSG_PACKET, answer NFQNL_MSG_VERDICT.
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import math
import os
import random
import re
import selectors
import shutil
import signal
import socket
import struct
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import FrameType

from agent.runtime.process import report_to_supervisor, supervised
from netsim.lab.netns import LabUnavailable, entered, in_ns, run, tc

RATE = re.compile(r"^(\d+(?:\.\d+)?)(bit|kbit|mbit|gbit)$")
RATE_UNIT_BPS = {"bit": 1, "kbit": 1_000, "mbit": 1_000_000, "gbit": 1_000_000_000}


@dataclass(frozen=True, slots=True)
class Impairment:
    """What the radio does to one robot's link, in each direction."""

    loss: float = 0.0  #: probability a packet is dropped, in [0, 1)
    delay_ms: float = 0.0  #: one-way
    jitter_ms: float = 0.0  #: the delay is uniform in [delay - jitter, delay + jitter]
    rate: str | None = None  #: tc rate, e.g. "1mbit"

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"link loss must be in [0, 1), got {self.loss}")
        for name in ("delay_ms", "jitter_ms"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"link {name.replace('_', ' ')} must be >= 0, got {value}")
        if self.jitter_ms and not self.delay_ms:
            raise ValueError("link jitter needs a link delay")
        if self.rate is not None and rate_bps(self.rate) <= 0:
            raise ValueError(f"link rate must be positive, got {self.rate!r}")

    @property
    def any(self) -> bool:
        return bool(self.loss or self.delay_ms or self.rate)


ROBOT_LINK_KEYS = ("loss", "delay_ms", "jitter_ms", "rate")


def parse_robot_links(
    specs: Sequence[str], default: Impairment, n: int
) -> dict[int, Impairment]:
    """``--robot-link ROBOTS:KEY=VALUE,...`` (repeatable): robot -> its own link's impairment.
    Keys not given keep ``default``'s (the ``--link-*`` flags); a later spec that names a
    robot again changes only its keys.  Raises ValueError naming what is wrong."""
    from netsim.lab.partition import parse_robots  # the same ROBOTS syntax as --partition

    out: dict[int, Impairment] = {}
    for spec in specs:
        robots_text, sep, pairs = spec.partition(":")
        robots = parse_robots(robots_text) if sep else ()
        if not robots or not pairs.strip():
            raise ValueError(f"--robot-link must look like 0-2:loss=0.2,delay_ms=30, got {spec!r}")
        if robots[-1] >= n:
            raise ValueError(f"--robot-link names robot {robots[-1]}, but there are {n} robots")
        values: dict[str, float | str] = {}
        for pair in pairs.split(","):
            key, eq, value = (t.strip() for t in pair.partition("="))
            if key not in ROBOT_LINK_KEYS or not eq:
                raise ValueError(f"--robot-link {spec!r}: {pair.strip()!r} is not KEY=VALUE with "
                                 f"KEY one of {', '.join(ROBOT_LINK_KEYS)}")  # fmt: skip
            try:
                values[key] = value if key == "rate" else float(value)
            except ValueError:
                raise ValueError(f"--robot-link {spec!r}: {key} must be a number") from None
        for i in robots:
            out[i] = replace(out.get(i, default), **values)  # type: ignore[arg-type]
    return out


def rate_bps(text: str) -> float:
    """``"1mbit"`` -> 1e6.  Raises ValueError on anything tc would not take."""
    m = RATE.match(text.strip().lower())
    if not m:
        raise ValueError(f"link rate must look like 500kbit or 1mbit, got {text!r}")
    return float(m.group(1)) * RATE_UNIT_BPS[m.group(2)]


def loss_bytecode(loss: float) -> str:
    """The classic BPF program (tc's ``bytecode`` syntax) that drops with probability ``loss``:
    ``ld rand; jge #T, ok, drop; ok: ret #TC_ACT_OK; drop: ret #TC_ACT_SHOT``."""
    threshold = min(round(loss * 2**32), 2**32 - 1)
    ld_rand = "32 0 0 4294963256"  # BPF_LD|BPF_W|BPF_ABS, SKF_AD_OFF + SKF_AD_RANDOM
    return f"4,{ld_rand},53 0 1 {threshold},6 0 0 0,6 0 0 2"


def shape(ns: str, dev: str, imp: Impairment) -> None:
    """Loss and rate on the egress of ``dev`` in ``ns`` (call for both ends of a link)."""
    if imp.loss:
        tc(ns, "qdisc", "add", "dev", dev, "clsact")
        tc(ns, "filter", "add", "dev", dev, "egress", "bpf", "da", "bytecode",
           loss_bytecode(imp.loss))  # fmt: skip
    if imp.rate:
        bps = rate_bps(imp.rate)
        burst = max(1600, int(bps / 8 / 50))  # 20 ms of traffic, at least one full frame
        tc(ns, "qdisc", "add", "dev", dev, "root", "tbf", "rate", imp.rate, "burst",
           str(burst), "latency", "500ms")  # fmt: skip


def queue_rules(ns: str, dev: str) -> None:
    """Every packet leaving or entering ``dev`` in ``ns`` to NFQUEUE 0 (the delay daemon)."""
    if shutil.which("iptables") is None:
        raise LabUnavailable("a link delay needs the iptables command (apt-get install iptables)")
    for chain, side in (("OUTPUT", "-o"), ("INPUT", "-i")):
        run(in_ns(ns, ["iptables", "-A", chain, side, dev, "-j", "NFQUEUE", "--queue-num", "0"]))


# ----------------------------------------------------------------------------------------
# the delay daemon: nfnetlink_queue

NETLINK_NETFILTER = 12
NFNL_SUBSYS_QUEUE = 3
NFQNL_MSG_PACKET, NFQNL_MSG_VERDICT, NFQNL_MSG_CONFIG = 0, 1, 2
NFQA_CFG_CMD, NFQA_CFG_PARAMS = 1, 2
NFQNL_CFG_CMD_BIND = 1
NFQNL_COPY_META = 1
NFQA_PACKET_HDR, NFQA_VERDICT_HDR = 1, 2
NF_DROP, NF_ACCEPT = 0, 1
NLM_F_REQUEST, NLM_F_ACK = 1, 4
NLMSG_ERROR = 2
SOL_NETLINK, NETLINK_NO_ENOBUFS = 270, 5


def _attr(kind: int, payload: bytes) -> bytes:
    head = struct.pack("=HH", 4 + len(payload), kind)
    return head + payload + b"\0" * (-len(payload) % 4)


def _message(msg: int, queue: int, attrs: bytes, flags: int, seq: int = 0) -> bytes:
    body = struct.pack("=BBH", socket.AF_UNSPEC, 0, socket.htons(queue)) + attrs
    kind = (NFNL_SUBSYS_QUEUE << 8) | msg
    return struct.pack("=IHHII", 16 + len(body), kind, flags, seq, 0) + body


def _check_ack(data: bytes) -> None:
    _length, kind = struct.unpack_from("=IH", data)
    if kind == NLMSG_ERROR:
        (code,) = struct.unpack_from("=i", data, 16)
        if code:
            raise OSError(-code, f"nfqueue config: {os.strerror(-code)}")


class Queue:
    """NFQUEUE 0 of one namespace: packet ids in, verdicts out."""

    def __init__(self, ns: str) -> None:
        self.ns = ns
        with entered(ns):  # the netlink socket belongs to the namespace it was made in
            self.sock = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, NETLINK_NETFILTER)
        self.sock.bind((0, 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.setsockopt(SOL_NETLINK, NETLINK_NO_ENOBUFS, 1)
        cmd = _attr(NFQA_CFG_CMD, struct.pack("!BBH", NFQNL_CFG_CMD_BIND, 0, socket.AF_INET))
        params = _attr(NFQA_CFG_PARAMS, struct.pack("!IB", 0, NFQNL_COPY_META))
        for seq, attrs in enumerate((cmd, params), start=1):
            self.sock.send(_message(NFQNL_MSG_CONFIG, 0, attrs, NLM_F_REQUEST | NLM_F_ACK, seq))
            _check_ack(self.sock.recv(8192))
        self.sock.setblocking(False)

    def packets(self) -> list[tuple[int, int]]:
        """(packet id, hook) of every packet queued since the last call."""
        out: list[tuple[int, int]] = []
        while True:
            try:
                data = self.sock.recv(1 << 16)
            except BlockingIOError:
                return out
            offset = 0
            while offset + 16 <= len(data):
                length, kind = struct.unpack_from("=IH", data, offset)
                if length < 16:
                    break
                if kind == (NFNL_SUBSYS_QUEUE << 8) | NFQNL_MSG_PACKET:
                    a = offset + 20
                    while a + 4 <= offset + length:
                        alen, atype = struct.unpack_from("=HH", data, a)
                        if alen < 4:
                            break
                        if atype & 0x7FFF == NFQA_PACKET_HDR:
                            pid, _proto, hook = struct.unpack_from("!IHB", data, a + 4)
                            out.append((pid, hook))
                        a += (alen + 3) & ~3
                offset += (length + 3) & ~3

    def verdict(self, packet_id: int, verdict: int = NF_ACCEPT) -> None:
        attrs = _attr(NFQA_VERDICT_HDR, struct.pack("!II", verdict, packet_id))
        self.sock.send(_message(NFQNL_MSG_VERDICT, 0, attrs, NLM_F_REQUEST))

    def close(self) -> None:
        self.sock.close()


def serve(links: dict[str, tuple[float, float]], seed: int, ready: Path | None = None) -> int:
    """Hold every queued packet of each namespace ``ns`` for ``delay +- jitter`` ms
    (``links[ns] = (delay_ms, jitter_ms)``) until SIGINT/SIGTERM; ``ready``: a file where
    it says, once every queue is bound, that packets may flow (agent.runtime.process)."""
    rng = random.Random(seed)
    # Any wait of this process adds to every packet's delay. On a loaded machine it must run as
    # soon as a verdict is due, so it takes the lowest real-time priority. It sleeps in select
    # otherwise (0.06 to 0.11 core at N = 20), and the kernel's RT throttling bounds it anyway.
    # Measured at N = 20 with 20 +- 5 ms: tx -> rx median 3.5 s at nice 0, 0.47 s at nice -20,
    # 54 ms with SCHED_RR (docs/lab.md).
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(1))
    queues = [Queue(ns) for ns in links]
    selector = selectors.DefaultSelector()
    for q in queues:
        selector.register(q.sock, selectors.EVENT_READ, q)
    due: list[tuple[float, int, Queue, int]] = []  # (time, tie, queue, packet id)
    last: dict[tuple[str, int], float] = {}  #: latest due time per (namespace, hook): in order
    stop = False
    tie = 0

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    print(f"netem: ready, {len(queues)} links", file=sys.stderr, flush=True)
    if ready is not None:
        report_to_supervisor(ready, {"links": len(queues)})
    try:
        while not stop:
            now = time.monotonic()
            while due and due[0][0] <= now:
                _, _, q, pid = heapq.heappop(due)
                with contextlib.suppress(OSError):  # its namespace was deleted (a removed host)
                    q.verdict(pid)
            timeout = max(0.0, due[0][0] - now) if due else 0.5
            for key, _ in selector.select(timeout):
                q = key.data
                delay_ms, jitter_ms = links[q.ns]
                now = time.monotonic()
                for pid, hook in q.packets():
                    wait_s = max(0.0, delay_ms + rng.uniform(-jitter_ms, jitter_ms)) / 1000.0
                    at = max(now + wait_s, last.get((q.ns, hook), 0.0))
                    last[(q.ns, hook)] = at
                    tie += 1
                    heapq.heappush(due, (at, tie, q, pid))
    finally:
        for q in queues:
            q.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    supervised()  # first: die with swarm up, at its niceness
    parser = argparse.ArgumentParser(prog="python -m netsim.lab.netem", description=__doc__)
    parser.add_argument("--link", action="append", required=True, metavar="NS:DELAY_MS:JITTER_MS")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ready-file", type=Path, help="written once every queue is bound")
    args = parser.parse_args(argv)
    links: dict[str, tuple[float, float]] = {}
    for text in args.link:
        ns, delay, jitter = text.rsplit(":", 2)
        links[ns] = (float(delay), float(jitter))
    return serve(links, args.seed, args.ready_file)


if __name__ == "__main__":
    sys.exit(main())
