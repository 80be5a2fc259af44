"""Zenoh topologies of a swarm across hosts: who listens where and connects to whom.

Three, as docs/deploy-hosts.md describes them for real hosts and docs/lab.md measures them:

* ``client`` (the default): every robot is a client of one router at the ground station.
  Robot-to-robot traffic crosses the router: two radio hops.
* ``peer``: every robot is a Zenoh peer that listens on its own address and connects to the
  ground router and to every robot of lower index (a full mesh, N (N - 1) / 2 sessions).  What
  one robot publishes for another goes straight to it, in one hop: the swarm's own traffic
  transits no router.  The ground station's processes stay clients of the ground router, which
  the peers reach as one more node.  A peer takes messages from other peers past any router,
  so each one enforces the access control itself (``--access-control``, the same rules).
* ``routers``: ``G`` routers, one per group of robots (contiguous indices), each on a host
  of its own and connected to the ground router; the group's robots are its clients.  Only the
  router-to-router links cross between groups.  Every router enforces the same rules; a router
  trusts another with everything of the swarm (agent.net.access).

Everything here is pure: endpoints and flags from addresses (netsim.lab.hosts gives the lab's).
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("client", "peer", "routers")
PORT = 7448  #: every listener's, on its own host's address


def group_router_name(group: int) -> str:
    """The identity (certificate common name) of group ``group``'s router."""
    return f"router-g{group}"


def groups_of(n: int, count: int) -> tuple[tuple[int, ...], ...]:
    """Robots ``0..n-1`` in ``count`` groups of contiguous indices, sizes differing by <= 1."""
    if not 1 <= count <= n:
        raise ValueError(f"--groups must be in 1..{n} (the robots), got {count}")
    return tuple(tuple(i for i in range(n) if i * count // n == g) for g in range(count))


@dataclass(frozen=True, slots=True)
class Topology:
    """Who connects to whom, for ``n`` robots at ``robot_addresses``."""

    kind: str
    protocol: str  #: "tls" (or "tcp" with --insecure-plain-tcp)
    ground_address: str  #: the ground router's host
    robot_addresses: tuple[str, ...]
    router_addresses: tuple[str, ...] = ()  #: ``routers``: group g's router host

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"--topology must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if (self.kind == "routers") != bool(self.router_addresses):
            raise ValueError("a router per group needs the routers' hosts, and only it")

    def endpoint(self, address: str) -> str:
        return f"{self.protocol}/{address}:{PORT}"

    @property
    def ground(self) -> str:
        """The ground router's endpoint: the ground station's processes connect there."""
        return self.endpoint(self.ground_address)

    @property
    def groups(self) -> tuple[tuple[int, ...], ...]:
        return groups_of(len(self.robot_addresses), len(self.router_addresses))

    def group_of(self, robot: int) -> int:
        return next(g for g, members in enumerate(self.groups) if robot in members)

    def robot_flags(self, robot: int, access_control: list[str]) -> list[str]:
        """Robot ``robot``'s Zenoh flags (mode, listen, connect); ``access_control``: the
        ``--access-control FILE`` a peer enforces ([] without TLS)."""
        if self.kind == "peer":
            others = [self.endpoint(a) for a in self.robot_addresses[:robot]]
            connect = [f for e in (self.ground, *others) for f in ("--connect", e)]
            return ["--zenoh-mode", "peer", "--listen", self.endpoint(self.robot_addresses[robot]),
                    *connect, *access_control]  # fmt: skip
        if self.kind == "routers":
            return ["--connect", self.endpoint(self.router_addresses[self.group_of(robot)])]
        return ["--connect", self.ground]

    def router_flags(self, group: int) -> list[str]:
        """Group ``group``'s router: it listens on its host and connects to the ground's."""
        return ["--listen", self.endpoint(self.router_addresses[group]), "--connect", self.ground]

    def listeners(self) -> dict[str, tuple[str, ...]]:
        """Identity -> the addresses its certificate must name (a TLS client checks that the
        host it dialled is named by the certificate it is shown)."""
        out: dict[str, tuple[str, ...]] = {"router": (self.ground_address,)}
        out |= {group_router_name(g): (a,) for g, a in enumerate(self.router_addresses)}
        if self.kind == "peer":
            out |= {f"robot{i}": (a,) for i, a in enumerate(self.robot_addresses)}
        return out
