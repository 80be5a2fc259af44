"""Where ``swarm up`` runs its children: all on this host's loopback (``--hosts loopback``, the
default), or every robot on a network host of its own (``--hosts netns``, :mod:`netsim.lab`).

With ``netns`` (docs/lab.md): each agent runs in its robot's namespace and reaches Zenoh over
its radio link; its vehicle's MAVLink socket is bound on that robot's own loopback (the
emulator's ``--netns``).  The router, the relay, the vehicle emulator and the recorder run in
the ground host's namespace (the router on ``tls/10.213.0.1:7448``, the bridge's address),
and so does this process's (the operator's) own Zenoh session (:meth:`Netns.inside`): every
link is the same mutual TLS as on one host, with the same access control.  Who connects to
whom is the ``--topology`` (groundstation.launch.topology): robots as clients of the ground
router (the default), as peers, or as clients of a router per group, each router on a host
of its own (``P-h<k>``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from groundstation.launch.topology import Topology, group_router_name
from netsim.lab.hosts import GROUND_ADDRESS, ROBOT_DEV, Lab, robot_address, router_address
from netsim.lab.netem import Impairment, queue_rules, shape
from netsim.lab.netns import entered, in_ns
from netsim.lab.partition import Partition, Schedule


@dataclass(frozen=True)
class HostsSpec:
    kind: str = "loopback"  #: "loopback" or "netns"
    impairment: Impairment = field(default_factory=Impairment)  #: every robot link's
    partitions: tuple[Partition, ...] = ()
    topology: str = "client"  #: groundstation.launch.topology.KINDS
    groups: int = 2  #: ``routers``: how many
    #: robot -> its own link's impairment, instead of :attr:`impairment` (``--robot-link``)
    robot_links: Mapping[int, Impairment] = field(default_factory=dict)

    def impairment_of(self, robot: int) -> Impairment:
        return self.robot_links.get(robot, self.impairment)


class Starter(Protocol):  # groundstation.launch.up.Supervisor.start
    def __call__(self, role: str, index: int | None, argv: list[str]) -> Any: ...


class Hosts(Protocol):
    endpoint: str  #: the ground router's: it listens there, the ground processes connect
    #: identity -> the addresses its certificate must name (it listens there)
    listeners: Mapping[str, tuple[str, ...]]
    operator: str  #: what an operator's command starts with to reach the router ("" or ip ...)

    def inside(self) -> AbstractContextManager[None]:
        """Where this process's own Zenoh session runs (enter before opening it)."""
        ...

    def robot_flags(self, robot: int, access_control: list[str]) -> list[str]: ...
    def routers(self) -> list[tuple[int, str, list[str]]]: ...
    def wrap(self, role: str, index: int | None, argv: list[str]) -> list[str]: ...
    def vehicle_args(self, n: int) -> list[str]: ...
    def poll(self, elapsed_s: float) -> list[dict[str, Any]]: ...
    def remove(self, index: int) -> None: ...
    def report(self) -> dict[str, Any]: ...
    def close(self) -> None: ...


class Loopback:
    """Every process on this host, on one loopback endpoint."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.listeners: Mapping[str, tuple[str, ...]] = {}
        self.operator = ""

    def inside(self) -> AbstractContextManager[None]:
        return contextlib.nullcontext()

    def robot_flags(self, robot: int, access_control: list[str]) -> list[str]:
        return ["--connect", self.endpoint]

    def routers(self) -> list[tuple[int, str, list[str]]]:
        return []

    def wrap(self, role: str, index: int | None, argv: list[str]) -> list[str]:
        return argv

    def vehicle_args(self, n: int) -> list[str]:
        return []

    def poll(self, elapsed_s: float) -> list[dict[str, Any]]:
        return []

    def remove(self, index: int) -> None:
        pass

    def report(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        pass


class Netns:
    """The lab: a ground host, one host per robot (:class:`netsim.lab.hosts.Lab`) and, for a
    router per group, one host per group router."""

    def __init__(self, spec: HostsSpec, n: int, start: Starter, log: Callable[[str], None],
                 wait_ready: Callable[[Any, Path], bool], protocol: str) -> None:  # fmt: skip
        """``protocol``: the links' (``tls``; ``tcp`` with --insecure-plain-tcp)."""
        groups = spec.groups if spec.topology == "routers" else 0
        self.topology = Topology(
            spec.topology, protocol, GROUND_ADDRESS, tuple(robot_address(i) for i in range(n)),
            tuple(router_address(g) for g in range(groups)),
        )  # fmt: skip
        self.lab = Lab.create(n, log, routers=groups)
        self.spec = spec
        self.events: list[dict[str, Any]] = []
        self.endpoint = self.topology.ground
        self.listeners: Mapping[str, tuple[str, ...]] = self.topology.listeners()
        self.operator = f"ip netns exec {self.lab.ground} "  # the router is in the ground host
        try:
            delayed = {i: spec.impairment_of(i) for i in range(n) if spec.impairment_of(i).delay_ms}
            if delayed:  # the delay daemon first: a queued packet without it is dropped
                links = [f"--link={self.lab.robot(i)}:{imp.delay_ms}:{imp.jitter_ms}"
                         for i, imp in delayed.items()]  # fmt: skip
                ready = self.lab.state_file.with_name(f"{self.lab.prefix}.netem-ready.json")
                daemon = start("netem", None, [sys.executable, "-m", "netsim.lab.netem", *links,
                                               "--ready-file", str(ready)])  # fmt: skip
                self.lab.add_helper(daemon.popen.pid)
                if not wait_ready(daemon, ready):
                    raise OSError(f"the link delay daemon did not start (see {daemon.log_path})")
            for i in range(n):
                imp = spec.impairment_of(i)
                if imp.delay_ms:
                    queue_rules(self.lab.robot(i), ROBOT_DEV)
                shape(self.lab.robot(i), ROBOT_DEV, imp)
                shape(self.lab.ground, self.lab.ground_port(i), imp)
            self.schedule = Schedule(spec.partitions, self.lab.set_link)
            imp_text = f", links {spec.impairment}" if spec.impairment.any else ""
            imp_text += "".join(f", robot {i} {imp}" for i, imp in sorted(spec.robot_links.items()))
        except BaseException:
            self.lab.close()
            raise
        routers = f", {groups} group routers" if groups else ""
        log(f"up: lab {self.lab.prefix}: {n} robot hosts + ground {GROUND_ADDRESS}{routers}, "
            f"topology {spec.topology}{imp_text}")  # fmt: skip

    def inside(self) -> AbstractContextManager[None]:
        """This process's thread in the ground host (netsim.lab.netns.entered): the Zenoh
        runtime's threads, made when its session opens, are born there and stay there, so
        this process is one more client on the ground host, with the ground station's
        certificate, and no address is needed in the machine's own namespace.  Leave it
        before :meth:`close` (the lab's removal kills what runs in the ground host)."""
        return entered(self.lab.ground)

    def robot_flags(self, robot: int, access_control: list[str]) -> list[str]:
        return self.topology.robot_flags(robot, access_control)

    def routers(self) -> list[tuple[int, str, list[str]]]:
        """The group routers: (group, identity, Zenoh flags)."""
        return [(g, group_router_name(g), self.topology.router_flags(g))
                for g in range(len(self.topology.router_addresses))]  # fmt: skip

    def wrap(self, role: str, index: int | None, argv: list[str]) -> list[str]:
        if role == "netem":
            return argv
        if role == "agent" and index is not None:
            return in_ns(self.lab.robot(index), argv)
        if role == "router" and index is not None:  # a group's router, on its own host
            return in_ns(self.lab.router_host(index), argv)
        return in_ns(self.lab.ground, argv)

    def vehicle_args(self, n: int) -> list[str]:
        return ["--netns", ",".join(self.lab.robot(i) for i in range(n))]

    def poll(self, elapsed_s: float) -> list[dict[str, Any]]:
        """The partition events due ``elapsed_s`` after step 0 (``{t_s, event}``; t_s None:
        the run's end), kept for the report."""
        t_s = round(elapsed_s, 3) if elapsed_s != float("inf") else None
        due = [{"t_s": t_s, "event": line} for line in self.schedule.poll(elapsed_s)]
        self.events += due
        return due

    def remove(self, index: int) -> None:
        self.lab.remove_host(index)
        self.events.append({"event": f"robot host {index} removed"})

    def report(self) -> dict[str, Any]:
        links = {str(i): dataclasses.asdict(self.spec.impairment_of(i))
                 for i in range(self.lab.n) if self.spec.impairment_of(i).any}  # fmt: skip
        return {"prefix": self.lab.prefix, "topology": self.topology.kind, "links": links,
                "events": self.events}  # fmt: skip

    def close(self) -> None:
        self.lab.close()
