"""Robot hosts and a ground host as network namespaces joined by one bridge (the "radio").

Layout of one lab (prefix ``P``, unique per run, e.g. ``swl3fa2c1``)::

    P-g   the ground host: bridge ``radio`` 10.213.0.1/16, loopback; one port ``r<i>`` per robot
    P-r<i> robot i: ``radio`` (veth to ``r<i>`` on the bridge) 10.213.<(i+2)//256>.<(i+2)%256>
    P-h<k> router host k (only for a router per group): ``radio`` (veth to ``h<k>``),
           10.213.255.<254-k>

Every link is created *inside* the namespaces (``ip link add ... netns``), never in the
machine's own namespace, and the addresses exist only inside them: deleting the namespaces
removes everything.  A record of each lab (its namespaces and the helper processes started
outside them) is kept in ``/run/swarm-lab/P.json`` while it lives, so that ``swarm lab clean``
can remove what a crashed run left.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import secrets
import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from netsim.lab.netns import LabError, LabUnavailable, check_rights, ip, namespaces, pids_in

PREFIX_STEM = "swl"  #: every lab's names start with this; ``swarm lab clean`` looks for it
STATE_DIR = Path("/run/swarm-lab")
SUBNET = ipaddress.IPv4Network("10.213.0.0/16")  #: private; lives only inside the lab
GROUND_DEV = "radio"  #: the bridge in the ground host; also the robot's interface name
ROBOT_DEV = "radio"


def robot_address(index: int) -> str:
    """Robot ``index``'s address (the ground host is .0.1; robots from .0.2 on)."""
    if not 0 <= index < SUBNET.num_addresses - 3:
        raise ValueError(f"robot index {index} does not fit in {SUBNET}")
    return str(SUBNET.network_address + index + 2)


GROUND_ADDRESS = str(SUBNET.network_address + 1)
MAX_ROUTER_HOSTS = 64  #: router hosts count down from the top of the subnet


def router_address(index: int) -> str:
    """Router host ``index``'s address (the top of the subnet, below the broadcast)."""
    if not 0 <= index < MAX_ROUTER_HOSTS:
        raise ValueError(f"router host {index}: at most {MAX_ROUTER_HOSTS}")
    return str(SUBNET.broadcast_address - 1 - index)


def new_prefix() -> str:
    return f"{PREFIX_STEM}{secrets.token_hex(3)}"


@dataclass
class Lab:
    """One lab's hosts.  Build with :meth:`create`; :meth:`close` removes everything."""

    prefix: str
    n: int
    log: Callable[[str], None]
    routers: int = 0  #: router hosts (a router per group of robots)
    removed: set[int] = field(default_factory=set)  #: robot hosts deleted (massive failure)
    helpers: list[int] = field(default_factory=list)  #: pids outside the namespaces
    closed: bool = False

    @property
    def ground(self) -> str:
        return f"{self.prefix}-g"

    def robot(self, index: int) -> str:
        return f"{self.prefix}-r{index}"

    def router_host(self, index: int) -> str:
        return f"{self.prefix}-h{index}"

    @staticmethod
    def ground_port(index: int) -> str:
        """Robot ``index``'s port on the ground bridge (inside the ground namespace)."""
        return f"r{index}"

    @property
    def state_file(self) -> Path:
        return STATE_DIR / f"{self.prefix}.json"

    # -- building --------------------------------------------------------------------

    @classmethod
    def create(cls, n: int, log: Callable[[str], None], prefix: str | None = None,
               routers: int = 0) -> Lab:  # fmt: skip
        """The ground host, ``n`` robot hosts and ``routers`` router hosts.  On any failure
        what was made is removed."""
        check_rights()
        if n + 2 + MAX_ROUTER_HOSTS + 2 > SUBNET.num_addresses or routers > MAX_ROUTER_HOSTS:
            raise ValueError(f"{n} robots and {routers} routers do not fit in {SUBNET}")
        lab = cls(prefix or new_prefix(), n, log, routers)
        lab._save()
        try:
            lab._build()
        except BaseException:
            lab.close()
            raise
        return lab

    def _build(self) -> None:
        g = self.ground
        try:
            ip("netns", "add", g)
        except LabError as exc:
            raise LabUnavailable(f"cannot create a network namespace: {exc}") from None
        ip("-n", g, "link", "set", "lo", "up")
        ip("-n", g, "link", "add", GROUND_DEV, "type", "bridge")
        ip("-n", g, "addr", "add", f"{GROUND_ADDRESS}/{SUBNET.prefixlen}", "dev", GROUND_DEV)
        ip("-n", g, "link", "set", GROUND_DEV, "up")
        for i in range(self.n):
            self._host(self.robot(i), self.ground_port(i), robot_address(i))
        for k in range(self.routers):
            self._host(self.router_host(k), f"h{k}", router_address(k))

    def _host(self, ns: str, port: str, address: str) -> None:
        """Namespace ``ns`` on the radio: its ``radio`` veth, ``port`` on the ground bridge."""
        g = self.ground
        ip("netns", "add", ns)
        ip("-n", ns, "link", "set", "lo", "up")
        ip("link", "add", ROBOT_DEV, "netns", ns, "type", "veth", "peer", "name", port,
           "netns", g)  # fmt: skip
        ip("-n", g, "link", "set", port, "master", GROUND_DEV)
        ip("-n", g, "link", "set", port, "up")
        ip("-n", ns, "addr", "add", f"{address}/{SUBNET.prefixlen}", "dev", ROBOT_DEV)
        ip("-n", ns, "link", "set", ROBOT_DEV, "up")

    def add_helper(self, pid: int) -> None:
        """A process outside the namespaces that belongs to this lab (removed with it)."""
        self.helpers.append(pid)
        self._save()

    def _save(self) -> None:
        STATE_DIR.mkdir(parents=True, exist_ok=True)
        record = {"prefix": self.prefix, "owner": os.getpid(), "n": self.n,
                  "helpers": self.helpers}  # fmt: skip
        self.state_file.write_text(json.dumps(record))

    # -- links -----------------------------------------------------------------------

    def set_link(self, index: int, up: bool) -> None:
        """Robot ``index``'s radio link up or down (its bridge port: carrier lost both ways)."""
        if index not in self.removed:
            ip("-n", self.ground, "link", "set", self.ground_port(index), "up" if up else "down")

    def remove_host(self, index: int) -> None:
        """Robot host ``index`` gone: its processes SIGKILLed, its namespace and link deleted."""
        r = self.robot(index)
        self.removed.add(index)
        _kill_all(pids_in(r))
        ip("-n", self.ground, "link", "del", self.ground_port(index), check=False)
        ip("netns", "del", r, check=False)

    # -- removing --------------------------------------------------------------------

    def close(self) -> None:
        """Remove every namespace, link and helper process of this lab (idempotent)."""
        if self.closed:
            return
        self.closed = True
        remove_lab(self.prefix, self.helpers)

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _kill_all(pids: list[int]) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def remove_lab(prefix: str, helpers: list[int]) -> list[str]:
    """Kill the processes of lab ``prefix`` (inside its namespaces, and the helpers whose
    command line names it), then delete its namespaces (their links go with them).
    Returns the namespaces deleted."""
    _kill_all([pid for pid in helpers if prefix in _cmdline(pid)])
    mine = [ns for ns in namespaces() if ns.startswith(f"{prefix}-")]
    for ns in mine:
        _kill_all(pids_in(ns))
    for ns in mine:
        ip("netns", "del", ns, check=False)
    # its files: the state record, and any other file named for it
    for path in STATE_DIR.glob(f"{prefix}.*") if STATE_DIR.is_dir() else []:
        with contextlib.suppress(OSError):
            path.unlink()
    return mine


def leftovers() -> dict[str, list[str]]:
    """Labs whose owner is gone: prefix -> their namespaces."""
    live_owners = set()
    for path in STATE_DIR.glob(f"{PREFIX_STEM}*.json") if STATE_DIR.is_dir() else []:
        with contextlib.suppress(OSError, ValueError, KeyError):
            record = json.loads(path.read_text())
            if Path(f"/proc/{record['owner']}").exists():
                live_owners.add(record["prefix"])
    found: dict[str, list[str]] = {}
    for ns in namespaces():
        if ns.startswith(PREFIX_STEM) and "-" in ns:
            prefix = ns.split("-", 1)[0]
            if prefix not in live_owners:
                found.setdefault(prefix, []).append(ns)
    for path in STATE_DIR.glob(f"{PREFIX_STEM}*.*") if STATE_DIR.is_dir() else []:
        prefix = path.name.split(".", 1)[0]  # its record, or another file named for it
        if prefix not in live_owners:
            found.setdefault(prefix, [])
    return found


def clean(log: Callable[[str], None]) -> int:
    """``swarm lab clean``: remove every lab whose owner process is gone; how many."""
    count = 0
    for prefix in sorted(leftovers()):
        state = STATE_DIR / f"{prefix}.json"
        helpers: list[int] = []
        with contextlib.suppress(OSError, ValueError, KeyError):
            helpers = list(json.loads(state.read_text())["helpers"])
        gone = remove_lab(prefix, helpers)
        log(f"lab clean: removed {prefix} ({len(gone)} namespaces)")
        count += 1
    return count
