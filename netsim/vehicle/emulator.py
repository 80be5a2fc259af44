"""``swarm vehicles``: kinematic vehicles that speak MAVLink 2 over UDP, and publish the truth.

Each vehicle is a MAVLink endpoint of its own: a UDP socket bound (``udpin``) on
``base_port + index`` of ``--host``.  Many vehicles share one process and one ``selectors`` loop;
``--first-index I --count 1`` runs one vehicle per process.  Sockets are bound without
SO_REUSEADDR, so a port already taken (by us or by a pymavlink ``udpin``, which sets it) fails
at start with :class:`PortInUseError` instead of silently sharing the port.

System ids: vehicle index i is MAVLink system ``(i % 254) + 1`` (1..254; 255 stays free for a
ground station), its autopilot is component 1, and its agent joins as component 191 of the same
system.  Beyond 254 vehicles the system ids repeat; that is harmless because addressing is per
link: every vehicle has its own UDP port, and its agent talks to that port only, so two vehicles
with the same system id never share a link.  (A ground station that wants to see several vehicles
on one link would need unique ids; that is not how this swarm is wired.)

Each vehicle answers whoever sent it a valid MAVLink message (up to :data:`MAX_PEERS`, forgotten
after :data:`PEER_TIMEOUT_S` of silence), so an agent must speak first: its HEARTBEAT does it.

Each vehicle has an autopilot (:mod:`netsim.vehicle.autopilot`: PX4 by default, ``--autopilot
ardupilot``): it boots disarmed in hold and follows setpoints only once armed and in offboard
(GUIDED), answers COMMAND_LONG with COMMAND_ACK, and holds then lands when the setpoints stop.
Setpoints that come before that are remembered, not followed, and in lockstep they do not
advance the vehicle's time.  The failsafe's clock is wall-clock ms in realtime and, in lockstep,
the emulated time: k*T of the latest step any vehicle of this process was sent, so a paused
lockstep swarm never trips it, and a vehicle whose agent stopped while the others go on does.

Time modes (:class:`TimeMode`):

* **lockstep**: a setpoint carrying ``time_boot_ms = k*T_ms`` puts the vehicle exactly on the
  target (the float32 values as received: Assumption 5), its time becomes ``(k+1)*T_ms``, and it
  at once answers LOCAL_POSITION_NED at ``(k+1)*T_ms`` and publishes the truth at stamp k+1.
  A setpoint older than the vehicle's time is stale: it only re-sends the current position.
  Before its first setpoint a vehicle re-sends LOCAL_POSITION_NED at ``time_boot_ms = 0`` and
  truth at stamp 0 at the telemetry rate (so late agents and a late relay get them); after it,
  the current position goes out again with every HEARTBEAT (1 Hz), which heals a lost datagram.
* **realtime**: every vehicle moves continuously toward its latest setpoint, with speed at most
  ``max_speed_mps`` and acceleration at most ``max_accel_mps2`` (:func:`kinematic_step`);
  ``time_boot_ms`` is wall-clock milliseconds since the emulator started; LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT and ATTITUDE (one datagram) and truth (stamp = time_boot_ms) go out at
  ``rate_hz``.

Bad input (random bytes, truncated frames, unknown or unexpected messages, setpoints with NaN,
another frame or no position) is dropped and counted, never fatal.  With ``--signing-key FILE``
every vehicle signs what it sends (MAVLink 2 signing, :mod:`agent.mavlink.signing`) and rejects
unsigned and wrongly signed frames, counting them (``unsigned``, ``bad_signature``); its own
timestamps start from the wall clock (it keeps no state file).  The counters are logged on
exit and published as JSON on ``.../vehicles/stats`` every second.  Liveliness tokens
``.../alive/vehicle/<i>`` say which vehicles are up.  SIGINT/SIGTERM stop it cleanly.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import logging
import math
import os
import re
import selectors
import signal
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from types import FrameType

import numpy as np

from agent.codec.truth import TruthItem, encode_truth
from agent.mavlink.codec import (
    AUTOPILOT_COMPONENT,
    POSITION_IGNORE_BITS,
    TRANSIENT_ERRNOS,
    UINT32_MAX,
    DatagramCodec,
    finite,
    pending_datagrams,
)
from agent.mavlink.setup import mavlink
from agent.mavlink.signing import Signing, SigningError, load_key
from agent.net import topics
from agent.net.zenoh_config import ZenohOptions, add_zenoh_args, open_session, options_from_args
from netsim.vehicle.autopilot import (
    GEODETIC_ORIGIN,
    Autopilot,
    AutopilotCounters,
    AutopilotOptions,
    add_autopilot_arguments,
    autopilot_options_from_args,
    home_message,
    ping_reply,
    position_messages,
    total_counters,
)

__all__ = [
    "PortInUseError",
    "TimeMode",
    "VehicleEmulator",
    "VehiclesConfig",
    "add_arguments",
    "config_from_args",
    "kinematic_step",
    "main",
    "run",
    "system_id_for",
]

HEARTBEAT_PERIOD_S = 1.0
MAX_PEERS = 8  #: addresses a vehicle answers at once (agent, ground stations)
PEER_TIMEOUT_S = 10.0  #: a peer silent this long is no longer sent to
MAX_SUBSTEP_S = 0.01  #: realtime integration step at most this long
_READS_PER_ROUND = 64  #: datagrams read from one socket before serving the others

#: the swarm ids the Zenoh keys allow (the same rule as the mission's)
_SWARM_ID = re.compile(r"[A-Za-z0-9_.-]{1,64}")

_log = logging.getLogger(__name__)

Log = Callable[[str], None]
Publish = Callable[[bytes], None]


class TimeMode(StrEnum):
    """How vehicle time advances (module docstring)."""

    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


class PortInUseError(OSError):
    """A vehicle's UDP port is taken (by another vehicle, here or in another process)."""


def system_id_for(index: int) -> int:
    """The MAVLink system id of vehicle ``index``: ``(index % 254) + 1`` (module docstring)."""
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
    signing_key: bytes | None = field(default=None, repr=False)  #: require MAVLink 2 signing
    autopilot: AutopilotOptions = field(default_factory=AutopilotOptions)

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
            duplicates = sorted({p for p in self.ports if self.ports.count(p) > 1})
            if duplicates:
                raise ValueError(f"duplicate vehicle port(s): {duplicates}")
        elif self.base_port != 0 and not (
            self.base_port > 0 and self.base_port + self.first_index + self.count - 1 <= 65535
        ):
            raise ValueError(
                f"base port {self.base_port} + indices up to "
                f"{self.first_index + self.count - 1} leave 1..65535"
            )
        if self.period_ms < 1:
            raise ValueError(f"period must be >= 1 ms, got {self.period_ms}")
        for name in ("rate_hz", "max_speed_mps", "max_accel_mps2", "stats_period_s"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not math.isfinite(self.down_m):
            raise ValueError("down_m must be finite")
        if not _SWARM_ID.fullmatch(self.swarm):
            raise ValueError(f"swarm id {self.swarm!r}: 1..64 of A-Z a-z 0-9 _ . -")

    @property
    def count(self) -> int:
        """How many vehicles this process runs."""
        return len(self.initial_m)

    def port_for(self, index: int) -> int:
        """The UDP port vehicle ``index`` binds (0: ephemeral, chosen by the OS)."""
        local = index - self.first_index
        if self.ports is not None:
            return self.ports[local]
        return 0 if self.base_port == 0 else self.base_port + index


# --- kinematics --------------------------------------------------------------------------------


def kinematic_step(
    position: np.ndarray,
    velocity: np.ndarray,
    target: np.ndarray,
    dt_s: float,
    max_speed_mps: float,
    max_accel_mps2: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One explicit step of speed- and acceleration-limited motion toward ``target``.

    Arrays are (N, 3) [m, m/s].  The desired velocity points at the target with speed
    ``min(v_max, sqrt(2 a_max d), d / dt)`` (cruise, brake in time, do not jump past it); the
    velocity moves toward it by at most ``a_max dt``.  The new velocity lies between the old one
    and the desired one, so ``|v| <= v_max`` and ``|dv| <= a_max dt`` hold exactly, every step.
    Returns (new position, new velocity).
    """
    error = target - position
    dist = np.linalg.norm(error, axis=1, keepdims=True)
    speed = np.minimum(np.minimum(max_speed_mps, np.sqrt(2.0 * max_accel_mps2 * dist)), dist / dt_s)
    with np.errstate(invalid="ignore", divide="ignore"):
        desired = np.where(dist > 0.0, error / dist * speed, 0.0)
    dv = desired - velocity
    dv_norm = np.linalg.norm(dv, axis=1, keepdims=True)
    max_dv = max_accel_mps2 * dt_s
    with np.errstate(invalid="ignore", divide="ignore"):
        dv = np.where(dv_norm > max_dv, dv / dv_norm * max_dv, dv)
    new_velocity = velocity + dv
    return position + new_velocity * dt_s, new_velocity


# --- the emulator ------------------------------------------------------------------------------


@dataclass(slots=True)
class VehicleStats:
    """Counters of one vehicle."""

    datagrams: int = 0  #: datagrams received
    setpoints: int = 0  #: setpoints accepted
    stale: int = 0  #: lockstep setpoints older than the vehicle's time (answered, not applied)
    malformed: int = 0  #: bytes that are not MAVLink: garbage, bad CRC, truncated, unknown id
    invalid: int = 0  #: setpoints with NaN/inf, another frame, or no position in the type_mask
    unexpected: int = 0  #: valid MAVLink of a type a vehicle does not take, or not for it
    unsigned: int = 0  #: signing required: frames without a signature (rejected)
    bad_signature: int = 0  #: signing required: wrong key or replayed timestamp (rejected)
    ignored: int = 0  #: setpoints while not armed and in offboard: remembered, not followed
    sent: int = 0  #: datagrams sent
    send_failed: int = 0  #: datagrams the socket refused (buffer full)

    @property
    def dropped(self) -> int:
        """Everything received and thrown away."""
        return self.malformed + self.invalid + self.unexpected + self.unsigned + self.bad_signature

    def as_dict(self) -> dict[str, int]:
        """The counters by name, with ``dropped``."""
        out = {name: getattr(self, name) for name in self.__slots__}
        out["dropped"] = self.dropped
        return out


class _Vehicle:
    """One emulated vehicle: its socket, its state, its peers."""

    __slots__ = ("autopilot", "codec", "following", "home", "index", "peers", "slot", "sock",
                 "started", "stats", "time_ms")  # fmt: skip

    def __init__(
        self,
        index: int,
        slot: int,
        sock: socket.socket,
        autopilot: Autopilot,
        signing_key: bytes | None = None,
    ) -> None:
        self.index = index
        self.slot = slot  #: row in the emulator's state arrays
        self.sock = sock
        signing = None if signing_key is None else Signing(signing_key)
        self.codec = DatagramCodec(system_id_for(index), AUTOPILOT_COMPONENT, signing)
        self.time_ms = 0  #: lockstep: the vehicle's own time
        self.started = False  #: has had a setpoint
        self.peers: dict[tuple[str, int], float] = {}  #: address -> when last heard
        self.stats = VehicleStats()
        self.autopilot = autopilot
        self.following = autopilot.following  #: what the last sync saw
        self.home: mavlink.MAVLink_message | None = None  #: HOME_POSITION (where it booted)


class VehicleEmulator:
    """All the vehicles of one process, served from one selector loop (:meth:`run`).

    Construction binds every socket (raising :class:`PortInUseError` on a taken port); nothing
    is sent until :meth:`run`.  :meth:`stop` may be called from another thread or a signal
    handler.  ``publish_truth`` / ``publish_stats`` receive encoded payloads (truth:
    :mod:`agent.codec.truth`; stats: JSON); they run on the loop's thread.
    """

    def __init__(
        self,
        config: VehiclesConfig,
        *,
        publish_truth: Publish | None = None,
        publish_stats: Publish | None = None,
        clock: Callable[[], float] = time.monotonic,
        log: Log | None = None,
    ) -> None:
        self.config = config
        self._publish_truth = publish_truth
        self._publish_stats = publish_stats
        self._clock = clock
        self._log = log or _log.info
        n = config.count
        self._pos = np.zeros((n, 3))
        self._pos[:, 0:2] = np.asarray(config.initial_m, dtype=float)
        self._pos[:, 2] = config.down_m
        self._vel = np.zeros((n, 3))
        self._target = self._pos.copy()
        self._selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._stopping = False
        self._closed = False
        self._truth_batch: dict[int, list[TruthItem]] = {}
        self.vehicles: list[_Vehicle] = []
        try:
            for slot in range(n):
                index = config.first_index + slot
                sock = self._bind(index)
                step_ms = config.period_ms if config.time_mode is TimeMode.LOCKSTEP else 0
                autopilot = Autopilot(config.autopilot.config_for(index, step_ms))
                autopilot.has_estimate = config.autopilot.estimate_delay_s == 0
                vehicle = _Vehicle(index, slot, sock, autopilot, config.signing_key)
                vehicle.home = home_message(GEODETIC_ORIGIN, tuple(self._pos[slot]))
                self.vehicles.append(vehicle)
                self._selector.register(sock, selectors.EVENT_READ, vehicle)
        except BaseException:
            self.close()
            raise
        self._start_s = self._clock()
        self._sim_ms = 0  #: realtime: the time the state arrays are at
        self._lockstep_ms = 0  #: lockstep: the latest step time any vehicle here was sent

    def _bind(self, index: int) -> socket.socket:
        port = self.config.port_for(index)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # no SO_REUSEADDR, deliberately
        try:
            sock.bind((self.config.host, port))
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(
                    errno.EADDRINUSE,
                    f"vehicle {index}: UDP {self.config.host}:{port} is already in use "
                    "(another vehicle or MAVLink program is bound to it)",
                ) from None
            raise OSError(
                exc.errno, f"vehicle {index}: cannot bind UDP {self.config.host}:{port}: {exc}"
            ) from None
        sock.setblocking(False)
        return sock

    # --- what tests and the CLI look at ---------------------------------------------------

    @property
    def ports(self) -> list[int]:
        """The UDP port of each vehicle, in index order (the real ones, when ephemeral)."""
        return [v.sock.getsockname()[1] for v in self.vehicles]

    def positions(self) -> list[tuple[float, float, float]]:
        """(north_m, east_m, down_m) of each vehicle now, in index order."""
        return [(float(n), float(e), float(d)) for n, e, d in self._pos]

    def set_outputs(self, publish_truth: Publish | None, publish_stats: Publish | None) -> None:
        """Where truth and stats payloads go (before :meth:`run`)."""
        self._publish_truth = publish_truth
        self._publish_stats = publish_stats

    def totals(self) -> VehicleStats:
        """The counters summed over all vehicles."""
        total = VehicleStats()
        for v in self.vehicles:
            for name in VehicleStats.__slots__:
                setattr(total, name, getattr(total, name) + getattr(v.stats, name))
        return total

    def autopilot_totals(self) -> AutopilotCounters:
        """The autopilots' counters (commands, refusals, failsafes) summed over all vehicles."""
        return total_counters(v.autopilot for v in self.vehicles)

    def stats_json(self) -> bytes:
        """The JSON published on ``.../vehicles/stats``: totals, and the vehicles that
        dropped anything."""
        doc = {
            "pid": os.getpid(),
            "first_index": self.config.first_index,
            "count": self.config.count,
            "time_mode": str(self.config.time_mode),
            "uptime_s": round(self._clock() - self._start_s, 3),
            "totals": self.totals().as_dict(),
            "autopilot": self.autopilot_totals().as_dict(),
            "dropped_by_vehicle": {
                str(v.index): v.stats.dropped for v in self.vehicles if v.stats.dropped
            },
        }
        return topics.VEHICLE_STATS.encode(doc)

    # --- the loop -------------------------------------------------------------------------

    def stop(self) -> None:
        """Make :meth:`run` return soon.  Safe from other threads and signal handlers."""
        self._stopping = True
        with contextlib.suppress(OSError):  # full (already woken) or closed
            self._wake_w.send(b"x")

    def run(self) -> None:
        """Serve until :meth:`stop`.  Sends the first HEARTBEATs and positions at once."""
        cfg = self.config
        tick_s = 1.0 / cfg.rate_hz
        now = self._clock()
        next_tick = now
        next_heartbeat = now
        next_stats = now + cfg.stats_period_s
        while not self._stopping:
            timeout = max(0.0, min(next_tick, next_heartbeat, next_stats) - self._clock())
            for key, _ in self._selector.select(timeout):
                if key.data is None:
                    self._drain_wake()
                else:
                    self._read(key.data)
            now = self._clock()
            if now >= next_heartbeat:
                self._heartbeats(now)
                next_heartbeat = _next_time(next_heartbeat, HEARTBEAT_PERIOD_S, now)
            if now >= next_tick:
                self._tick(now)
                next_tick = _next_time(next_tick, tick_s, now)
            self._flush_truth()
            if now >= next_stats:
                self._emit(self._publish_stats, self.stats_json())
                next_stats = _next_time(next_stats, cfg.stats_period_s, now)

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass

    def _read(self, vehicle: _Vehicle) -> None:
        for data, addr in pending_datagrams(vehicle.sock, _READS_PER_ROUND):
            self._handle(vehicle, data, addr)

    def _handle(self, vehicle: _Vehicle, data: bytes, addr: tuple[str, int]) -> None:
        stats = vehicle.stats
        stats.datagrams += 1
        result = vehicle.codec.parse(data)
        stats.malformed += result.errors
        stats.unsigned += result.unsigned
        stats.bad_signature += result.bad_signature
        for msg in result.messages:
            kind = msg.get_msgId()
            if kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                self._add_peer(vehicle, addr)
            elif kind in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_SET_MODE):
                if msg.target_system not in (0, vehicle.codec.system_id) or getattr(
                    msg, "target_component", AUTOPILOT_COMPONENT
                ) not in (0, AUTOPILOT_COMPONENT):
                    stats.unexpected += 1
                else:
                    self._add_peer(vehicle, addr)
                    self._command(vehicle, msg, addr)
            elif kind == mavlink.MAVLINK_MSG_ID_PING and (reply := ping_reply(msg)) is not None:
                self._send(vehicle, vehicle.codec.encode(reply), only_to=addr)
            elif kind == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                if msg.target_system not in (0, vehicle.codec.system_id) or (
                    msg.target_component not in (0, AUTOPILOT_COMPONENT)
                ):
                    stats.unexpected += 1
                elif (
                    msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED
                    or msg.type_mask & POSITION_IGNORE_BITS
                    or not finite(msg.x, msg.y, msg.z)
                ):
                    stats.invalid += 1
                else:
                    self._add_peer(vehicle, addr)
                    self._setpoint(vehicle, msg, addr)
            else:
                stats.unexpected += 1

    def _add_peer(self, vehicle: _Vehicle, addr: tuple[str, int]) -> None:
        """Remember who spoke; greet a newcomer at once with a HEARTBEAT and the position."""
        peers = vehicle.peers
        new = addr not in peers
        peers[addr] = self._clock()
        if len(peers) > MAX_PEERS:
            del peers[min(peers, key=peers.__getitem__)]
        if new:
            self._send(vehicle, self._heartbeat_frame(vehicle), only_to=addr)
            self._send_position(vehicle, only_to=addr, full=True)

    def _command(self, vehicle: _Vehicle, msg: mavlink.MAVLink_message, addr: tuple) -> None:
        """COMMAND_LONG / SET_MODE: the autopilot answers the sender (netsim.vehicle.autopilot)."""
        now_ms = self._autopilot_ms()
        down = float(self._pos[vehicle.slot, 2])
        replies = vehicle.autopilot.handle(now_ms, msg, down, vehicle.home)
        self._send(vehicle, b"".join(vehicle.codec.encode(m) for m in replies), only_to=addr)
        self._sync(vehicle, now_ms)

    def _autopilot_ms(self) -> int:
        """The autopilots' clock: wall-clock ms in realtime; in lockstep the emulated time,
        k*T of the latest step any vehicle of this process was sent (docstring)."""
        if self.config.time_mode is TimeMode.REALTIME:
            return int((self._clock() - self._start_s) * 1000.0)
        return self._lockstep_ms

    def _sync(self, vehicle: _Vehicle, now_ms: int) -> None:
        """Apply the autopilot's state to the motion: follow the setpoint in offboard, stop
        where it is otherwise, descend while landing; send what it has to say."""
        ap, slot = vehicle.autopilot, vehicle.slot
        down = ap.land_down_m(now_ms)  # before update(): the touch-down round puts it on 0
        if down is not None:
            self._pos[slot, 2] = self._target[slot, 2] = down
            self._vel[slot, 2] = 0.0
        texts = ap.update(now_ms, float(self._pos[slot, 2]))
        if texts:
            self._send(vehicle, b"".join(vehicle.codec.encode(m) for m in texts))
        if ap.following != vehicle.following:
            vehicle.following = ap.following
            if ap.following and ap.target is not None:
                self._target[slot] = ap.target
            else:  # hold (or disarmed): stop here
                self._target[slot] = self._pos[slot]

    def _setpoint(self, vehicle: _Vehicle, msg: mavlink.MAVLink_message, addr: tuple) -> None:
        cfg = self.config
        target = (float(msg.x), float(msg.y), float(msg.z))  # float32 values, exactly
        lockstep = cfg.time_mode is TimeMode.LOCKSTEP
        stamp = max(msg.time_boot_ms, vehicle.autopilot.last_setpoint_ms or 0)
        if not vehicle.autopilot.on_setpoint(stamp if lockstep else self._autopilot_ms(), target):
            vehicle.stats.ignored += 1  # not armed or not in offboard: remembered, not followed
            return
        if not lockstep:
            self._target[vehicle.slot] = target
            vehicle.started = True
            vehicle.stats.setpoints += 1
            return
        if msg.time_boot_ms < vehicle.time_ms:  # a repeat or a late one: say where we are
            vehicle.stats.stale += 1
            self._send_position(vehicle, only_to=addr)
            return
        step = msg.time_boot_ms // cfg.period_ms + 1  # the step the vehicle is now at
        if step * cfg.period_ms > UINT32_MAX:
            vehicle.stats.invalid += 1
            return
        vehicle.stats.setpoints += 1
        slot = vehicle.slot
        new = np.asarray(target)
        self._vel[slot] = (new - self._pos[slot]) / (cfg.period_ms / 1000.0)  # mean over T
        self._pos[slot] = new
        self._target[slot] = new
        vehicle.time_ms = step * cfg.period_ms
        self._lockstep_ms = max(self._lockstep_ms, msg.time_boot_ms)
        vehicle.started = True
        self._send_position(vehicle)
        self._truth_batch.setdefault(step, []).append((vehicle.index, target[0], target[1]))

    def _tick(self, now: float) -> None:
        if now - self._start_s >= self.config.autopilot.estimate_delay_s:
            for vehicle in self.vehicles:
                vehicle.autopilot.has_estimate = True
        if self.config.time_mode is TimeMode.REALTIME:
            self._integrate(now)
            for vehicle in self.vehicles:
                self._sync(vehicle, self._sim_ms)
                self._send_position(vehicle, full=True)
            items = [(v.index, *self._north_east(v.slot)) for v in self.vehicles]
            self._emit(self._publish_truth, encode_truth(self._sim_ms, items))
        else:
            for vehicle in self.vehicles:
                self._sync(vehicle, self._lockstep_ms)
            waiting = [v for v in self.vehicles if not v.started]
            for vehicle in waiting:
                self._send_position(vehicle)
            if waiting:
                items = [(v.index, *self._north_east(v.slot)) for v in waiting]
                self._emit(self._publish_truth, encode_truth(0, items))

    def _integrate(self, now: float) -> None:
        """Advance the realtime state to the millisecond clock (so positions and
        time_boot_ms agree exactly)."""
        cfg = self.config
        target_ms = int((now - self._start_s) * 1000.0)
        while self._sim_ms < target_ms:
            dt_ms = min(target_ms - self._sim_ms, round(MAX_SUBSTEP_S * 1000))
            self._pos, self._vel = kinematic_step(
                self._pos,
                self._vel,
                self._target,
                dt_ms / 1000.0,
                cfg.max_speed_mps,
                cfg.max_accel_mps2,
            )
            self._sim_ms += dt_ms

    def _heartbeats(self, now: float) -> None:
        lockstep = self.config.time_mode is TimeMode.LOCKSTEP
        for vehicle in self.vehicles:
            stale = [a for a, seen in vehicle.peers.items() if now - seen > PEER_TIMEOUT_S]
            for addr in stale:
                del vehicle.peers[addr]
            if vehicle.peers:
                self._send(vehicle, self._heartbeat_frame(vehicle))
            if lockstep and vehicle.started:
                self._send_position(vehicle, full=True)

    def _heartbeat_frame(self, vehicle: _Vehicle) -> bytes:
        """The 1 Hz datagram: HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, HOME_POSITION and the
        POSITION_TARGET_LOCAL_NED echo (one datagram: several frames)."""
        ap = vehicle.autopilot
        msgs = [ap.heartbeat_message(), ap.sys_status_message(), ap.extended_sys_state_message()]
        if vehicle.home is not None and ap.has_estimate:
            msgs.append(vehicle.home)
        echo = ap.position_target_message(self._vehicle_ms(vehicle))
        if echo is not None:
            msgs.append(echo)
        return b"".join(vehicle.codec.encode(m) for m in msgs)

    def _vehicle_ms(self, vehicle: _Vehicle) -> int:
        return vehicle.time_ms if self.config.time_mode is TimeMode.LOCKSTEP else self._sim_ms

    def _north_east(self, slot: int) -> tuple[float, float]:
        return float(self._pos[slot, 0]), float(self._pos[slot, 1])

    def _send_position(
        self, vehicle: _Vehicle, only_to: tuple | None = None, full: bool = False
    ) -> None:
        """LOCAL_POSITION_NED (the lockstep answer: nothing else, to keep steps cheap), or with
        ``full`` also GLOBAL_POSITION_INT and ATTITUDE.  Nothing without a position estimate."""
        if (not vehicle.peers and only_to is None) or not vehicle.autopilot.has_estimate:
            return
        slot = vehicle.slot
        p = (float(self._pos[slot, 0]), float(self._pos[slot, 1]), float(self._pos[slot, 2]))
        v = (float(self._vel[slot, 0]), float(self._vel[slot, 1]), float(self._vel[slot, 2]))
        msgs = position_messages(self._vehicle_ms(vehicle), p, v, GEODETIC_ORIGIN, full)
        frames = [vehicle.codec.encode(m) for m in msgs]
        self._send(vehicle, b"".join(frames), only_to)

    def _send(self, vehicle: _Vehicle, frame: bytes, only_to: tuple | None = None) -> None:
        for addr in [only_to] if only_to is not None else list(vehicle.peers):
            try:
                vehicle.sock.sendto(frame, addr)
                vehicle.stats.sent += 1
            except (BlockingIOError, InterruptedError):
                vehicle.stats.send_failed += 1
            except OSError as exc:
                if exc.errno not in TRANSIENT_ERRNOS:
                    raise

    def _flush_truth(self) -> None:
        if not self._truth_batch:
            return
        batch, self._truth_batch = self._truth_batch, {}
        for step in sorted(batch):
            self._emit(self._publish_truth, encode_truth(step, batch[step]))

    def _emit(self, publish: Publish | None, payload: bytes) -> None:
        if publish is not None:
            publish(payload)

    def close(self) -> None:
        """Close every socket (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for vehicle in self.vehicles:
            vehicle.sock.close()
        self._selector.close()
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> VehicleEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _next_time(scheduled: float, period: float, now: float) -> float:
    """The next deadline after ``scheduled``; skips ahead rather than bursting when late."""
    scheduled += period
    return scheduled if scheduled > now else now + period


# --- process -----------------------------------------------------------------------------------


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit code 2."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``swarm vehicles`` (also Zenoh's, from :func:`add_zenoh_args`)."""
    g = parser.add_argument_group("vehicles")
    g.add_argument(
        "--positions",
        metavar="FILE|JSON",
        help="initial [north_m, east_m] of every vehicle of the swarm, as a JSON list indexed "
        "by vehicle index (a file, or the JSON itself)",
    )
    g.add_argument("--count", type=int, help="vehicles in this process (default: the rest)")
    g.add_argument("--first-index", type=int, default=0, help="index of the first vehicle here")
    g.add_argument("--host", default="127.0.0.1", help="address the vehicles listen on")
    g.add_argument(
        "--base-port",
        type=int,
        default=14600,
        help="vehicle i listens on BASE+i (default 14600; 0: ephemeral ports, logged)",
    )
    g.add_argument("--ports", help="explicit comma-separated ports, one per vehicle here")
    mode = g.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        dest="time_mode",
        action="store_const",
        const=TimeMode.LOCKSTEP,
        help="setpoint for step k -> at target at k+1",
    )
    mode.add_argument("--realtime", dest="time_mode", action="store_const",
                      const=TimeMode.REALTIME, help="integrate on the wall clock")  # fmt: skip
    parser.set_defaults(time_mode=TimeMode.LOCKSTEP)
    g.add_argument("--period-s", type=float, default=1.0, help="lockstep step T [s] (1.0)")
    g.add_argument(
        "--rate-hz", type=float, default=20.0, help="LOCAL_POSITION_NED and truth rate (20)"
    )
    g.add_argument("--max-speed-mps", type=float, default=10.0, help="realtime speed limit")
    g.add_argument("--max-accel-mps2", type=float, default=5.0, help="realtime accel limit")
    g.add_argument("--down-m", type=float, default=0.0, help="initial down coordinate [m]")
    g.add_argument("--swarm", default="default", help="swarm id <s> in the Zenoh keys")
    g.add_argument("--stats-period-s", type=float, default=1.0)
    g.add_argument("--no-zenoh", action="store_true", help="MAVLink only: no truth, no stats")
    g.add_argument(
        "--signing-key",
        metavar="FILE",
        help="require MAVLink 2 signing with the key in FILE (64 hex digits or 32 raw bytes, "
        "mode 0600); unsigned and wrongly signed frames are rejected and counted",
    )
    add_autopilot_arguments(parser)
    add_zenoh_args(parser)


def _load_positions(text: str) -> list[tuple[float, float]]:
    source = text.strip()
    if not source.startswith("["):
        try:
            source = Path(text).read_text()
        except OSError as exc:
            raise UsageError(f"--positions {text}: {exc.strerror or exc}") from None
    try:
        raw = json.loads(source)
    except json.JSONDecodeError as exc:
        raise UsageError(f"--positions: not JSON: {exc}") from None
    if not isinstance(raw, list):
        raise UsageError("--positions: expected a JSON list of [north_m, east_m]")
    out = []
    for i, p in enumerate(raw):
        ok = isinstance(p, list) and len(p) == 2
        ok = ok and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
        if not ok or not finite(*p):
            raise UsageError(f"--positions: entry {i} is not [north_m, east_m]: {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


def config_from_args(args: argparse.Namespace) -> VehiclesConfig:
    """The :class:`VehiclesConfig` of parsed flags.  Raises UsageError on bad input."""
    first = args.first_index
    if first < 0:
        raise UsageError(f"--first-index must be >= 0, got {first}")
    if args.positions is not None:
        everyone = _load_positions(args.positions)
        count = args.count if args.count is not None else len(everyone) - first
        if count < 1 or first + count > len(everyone):
            raise UsageError(
                f"--positions has {len(everyone)} vehicles; cannot run {count} from index {first}"
            )
        initial = tuple(everyone[first : first + count])
    elif args.count is not None and args.count >= 1:
        initial = ((0.0, 0.0),) * args.count
    else:
        raise UsageError("give --positions, or --count >= 1 (all vehicles at the origin)")
    ports = None
    if args.ports:
        try:
            ports = tuple(int(p) for p in args.ports.split(",") if p.strip())
        except ValueError:
            raise UsageError(f"--ports: not a list of integers: {args.ports!r}") from None
    signing_key = None
    if args.signing_key is not None:
        try:
            signing_key = load_key(args.signing_key)
        except SigningError as exc:
            raise UsageError(str(exc)) from None
    period_ms = args.period_s * 1000.0
    if (
        not (math.isfinite(period_ms) and period_ms >= 1)
        or abs(period_ms - round(period_ms)) > 1e-6
    ):
        raise UsageError(f"--period-s must be a whole number of milliseconds, got {args.period_s}")
    try:
        return VehiclesConfig(
            initial_m=initial,
            first_index=first,
            host=args.host,
            base_port=args.base_port,
            ports=ports,
            time_mode=args.time_mode,
            period_ms=round(period_ms),
            rate_hz=args.rate_hz,
            max_speed_mps=args.max_speed_mps,
            max_accel_mps2=args.max_accel_mps2,
            down_m=args.down_m,
            swarm=args.swarm,
            stats_period_s=args.stats_period_s,
            zenoh=None if args.no_zenoh else options_from_args(args),
            signing_key=signing_key,
            autopilot=autopilot_options_from_args(args),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


class _Shutdown(Exception):
    """SIGINT/SIGTERM arrived before the loop was running."""


def _zenoh_put(put: Callable[[bytes], object], what: str, say: Log) -> Publish:
    """A publish callable that logs (once) instead of raising when Zenoh refuses a put."""
    import zenoh

    failed = False

    def publish(payload: bytes) -> None:
        nonlocal failed
        try:
            put(payload)
        except zenoh.ZError as exc:
            if not failed:
                say(f"zenoh: cannot publish {what}: {exc}")
                failed = True

    return publish


def run(config: VehiclesConfig, log: Log | None = None) -> int:
    """Run the vehicles until SIGINT/SIGTERM (must be called from the main thread).

    Returns the exit code: 0 after a clean stop, 2 when a socket cannot be bound (a port is
    taken).  Logs one ``ready`` line, with the ports, once the sockets are bound and Zenoh is
    connected, and the counters on exit."""
    say = log or _log.info
    try:
        emulator = VehicleEmulator(config, log=say)
    except OSError as exc:  # a taken port, an address this host does not have
        say(f"error: {exc.strerror or exc}")
        return 2
    phase = "starting"  # -> "running" -> "done"

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if phase == "running":
            emulator.stop()
        elif phase == "starting":
            raise _Shutdown

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    tokens = []
    try:
        if config.zenoh is not None:
            import zenoh  # here, so that --no-zenoh never needs a router

            session = open_session(config.zenoh, say)
            truth_pub = session.declare_publisher(
                topics.truth(config.swarm),
                congestion_control=zenoh.CongestionControl.BLOCK
                if config.time_mode is TimeMode.LOCKSTEP  # the relay gates on every sample
                else zenoh.CongestionControl.DROP,  # realtime: the next sample supersedes it
            )
            stats_pub = session.declare_publisher(
                topics.vehicle_stats(config.swarm),
                congestion_control=zenoh.CongestionControl.DROP,
            )
            emulator.set_outputs(
                publish_truth=_zenoh_put(truth_pub.put, "truth", say),
                publish_stats=_zenoh_put(stats_pub.put, "stats", say),
            )
            tokens = [
                session.liveliness().declare_token(topics.alive(config.swarm, "vehicle", v.index))
                for v in emulator.vehicles
            ]
        mode = (
            f"lockstep T={config.period_ms} ms"
            if config.time_mode is TimeMode.LOCKSTEP
            else f"realtime v_max={config.max_speed_mps} m/s a_max={config.max_accel_mps2} m/s^2"
        )
        phase = "running"
        say(
            f"ready: {config.count} vehicle(s) {config.first_index}.."
            f"{config.first_index + config.count - 1}, {mode}, {config.rate_hz:g} Hz, "
            f"udp {config.host} ports={json.dumps(emulator.ports)}"
            + (", signing required" if config.signing_key is not None else "")
        )
        emulator.run()
    except _Shutdown:
        pass
    finally:
        phase = "done"
        for s, handler in previous.items():
            signal.signal(s, handler)
        counts = {**emulator.totals().as_dict(), "autopilot": emulator.autopilot_totals().as_dict()}
        say(f"stopped: {json.dumps(counts, separators=(',', ':'))}")
        for token in tokens:
            token.undeclare()
        if session is not None:
            session.close()
        emulator.close()
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]  # one line, exit 2
        raise UsageError(message)


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm vehicles``: parse flags, run, return the exit code (2 on bad input)."""
    parser = _Parser(prog="swarm vehicles", description=__doc__.splitlines()[0])
    add_arguments(parser)
    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr, format="%(asctime)s vehicles: %(message)s"
    )
    try:
        args = parser.parse_args(argv)
        config = config_from_args(args)
    except UsageError as exc:
        sys.stderr.write(f"swarm vehicles: {exc}\n")
        return 2
    return run(config)


if __name__ == "__main__":
    sys.exit(main())
