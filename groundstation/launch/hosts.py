"""Where ``swarm up`` runs its children: all on this host's loopback (``--hosts loopback``, the
default), or every robot on a network host of its own (``--hosts netns``, :mod:`netsim.lab`).

With ``netns`` (docs/lab.md): each agent runs in its robot's namespace and reaches the router
over its radio link (``tcp/10.213.0.1:7448``, the ground host's bridge address); its vehicle's
MAVLink socket is bound on that robot's own loopback (the emulator's ``--netns``).  The router,
the relay, the vehicle emulator and the recorder run in the ground host's namespace; this
process (the operator's) reaches the router through a Unix socket, which crosses namespaces.
The topology is robots as clients of one router at the ground station.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from netsim.lab.hosts import GROUND_ADDRESS, ROBOT_DEV, STATE_DIR, Lab
from netsim.lab.netem import Impairment, queue_rules, shape
from netsim.lab.netns import in_ns
from netsim.lab.partition import Partition, Schedule

#: the roles that run in the ground host (the rest: "agent", one per robot host)
GROUND_ROLES = ("router", "vehicles", "netsim", "recorder")
LAB_ROUTER_PORT = 7448


@dataclass(frozen=True)
class HostsSpec:
    kind: str = "loopback"  #: "loopback" or "netns"
    impairment: Impairment = field(default_factory=Impairment)
    partitions: tuple[Partition, ...] = ()


class Starter(Protocol):  # groundstation.launch.up.Supervisor.start
    def __call__(self, role: str, index: int | None, argv: list[str]) -> Any: ...


class Hosts(Protocol):
    session_endpoint: str  #: this process's Zenoh endpoint
    child_endpoint: str  #: every child's
    listen: list[str]  #: the router's

    def wrap(self, role: str, index: int | None, argv: list[str]) -> list[str]: ...
    def vehicle_args(self, n: int) -> list[str]: ...
    def poll(self, elapsed_s: float) -> list[str]: ...
    def remove(self, index: int) -> None: ...
    def report(self) -> dict[str, Any]: ...
    def close(self) -> None: ...


class Loopback:
    """Every process on this host, on one loopback endpoint."""

    def __init__(self, endpoint: str) -> None:
        self.session_endpoint = self.child_endpoint = endpoint
        self.listen = [endpoint]

    def wrap(self, role: str, index: int | None, argv: list[str]) -> list[str]:
        return argv

    def vehicle_args(self, n: int) -> list[str]:
        return []

    def poll(self, elapsed_s: float) -> list[str]:
        return []

    def remove(self, index: int) -> None:
        pass

    def report(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        pass


class Netns:
    """The lab: a ground host and one host per robot (:class:`netsim.lab.hosts.Lab`)."""

    def __init__(self, spec: HostsSpec, n: int, start: Starter, log: Callable[[str], None],
                 wait_ready: Callable[[Any], bool]) -> None:  # fmt: skip
        self.lab = Lab.create(n, log)
        self.events: list[dict[str, Any]] = []
        try:
            sock = STATE_DIR / f"{self.lab.prefix}.sock"
            self.session_endpoint = f"unixsock-stream/{sock}"
            self.child_endpoint = f"tcp/{GROUND_ADDRESS}:{LAB_ROUTER_PORT}"
            self.listen = [self.child_endpoint, self.session_endpoint]
            imp = spec.impairment
            if imp.delay_ms:  # the delay daemon first: a queued packet without it is dropped
                links = [f"--link={self.lab.robot(i)}:{imp.delay_ms}:{imp.jitter_ms}"
                         for i in range(n)]  # fmt: skip
                daemon = start("netem", None, [sys.executable, "-m", "netsim.lab.netem", *links])
                self.lab.add_helper(daemon.popen.pid)
                if not wait_ready(daemon):
                    raise OSError(f"the link delay daemon did not start (see {daemon.log_path})")
            for i in range(n):
                if imp.delay_ms:
                    queue_rules(self.lab.robot(i), ROBOT_DEV)
                shape(self.lab.robot(i), ROBOT_DEV, imp)
                shape(self.lab.ground, self.lab.ground_port(i), imp)
            self.schedule = Schedule(spec.partitions, self.lab.set_link)
            imp_text = f", links {imp}" if imp.any else ""
        except BaseException:
            self.lab.close()
            raise
        log(f"up: lab {self.lab.prefix}: {n} robot hosts + ground {GROUND_ADDRESS}{imp_text}")

    def wrap(self, role: str, index: int | None, argv: list[str]) -> list[str]:
        if role == "netem":
            return argv
        ns = self.lab.ground if role in GROUND_ROLES else self.lab.robot(index or 0)
        return in_ns(ns, argv)

    def vehicle_args(self, n: int) -> list[str]:
        return ["--netns", ",".join(self.lab.robot(i) for i in range(n))]

    def poll(self, elapsed_s: float) -> list[str]:
        lines = self.schedule.poll(elapsed_s)
        t_s = round(elapsed_s, 3) if elapsed_s != float("inf") else None  # None: the run's end
        self.events += [{"t_s": t_s, "event": line} for line in lines]
        return lines

    def remove(self, index: int) -> None:
        self.lab.remove_host(index)
        self.events.append({"event": f"robot host {index} removed"})

    def report(self) -> dict[str, Any]:
        return {"prefix": self.lab.prefix, "events": self.events}

    def close(self) -> None:
        self.lab.close()

