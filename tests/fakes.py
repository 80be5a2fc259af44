"""Fakes of our own interfaces, for unit tests with no Zenoh session, no process, no sleep.

:class:`FakeClock` is an :class:`agent.runtime.clock.Clock` that moves only when told;
:class:`FakeVehicle` is an :class:`agent.runtime.loop.VehicleIO` that reports a set position and
records what the runtime sends it; :class:`RecordingPublishers` is an
:class:`agent.runtime.loop.Publishers` whose publishers record every put.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

from agent.codec.mission import MissionSpec, TimeMode
from agent.core.controller import Method, Mission
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR


@dataclass
class FakeClock:
    """Monotonic and wall-clock time [s], both moved by :meth:`advance`."""

    monotonic_s: float = 1000.0
    wall_s: float = 1_700_000_000.0

    def monotonic(self) -> float:
        return self.monotonic_s

    def time(self) -> float:
        return self.wall_s

    def time_ns(self) -> int:
        return round(self.wall_s * 1e9)

    def advance(self, dt_s: float) -> None:
        self.monotonic_s += dt_s
        self.wall_s += dt_s


@dataclass
class FakeVehicle:
    """The vehicle link's interface: ``pos`` is what it reports; sends are recorded."""

    pos: tuple[float, float, int] | None = (0.0, 0.0, 0)
    last_heard_monotonic: float | None = None
    is_ready: bool = True
    targets: list[tuple[float, float, float, int]] = field(default_factory=list)
    holds: list[int] = field(default_factory=list)  #: hold_here's time_boot_ms, one per call
    control: list[tuple[bool, bool]] = field(default_factory=list)  #: start_control's (arm, keep)

    def poll(self) -> None:
        pass

    def fileno(self) -> int:
        return -1

    def position(self) -> tuple[float, float, int] | None:
        return self.pos

    def down_m(self) -> float | None:
        return -10.0

    def send_target(self, north_m: float, east_m: float, down_m: float, time_boot_ms: int) -> None:
        self.targets.append((north_m, east_m, down_m, time_boot_ms))

    def heartbeat_if_due(self, now_s: float) -> None:
        pass

    def service(self, now_s: float) -> None:
        pass

    def start_control(self, arm: bool, keepalive: bool) -> None:
        self.control.append((arm, keepalive))

    def hold_here(self, time_boot_ms: int) -> tuple[float, float, int] | None:
        self.holds.append(time_boot_ms)
        return self.pos

    def repeat_unanswered(self, now_s: float, period_ms: int) -> bool:
        return False  # it answers every setpoint at once

    def ready(self) -> bool:
        return self.is_ready

    def autopilot_status(self) -> dict[str, object]:
        return {}

    def close(self) -> None:
        pass


@dataclass
class RecordingPublisher:
    key: str
    options: dict[str, object]
    puts: list[tuple[bytes, bytes | None]] = field(default_factory=list)

    def put(self, payload: bytes, *, attachment: bytes | None = None) -> None:
        self.puts.append((payload, attachment))


@dataclass
class RecordingPublishers:
    """Every declared publisher by key (declared twice: an error, the runtime declares once)."""

    by_key: dict[str, RecordingPublisher] = field(default_factory=dict)

    def declare(self, key: str, **options: object) -> RecordingPublisher:
        assert key not in self.by_key, f"{key} declared twice"
        self.by_key[key] = RecordingPublisher(key, options)
        return self.by_key[key]

    def puts(self, key: str) -> list[tuple[bytes, bytes | None]]:
        return self.by_key[key].puts if key in self.by_key else []


@cache  # loading the scenario takes 0.1 s; the spec is frozen
def corridor_spec(
    time_mode: TimeMode = TimeMode.LOCKSTEP,
    n: int = 3,
    period_s: float = 0.1,
    swarm: str = "s1",
    method: Method = Method.PROPOSED,
) -> MissionSpec:
    """The shipped corridor scenario as a mission for ``n`` robots (leader 0)."""
    scenario = load_scenario(SCENARIO_DIR / "corridor.toml")
    mission = Mission(scenario.trajectory, scenario.mission_params(n=n), method, 0)
    return MissionSpec(mission, swarm, time_mode, period_s, 100.0, None)
