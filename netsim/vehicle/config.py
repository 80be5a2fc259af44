"""The configuration of one vehicles process: the vehicles it runs, their ports, time mode and
limits (:class:`VehiclesConfig`), and the MAVLink system id of a vehicle index."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

from agent.codec.mission import SWARM_ID
from agent.mavlink.codec import finite
from agent.net.zenoh_config import ZenohOptions
from netsim.vehicle.autopilot import AutopilotOptions

__all__ = ["TimeMode", "VehiclesConfig", "system_id_for"]


class TimeMode(StrEnum):
    """How vehicle time advances (:mod:`netsim.vehicle.emulator`)."""

    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


def system_id_for(index: int) -> int:
    """The MAVLink system id of vehicle ``index``: ``(index % 254) + 1``
    (:mod:`netsim.vehicle.emulator` says why they may repeat)."""
    if index < 0:
        raise ValueError(f"vehicle index must be >= 0, got {index}")
    return index % 254 + 1


@dataclass(frozen=True)
class VehiclesConfig:
    """One vehicles process.  Lengths in metres, local NED."""

    initial_m: tuple[tuple[float, float], ...]  #: (north_m, east_m) of each vehicle run here
    first_index: int = 0  #: vehicle index of ``initial_m[0]``
    host: str = "127.0.0.1"
    base_port: int = 14600  #: vehicle i listens on base_port + i; 0: an ephemeral port each
    ports: tuple[int, ...] | None = None  #: explicit ports, one per vehicle (overrides base)
    time_mode: TimeMode = TimeMode.LOCKSTEP
    period_ms: int = 1000  #: T, lockstep only
    rate_hz: float = 20.0  #: LOCAL_POSITION_NED / truth rate (realtime; lockstep re-sends)
    max_speed_mps: float = 10.0  #: realtime only
    max_accel_mps2: float = 5.0  #: realtime only
    down_m: float = 0.0  #: initial down coordinate of every vehicle
    swarm: str = "default"
    stats_period_s: float = 1.0
    zenoh: ZenohOptions | None = field(default_factory=ZenohOptions)  #: None: no Zenoh
    #: require MAVLink 2 signing: one key for every vehicle here, or one per vehicle (in order)
    signing_keys: tuple[bytes, ...] | None = field(default=None, repr=False)
    autopilot: AutopilotOptions = field(default_factory=AutopilotOptions)
    #: the network lab (netsim.lab): vehicle i's socket is bound inside robot host
    #: ``netns[i - first_index]``, so its MAVLink stays on that host's own loopback
    netns: tuple[str, ...] | None = None
    #: fault injection: (vehicle index, vehicle time in ms) from which that vehicle no longer
    #: moves, though it stays armed, in offboard and reporting (a stuck robot, docs/failures.md)
    freeze: tuple[tuple[int, int], ...] = ()
    #: write the simulated world here as it changes (netsim.vehicle.checkpoint), so that a
    #: restarted process resumes it (``--resume-from``)
    checkpoint: Path | None = None

    def __post_init__(self) -> None:
        if not self.initial_m:
            raise ValueError("no vehicles: give initial positions or a count")
        for i, p in enumerate(self.initial_m):
            if len(p) != 2 or not finite(*p):
                raise ValueError(f"vehicle {self.first_index + i}: bad initial position {p!r}")
        if self.first_index < 0:
            raise ValueError(f"first index must be >= 0, got {self.first_index}")
        if self.ports is not None:
            if len(self.ports) != len(self.initial_m):
                raise ValueError(f"{len(self.ports)} ports for {len(self.initial_m)} vehicles")
            if any(not 0 < p <= 65535 for p in self.ports):
                raise ValueError("ports must be in 1..65535")
            # a port is taken per network namespace: the lab's vehicles, each bound in its
            # robot's (--netns), may have the same ephemeral port (a restart asks for them)
            where = self.netns or ("",) * len(self.ports)
            bound = list(zip(where, self.ports, strict=False))
            duplicates = sorted({p for ns, p in bound if bound.count((ns, p)) > 1})
            if duplicates:
                raise ValueError(f"duplicate vehicle port(s): {duplicates}")
        elif self.base_port != 0 and not (
            self.base_port > 0 and self.base_port + self.first_index + self.count - 1 <= 65535
        ):
            raise ValueError(
                f"base port {self.base_port} + indices up to "
                f"{self.first_index + self.count - 1} leave 1..65535"
            )
        if self.netns is not None and len(self.netns) != len(self.initial_m):
            raise ValueError(f"{len(self.netns)} namespaces for {len(self.initial_m)} vehicles")
        if self.period_ms < 1:
            raise ValueError(f"period must be >= 1 ms, got {self.period_ms}")
        for name in ("rate_hz", "max_speed_mps", "max_accel_mps2", "stats_period_s"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not math.isfinite(self.down_m):
            raise ValueError("down_m must be finite")
        for index, at_ms in self.freeze:
            if not (self.first_index <= index < self.first_index + self.count and at_ms >= 0):
                raise ValueError(f"freeze: no vehicle {index} here, or a negative time")
        if not SWARM_ID.fullmatch(self.swarm):
            raise ValueError(f"swarm id {self.swarm!r}: 1..64 of A-Z a-z 0-9 _ . -")

    @property
    def count(self) -> int:
        """How many vehicles this process runs."""
        return len(self.initial_m)

    def freeze_ms(self, index: int) -> float:
        """The vehicle time (ms) from which vehicle ``index`` is frozen (inf: never)."""
        return min((float(ms) for i, ms in self.freeze if i == index), default=math.inf)

    def port_for(self, index: int) -> int:
        """The UDP port vehicle ``index`` binds (0: ephemeral, chosen by the OS)."""
        local = index - self.first_index
        if self.ports is not None:
            return self.ports[local]
        return 0 if self.base_port == 0 else self.base_port + index
