"""The vehicle emulator: kinematic vehicles that speak MAVLink 2 over UDP, and their truth.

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
advance the vehicle's time.  The failsafe's clock is wall-clock ms in realtime (less the time
this process stood still, :data:`STALL_S`: a machine stall is not a lost stream) and, in lockstep,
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
timestamps start from the wall clock (it keeps no state file).

With a checkpoint file (``--checkpoint``) the state of the simulated world is written as it
changes, and an emulator constructed with ``resume`` starts from one
(:mod:`netsim.vehicle.checkpoint` says when and why): a restarted process does not teleport,
disarm or reboot its vehicles.

This module is the emulator itself (sockets, selector loop, MAVLink handling); its
configuration is :mod:`netsim.vehicle.config`, the realtime motion
:mod:`netsim.vehicle.kinematics`, and the process (flags, Zenoh, signals) is
:mod:`netsim.vehicle.main`, run as ``python -m netsim.vehicle.main`` (``swarm vehicles``).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
import selectors
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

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
from agent.mavlink.signing import Signing
from agent.net import topics
from netsim.lab.netns import entered, namespaces
from netsim.vehicle.autopilot import (
    GEODETIC_ORIGIN,
    Autopilot,
    AutopilotCounters,
    home_message,
    ping_reply,
    position_messages,
    total_counters,
)
from netsim.vehicle.checkpoint import (
    VERSION,
    CheckpointError,
    finite_vector,
    write_checkpoint,
)
from netsim.vehicle.config import TimeMode, VehiclesConfig, system_id_for
from netsim.vehicle.kinematics import kinematic_step

__all__ = ["PortInUseError", "VehicleEmulator", "VehicleStats"]

HEARTBEAT_PERIOD_S = 1.0
MAX_PEERS = 8  #: addresses a vehicle answers at once (agent, ground stations)
PEER_TIMEOUT_S = 10.0  #: a peer silent this long is no longer sent to
MAX_SUBSTEP_S = 0.01  #: realtime integration step at most this long
#: lockstep: a state changed by no step (setpoints streamed before arming) is written at most
#: this often (seconds of the loop's clock; a step's state is written before its truth)
CHECKPOINT_IDLE_S = 0.5
#: realtime: the loop woke this much later than it asked to: this process stalled (a loaded
#: machine that runs the agents too), and its autopilots' clock leaves the stall out
STALL_S = 0.2
_READS_PER_ROUND = 64  #: datagrams read from one socket before serving the others

_log = logging.getLogger(__name__)

Log = Callable[[str], None]
Publish = Callable[[bytes], None]


class PortInUseError(OSError):
    """A vehicle's UDP port is taken (by another vehicle, here or in another process)."""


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
        resume: dict[str, Any] | None = None,
    ) -> None:
        """``resume``: a checkpoint (:mod:`netsim.vehicle.checkpoint`) to start from, its
        vehicles where they were; raises :class:`CheckpointError` when it does not fit."""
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
        #: fault injection: the vehicle time (ms) from which each slot no longer moves
        self._freeze_ms = np.array(
            [config.freeze_ms(config.first_index + slot) for slot in range(n)]
        )
        self._selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._stopping = False
        self._closed = False
        self._truth_batch: dict[int, list[TruthItem]] = {}
        self._frozen_logged: set[int] = set()
        self.resumed = resume is not None
        self.vehicles: list[_Vehicle] = []
        try:
            for slot in range(n):
                index = config.first_index + slot
                sock = self._bind(index)
                step_ms = config.period_ms if config.time_mode is TimeMode.LOCKSTEP else 0
                autopilot = Autopilot(config.autopilot.config_for(index, step_ms))
                autopilot.has_estimate = config.autopilot.estimate_delay_s == 0
                keys = config.signing_keys
                key = None if keys is None else keys[slot if len(keys) > 1 else 0]
                vehicle = _Vehicle(index, slot, sock, autopilot, key)
                vehicle.home = home_message(GEODETIC_ORIGIN, tuple(self._pos[slot]))
                self.vehicles.append(vehicle)
                self._selector.register(sock, selectors.EVENT_READ, vehicle)
        except BaseException:
            self.close()
            raise
        self._start_s = self._clock()
        self._sim_ms = 0  #: realtime: the time the state arrays are at
        #: realtime: the ms this process stood still (:data:`STALL_S`): its autopilots did not
        #: see them pass, so a stall of the whole machine, which stops the agents' setpoints
        #: too, does not trip every vehicle's offboard failsafe at once
        self._stalled_ms = 0
        self._lockstep_ms = 0  #: lockstep: the latest step time any vehicle here was sent
        self._dirty = False  #: the state changed since the checkpoint was written
        self._written_s = -math.inf  #: when the checkpoint was last written (self._clock)
        if resume is not None:
            try:
                self._restore(resume)
            except BaseException:
                self.close()
                raise
        self._write_checkpoint()  # before anyone learns the ports: a restart finds one

    def _bind(self, index: int) -> socket.socket:
        port = self.config.port_for(index)
        netns = self.config.netns
        ns = netns[index - self.config.first_index] if netns else None
        if ns is not None and self.resumed and ns not in namespaces():
            # the lab removed this robot's host (its fault) since the process began: nobody can
            # reach its vehicle any more, which stays in the world as it was, bound here
            self._log(f"vehicle {index}: its host {ns} is gone; bound in this one, any port")
            ns, port = None, 0
        with entered(ns) if ns is not None else contextlib.nullcontext():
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
            "stalled_s": self._stalled_ms / 1000.0,
            "resumed": self.resumed,
            "totals": self.totals().as_dict(),
            "autopilot": self.autopilot_totals().as_dict(),
            "dropped_by_vehicle": {
                str(v.index): v.stats.dropped for v in self.vehicles if v.stats.dropped
            },
        }
        return topics.VEHICLE_STATS.encode(doc)

    # --- the checkpoint (netsim.vehicle.checkpoint) ----------------------------------------

    def checkpoint(self) -> dict[str, Any]:
        """The simulated world of this process, as JSON values (:meth:`_restore` takes it)."""
        cfg = self.config
        return {
            "version": VERSION,
            "time_mode": str(cfg.time_mode),
            "period_ms": cfg.period_ms,
            "first_index": cfg.first_index,
            "count": cfg.count,
            "sim_ms": self._sim_ms,
            "stalled_ms": self._stalled_ms,
            "lockstep_ms": self._lockstep_ms,
            "vehicles": [
                {
                    "index": v.index,
                    "time_ms": v.time_ms,
                    "started": v.started,
                    "following": v.following,
                    "position": self._pos[v.slot].tolist(),
                    "velocity": self._vel[v.slot].tolist(),
                    "target": self._target[v.slot].tolist(),
                    "autopilot": v.autopilot.state(),
                }
                for v in self.vehicles
            ],
        }

    def _restore(self, doc: dict[str, Any]) -> None:
        """Start from checkpoint ``doc``: the same vehicles, in the same time mode and
        period, each where it was; the realtime clock goes on from where it was when
        :meth:`run` begins (the restart's gap is not time the vehicles lived)."""
        cfg = self.config
        mine = (str(cfg.time_mode), cfg.period_ms, cfg.first_index, cfg.count)
        theirs = tuple(doc.get(k) for k in ("time_mode", "period_ms", "first_index", "count"))
        if theirs != mine:
            raise CheckpointError(
                f"checkpoint of (time mode, period ms, first index, count) {theirs}, "
                f"this process runs {mine}"
            )
        try:
            clocks = [doc[k] for k in ("sim_ms", "stalled_ms", "lockstep_ms")]
            if not all(isinstance(c, int) and not isinstance(c, bool) and c >= 0
                       for c in clocks):  # fmt: skip
                raise ValueError(f"clocks {clocks}: not counts of ms")
            self._sim_ms, self._stalled_ms, self._lockstep_ms = clocks
            entries = doc["vehicles"]
            if [e["index"] for e in entries] != [v.index for v in self.vehicles]:
                raise ValueError("not the vehicles of this process")
            for v, e in zip(self.vehicles, entries, strict=True):
                if not isinstance(e["time_ms"], int) or e["time_ms"] < 0:
                    raise ValueError(f"vehicle {v.index}: time {e['time_ms']!r}")
                if not isinstance(e["started"], bool) or not isinstance(e["following"], bool):
                    raise ValueError(f"vehicle {v.index}: started/following not true or false")
                v.time_ms, v.started, v.following = e["time_ms"], e["started"], e["following"]
                self._pos[v.slot] = finite_vector(e["position"], 3)
                self._vel[v.slot] = finite_vector(e["velocity"], 3)
                self._target[v.slot] = finite_vector(e["target"], 3)
                v.autopilot.restore(e["autopilot"])
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise CheckpointError(f"checkpoint: malformed: {exc!r}") from None

    def resumed_at(self) -> str:
        """Where the world is, in one line (logged on a resume)."""
        armed = sum(v.autopilot.armed for v in self.vehicles)
        if self.config.time_mode is TimeMode.LOCKSTEP:
            steps = [v.time_ms // self.config.period_ms for v in self.vehicles]
            when = f"vehicles at steps {min(steps)}..{max(steps)}"
        else:
            when = f"vehicle time {self._sim_ms / 1000.0:.3f} s"
        return f"{when}, {armed} of {len(self.vehicles)} armed"

    def _write_checkpoint(self, now: float | None = None) -> None:
        self._dirty = False
        self._written_s = self._clock() if now is None else now
        if self.config.checkpoint is not None:
            write_checkpoint(self.config.checkpoint, self.checkpoint())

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
        if self.resumed:  # realtime: the clock goes on from the checkpoint's millisecond
            self._start_s = now - self._sim_ms / 1000.0
        next_tick = now
        next_heartbeat = now
        next_stats = now + cfg.stats_period_s
        while not self._stopping:
            deadline = min(next_tick, next_heartbeat, next_stats)
            timeout = max(0.0, deadline - self._clock())
            for key, _ in self._selector.select(timeout):
                if key.data is None:
                    self._drain_wake()
                else:
                    self._read(key.data)
            now = self._clock()
            if now - deadline > STALL_S and cfg.time_mode is TimeMode.REALTIME:
                self._stalled_ms += int((now - deadline) * 1000.0)
            if now >= next_heartbeat:
                self._heartbeats(now)
                next_heartbeat = _next_time(next_heartbeat, HEARTBEAT_PERIOD_S, now)
            ticked = now >= next_tick
            if ticked:
                self._tick(now)
                next_tick = _next_time(next_tick, tick_s, now)
            # before the truth: a truth the relay has is in the checkpoint.  Lockstep rounds
            # without a truth (the setpoint streams before arming, which the agents repeat at
            # 5 Hz) write at most every CHECKPOINT_IDLE_S: one write each made the 50-vehicle
            # demo's start lose 17 robots to a starved emulator (their arming timed out).
            # Realtime: at the ticks, when the positions move (a setpoint between two is in
            # the next tick's write; the agents stream theirs at 5 Hz)
            if self._dirty and (
                self._truth_batch
                or (ticked if cfg.time_mode is TimeMode.REALTIME
                    else now - self._written_s >= CHECKPOINT_IDLE_S)
            ):  # fmt: skip
                self._write_checkpoint(now)
            self._flush_truth()
            if now >= next_stats:
                self._emit(self._publish_stats, self.stats_json())
                next_stats = _next_time(next_stats, cfg.stats_period_s, now)
        if self._dirty:  # a clean stop leaves the world as it is
            self._write_checkpoint()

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
        if self.config.time_mode is TimeMode.LOCKSTEP and not vehicle.autopilot.following:
            # not driven, its own time stands still: the stream before offboard that an agent
            # restarted mid-mission sends, stamped with that time, is a stream at it
            now_ms = vehicle.time_ms
        down = float(self._pos[vehicle.slot, 2])
        replies = vehicle.autopilot.handle(now_ms, msg, down, vehicle.home)
        self._write_checkpoint()  # before the ACK: a restart never forgets what it answered
        self._send(vehicle, b"".join(vehicle.codec.encode(m) for m in replies), only_to=addr)
        self._sync(vehicle, now_ms)

    def _autopilot_ms(self, now: float | None = None) -> int:
        """The autopilots' clock: in realtime wall-clock ms (at ``now``, default the clock's)
        less the stalls of this process; in lockstep the emulated time, k*T of the latest
        step any vehicle of this process was sent (docstring)."""
        if self.config.time_mode is TimeMode.REALTIME:
            now = self._clock() if now is None else now
            return int((now - self._start_s) * 1000.0) - self._stalled_ms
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
        if texts or down is not None:
            self._dirty = True
        if texts:
            self._send(vehicle, b"".join(vehicle.codec.encode(m) for m in texts))
        if ap.following != vehicle.following:
            self._dirty = True
            vehicle.following = ap.following
            if ap.following and self.config.time_mode is TimeMode.LOCKSTEP:
                # engaged now: the failsafe counts from the swarm's step, not from the one its
                # vehicle was left at (the same at a start: both 0)
                ap.last_setpoint_ms = max(ap.last_setpoint_ms or 0, self._lockstep_ms)
            if ap.following and ap.target is not None:
                self._target[slot] = ap.target
            else:  # hold (or disarmed): stop here
                self._target[slot] = self._pos[slot]

    def _setpoint(self, vehicle: _Vehicle, msg: mavlink.MAVLink_message, addr: tuple) -> None:
        cfg = self.config
        target = (float(msg.x), float(msg.y), float(msg.z))  # float32 values, exactly
        lockstep = cfg.time_mode is TimeMode.LOCKSTEP
        stamp = max(msg.time_boot_ms, vehicle.autopilot.last_setpoint_ms or 0)
        self._dirty = True  # the autopilot's setpoint and its time, at least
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
        if vehicle.time_ms >= self._freeze_ms[slot]:  # frozen: its time goes on, it stays
            self._frozen_notice(vehicle)
            new = self._pos[slot].copy()
        self._vel[slot] = (new - self._pos[slot]) / (cfg.period_ms / 1000.0)  # mean over T
        self._pos[slot] = new
        self._target[slot] = new
        vehicle.time_ms = step * cfg.period_ms
        self._lockstep_ms = max(self._lockstep_ms, msg.time_boot_ms)
        vehicle.started = True
        self._send_position(vehicle)
        north, east = float(new[0]), float(new[1])  # the setpoint's values, bit for bit
        self._truth_batch.setdefault(step, []).append((vehicle.index, north, east))

    def _frozen_notice(self, vehicle: _Vehicle) -> None:
        """Log, once, that a vehicle froze (``--freeze``: a stuck robot, by design)."""
        if vehicle.index not in self._frozen_logged:
            self._frozen_logged.add(vehicle.index)
            self._log(f"vehicle {vehicle.index} frozen (fault injected): armed, not moving")

    def _tick(self, now: float) -> None:
        if now - self._start_s >= self.config.autopilot.estimate_delay_s:
            for vehicle in self.vehicles:
                vehicle.autopilot.has_estimate = True
        if self.config.time_mode is TimeMode.REALTIME:
            self._integrate(now)
            self._dirty = True  # the positions moved
            now_ms = self._autopilot_ms(now)  # one clock for every vehicle of the tick
            for vehicle in self.vehicles:
                self._sync(vehicle, now_ms)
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
            frozen = self._sim_ms >= self._freeze_ms
            held = self._pos[frozen]
            self._pos, self._vel = kinematic_step(
                self._pos,
                self._vel,
                self._target,
                dt_ms / 1000.0,
                cfg.max_speed_mps,
                cfg.max_accel_mps2,
            )
            self._pos[frozen], self._vel[frozen] = held, 0.0  # fault: frozen where it is
            for slot in np.flatnonzero(frozen):
                self._frozen_notice(self.vehicles[slot])
            self._sim_ms += dt_ms

    def _heartbeats(self, now: float) -> None:
        lockstep = self.config.time_mode is TimeMode.LOCKSTEP
        again: dict[int, list[TruthItem]] = {}  #: lockstep: stamp -> where they are
        for vehicle in self.vehicles:
            stale = [a for a, seen in vehicle.peers.items() if now - seen > PEER_TIMEOUT_S]
            for addr in stale:
                del vehicle.peers[addr]
            if vehicle.peers:
                self._send(vehicle, self._heartbeat_frame(vehicle))
            if lockstep and vehicle.started:
                self._send_position(vehicle, full=True)
                stamp = vehicle.time_ms // self.config.period_ms
                again.setdefault(stamp, []).append((vehicle.index, *self._north_east(vehicle.slot)))
        # the truth again, at its stamp: a relay restarted mid-mission learns where the
        # vehicles are (the step's own truth went to the relay that died); a repeat changes
        # nothing for whoever has it
        for stamp in sorted(again):
            self._emit(self._publish_truth, encode_truth(stamp, again[stamp]))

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
