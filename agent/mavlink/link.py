"""The agent's MAVLink link to its own vehicle: position in, position targets out.

Addressing (the same with the emulator and with a real autopilot): the vehicle is system id S
with its autopilot on component 1; the agent joins the same system S as component 191
(MAV_COMP_ID_ONBOARD_COMPUTER).  Positions are read from LOCAL_POSITION_NED of (S, 1) only;
targets go out as SET_POSITION_TARGET_LOCAL_NED addressed to (S, 1), in MAV_FRAME_LOCAL_NED,
with a position-only type_mask.  MAVLink carries float32 metres: see :mod:`agent.core.units`.

Endpoints are URL-like strings (:mod:`agent.mavlink.transport`): ``udpout:HOST:PORT`` (we send
to the vehicle, which listens, as the emulator's ``udpin`` vehicles do), ``udpin:HOST:PORT``
(we listen and answer whoever last sent us a valid message), ``tcp:HOST:PORT`` (a TCP client)
and ``serial:DEVICE[:BAUD]``.  The first HEARTBEAT goes out on connect so that a listening
vehicle learns our address; until anything is heard from the vehicle,
:meth:`VehicleLink.wait_position` repeats it once a second, so starting the agent before the
vehicle is fine.  With a :class:`agent.mavlink.signing.Signing`, the link signs what it sends
and accepts only what is signed with the same key.

The autopilot protocol (:mod:`agent.mavlink.autopilot`): the link feeds the autopilot's HEARTBEAT,
COMMAND_ACK and STATUSTEXT to a :class:`agent.mavlink.autopilot.Sequencer`, learns the autopilot's
component id from its first HEARTBEAT (an autopilot on our system id), and, once
:meth:`VehicleLink.start_control` asked for it, arms and switches to offboard / GUIDED.
Setpoint stream: before the mode change, setpoints at the current position every
:data:`STREAM_PERIOD_S`; with ``keepalive`` (realtime) the latest target is repeated whenever
nothing was sent for :data:`STREAM_PERIOD_S`, so the stream never drops below 5 Hz (PX4 wants
more than 2 Hz).  In lockstep the one setpoint per step, stamped k*T, is the stream: a repeat
would be a stale setpoint to the emulator.

Importing this module selects MAVLink 2 (:mod:`agent.mavlink.setup`).
"""

from __future__ import annotations

import logging
import select
import time
from collections.abc import Callable
from dataclasses import dataclass

from agent.core.units import Point, from_ned_m, to_ned_m
from agent.mavlink.autopilot import Sequencer
from agent.mavlink.codec import (
    AUTOPILOT_COMPONENT,
    ONBOARD_COMPONENT,
    POSITION_ONLY_TYPE_MASK,
    UINT32_MAX,
    DatagramCodec,
    StreamCodec,
    finite,
)
from agent.mavlink.setup import mavlink
from agent.mavlink.signing import Signing
from agent.mavlink.transport import Endpoint, open_transport, parse_endpoint

__all__ = ["Endpoint", "LinkStats", "VehicleLink", "parse_endpoint"]  # endpoints: re-exported

HEARTBEAT_PERIOD_S = 1.0
STREAM_PERIOD_S = 0.2  #: setpoints go out at least this often while streaming
#: lockstep: a step's setpoint that its vehicle has not answered this long is sent again (its
#: emulator restarted, from a checkpoint that may not have it: docs/failures.md)
ANSWER_WAIT_S = 1.0
#: messages an autopilot sends that the agent reads nothing from (not counted as foreign)
_IGNORED = frozenset(
    (
        mavlink.MAVLINK_MSG_ID_SYS_STATUS,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    )
)

_log = logging.getLogger(__name__)


@dataclass(slots=True)
class LinkStats:
    """Counters of one link (all since it was opened)."""

    datagrams: int = 0  #: datagrams (UDP) or reads (TCP, serial) received
    messages: int = 0  #: well-formed MAVLink messages received
    positions: int = 0  #: LOCAL_POSITION_NED accepted
    heartbeats_in: int = 0  #: HEARTBEATs from the vehicle
    malformed: int = 0  #: bad bytes: garbage, bad CRC, truncated frames, unknown ids
    unsigned: int = 0  #: signing on: frames without a signature (rejected)
    bad_signature: int = 0  #: signing on: wrong key or replayed timestamp (rejected)
    invalid: int = 0  #: well-formed but unusable: non-finite position
    foreign: int = 0  #: well-formed, but from another system/component or of a type we ignore
    ignored: int = 0  #: autopilot telemetry the agent does not use (SYS_STATUS, ATTITUDE, ...)
    acks: int = 0  #: COMMAND_ACKs from the autopilot
    sent: int = 0  #: datagrams sent
    unsent: int = 0  #: frames not sent: no peer or connection yet, a full buffer or queue
    repeated: int = 0  #: lockstep setpoints sent again, unanswered (:meth:`repeat_unanswered`)

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {name: getattr(self, name) for name in self.__slots__}


class VehicleLink:
    """One agent's MAVLink link to its vehicle over UDP, TCP or serial.  Not thread-safe: one
    owner loop."""

    def __init__(
        self,
        url: str,
        system_id: int,
        component_id: int = ONBOARD_COMPONENT,
        scale_m: float = 1.0,
        *,
        log: Callable[[str], None] | None = None,
        signing: Signing | None = None,
        learn_system_id: bool = False,
    ) -> None:
        """Open the transport and send the first HEARTBEAT.  ``scale_m`` is the metres of one
        normalised unit, used only by :meth:`position_point` / :meth:`send_point`.  With
        ``learn_system_id``, ``system_id`` is only provisional: the link joins the system of the
        first autopilot it hears (logged once).

        Raises ValueError for a bad ``url`` or id, OSError when a UDP socket cannot be opened
        (``udpin`` on a port already in use: no SO_REUSEADDR, so it fails instead of sharing).
        TCP and serial connect (and reconnect) in the background.
        """
        if not (scale_m > 0 and finite(scale_m)):
            raise ValueError(f"scale_m must be a positive number, got {scale_m}")
        self.endpoint = parse_endpoint(url)
        self.system_id = system_id
        self.component_id = component_id
        self.scale_m = scale_m
        self.stats = LinkStats()
        self._log = log or _log.info
        self.signing = signing
        transport = open_transport(self.endpoint, self._log)
        self._transport = transport
        codec = StreamCodec if transport.stream else DatagramCodec
        try:
            self._codec = codec(system_id, component_id, signing)
        except BaseException:
            transport.close()
            raise
        self._position: tuple[float, float, int] | None = None
        self._down_m: float | None = None
        self._next_heartbeat_s: float | None = None
        self.last_heartbeat_monotonic: float | None = None  #: when the vehicle's last came
        self.last_heard_monotonic: float | None = None  #: a HEARTBEAT or position came
        self._heard_vehicle = False
        self._closed = False
        self.autopilot = Sequencer(self._log)
        self.autopilot_component = AUTOPILOT_COMPONENT  #: learned from its first HEARTBEAT
        self._learned_component = False
        self._learn_system_id = learn_system_id
        self._warned_system = False
        self._keepalive = False  #: realtime: repeat the latest target (start_control)
        self._last_sent: tuple[float, float, float, int, float] | None = None  #: n, e, d, ms, at
        self._send_heartbeat()

    # --- reading ---------------------------------------------------------------------------

    @property
    def dropped(self) -> int:
        """Received datagram pieces that were thrown away: malformed or unusable."""
        return self.stats.malformed + self.stats.invalid

    def fileno(self) -> int:
        """The transport's descriptor, for a caller's own ``select``/``selectors`` loop (it
        may change when a stream reconnects: ask for it each time)."""
        return self._transport.fileno()

    def poll(self) -> None:
        """Read everything pending without blocking and update the latest position."""
        for data, addr in self._transport.receive():
            self._handle_datagram(data, addr)

    def _handle_datagram(self, data: bytes, addr: tuple[str, int] | None) -> None:
        self.stats.datagrams += 1
        result = self._codec.parse(data)
        self.stats.malformed += result.errors
        self.stats.unsigned += result.unsigned
        self.stats.bad_signature += result.bad_signature
        for msg in result.messages:
            self.stats.messages += 1
            kind = msg.get_msgId()
            if kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                self._learn_component(msg)
            if (
                msg.get_srcSystem() != self.system_id
                or msg.get_srcComponent() != self.autopilot_component
            ):
                self.stats.foreign += 1
                continue
            if kind == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                if not finite(msg.x, msg.y, msg.z):
                    self.stats.invalid += 1
                    continue
                self._position = (float(msg.x), float(msg.y), int(msg.time_boot_ms))
                self._down_m = float(msg.z)
                self.stats.positions += 1
                self.autopilot.on_position(time.monotonic())
            elif kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                self.stats.heartbeats_in += 1
                self.last_heartbeat_monotonic = time.monotonic()
                self.autopilot.on_heartbeat(
                    self.last_heartbeat_monotonic, msg.autopilot, msg.base_mode, msg.custom_mode
                )
            elif kind == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
                if getattr(msg, "target_system", 0) not in (0, self.system_id) or getattr(
                    msg, "target_component", 0
                ) not in (0, self.component_id):
                    self.stats.foreign += 1  # another component's answer
                    continue
                self.stats.acks += 1
                self.autopilot.on_ack(time.monotonic(), msg.command, msg.result)
            elif kind == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                self.autopilot.on_statustext(text.rstrip("\0"))
            elif kind in _IGNORED:
                self.stats.ignored += 1
            else:
                self.stats.foreign += 1
                continue
            self._heard_vehicle = True
            self.last_heard_monotonic = time.monotonic()
            self._transport.heard_from(addr)

    def _learn_component(self, msg: mavlink.MAVLink_message) -> None:
        """The first HEARTBEAT of an autopilot on our system names its component; one on
        another system is adopted (``learn_system_id``) or else reported once (a wrong
        ``--sysid`` is otherwise silent)."""
        if self._learned_component or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        if msg.type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
            return
        if self._learn_system_id and msg.get_srcSystem() != self.system_id:
            self.system_id = msg.get_srcSystem()
            self._codec.adopt_system_id(self.system_id)
            self._log(f"joined system {self.system_id}: its autopilot's (--learn-sysid)")
        if msg.get_srcSystem() == self.system_id:
            self._learned_component = True
            self.autopilot_component = msg.get_srcComponent()
        elif not self._warned_system:
            self._warned_system = True
            self._log(
                f"autopilot heard on system {msg.get_srcSystem()}, but this agent is system "
                f"{self.system_id}: ignoring it (check --sysid)"
            )

    def position(self) -> tuple[float, float, int] | None:
        """The latest (north_m, east_m, time_boot_ms) from the vehicle's LOCAL_POSITION_NED,
        or None before the first one.  Call :meth:`poll` to take in what has arrived."""
        return self._position

    def down_m(self) -> float | None:
        """The latest reported down coordinate [m], or None before the first position."""
        return self._down_m

    def wait_position(
        self, min_time_boot_ms: int, timeout_s: float
    ) -> tuple[float, float, int] | None:
        """Block until a LOCAL_POSITION_NED with ``time_boot_ms >= min_time_boot_ms`` has
        arrived; returns it as :meth:`position` does, or None after ``timeout_s``.

        While nothing at all has been heard from the vehicle, re-sends a HEARTBEAT each second
        so that a vehicle started after us learns where we are."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        hello_s = time.monotonic() + HEARTBEAT_PERIOD_S
        while True:
            self.poll()
            pos = self._position
            if pos is not None and pos[2] >= min_time_boot_ms:
                return pos
            now = time.monotonic()
            if now >= deadline:
                return None
            if not self._heard_vehicle and now >= hello_s:
                self._send_heartbeat()
                hello_s = now + HEARTBEAT_PERIOD_S
            wait = min(deadline, hello_s) - now if not self._heard_vehicle else deadline - now
            select.select([self.fileno()], [], [], max(0.0, wait))

    def position_point(self) -> Point | None:
        """The latest position as a normalised (x east, y north) point, or None."""
        if self._position is None:
            return None
        return from_ned_m(self._position[0], self._position[1], self.scale_m)

    # --- writing ---------------------------------------------------------------------------

    def send_target(self, north_m: float, east_m: float, down_m: float, time_boot_ms: int) -> None:
        """Send SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, position-only type_mask) to
        the vehicle (system S, component 1).  In lockstep ``time_boot_ms`` = k*T_ms says which
        step the target is for.  Raises ValueError on a non-finite position or a time outside
        uint32.  Silently sends nothing on a ``udpin`` link that has heard nobody yet."""
        if not finite(north_m, east_m, down_m):
            raise ValueError(f"target must be finite, got ({north_m}, {east_m}, {down_m})")
        if not 0 <= time_boot_ms <= UINT32_MAX:
            raise ValueError(f"time_boot_ms must fit in uint32, got {time_boot_ms}")
        msg = self._codec.mav.set_position_target_local_ned_encode(
            int(time_boot_ms),
            self.system_id,
            self.autopilot_component,
            mavlink.MAV_FRAME_LOCAL_NED,
            POSITION_ONLY_TYPE_MASK,
            north_m,
            east_m,
            down_m,
            0.0, 0.0, 0.0,  # vx, vy, vz (ignored)
            0.0, 0.0, 0.0,  # afx, afy, afz (ignored)
            0.0, 0.0,  # yaw, yaw_rate (ignored)
        )  # fmt: skip
        self._send(self._codec.encode(msg))
        self._last_sent = (north_m, east_m, down_m, int(time_boot_ms), time.monotonic())

    def send_point(self, point: Point, time_boot_ms: int, down_m: float = 0.0) -> None:
        """:meth:`send_target` for a normalised (x east, y north) point, scaled by ``scale_m``
        (so the vehicle lands on :func:`agent.core.units.vehicle_roundtrip` of it)."""
        north_m, east_m = to_ned_m(point, self.scale_m)
        self.send_target(north_m, east_m, down_m, time_boot_ms)

    def heartbeat_if_due(self, now_s: float) -> None:
        """Send our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) if a second has passed since the
        last one sent by this method, on the caller's clock ``now_s`` [s]."""
        if self._next_heartbeat_s is None or now_s >= self._next_heartbeat_s:
            self._send_heartbeat()
            self._next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S

    # --- the autopilot protocol ------------------------------------------------------------

    def start_control(self, arm: bool, keepalive: bool) -> None:
        """Begin streaming (``keepalive``: repeat the latest target, realtime) and, with
        ``arm``, the arming / offboard sequence (:mod:`agent.mavlink.autopilot`)."""
        self._keepalive = keepalive
        if arm:
            self.autopilot.request(time.monotonic())

    def ready(self) -> bool:
        """Whether the agent may start flying: always without ``arm``; with it, once the
        vehicle is armed and in offboard / GUIDED (or was, before a failsafe or an operator
        took over)."""
        seq = self.autopilot
        return not seq.wanted or seq.engaged or seq.released is not None

    def autopilot_status(self) -> dict[str, object]:
        """The autopilot's state as the agent knows it (status/telemetry ``autopilot``)."""
        return self.autopilot.status()

    def service(self, now_s: float) -> None:
        """Periodic duties of the link, on the monotonic clock ``now_s``: the sequencer's
        commands (and retries) and the setpoint stream (module docstring)."""
        request = self.autopilot.poll(now_s)
        if request is not None:
            msg = self._codec.mav.command_long_encode(
                self.system_id, self.autopilot_component, request.command,
                request.confirmation, *request.params,
            )  # fmt: skip
            self._send(self._codec.encode(msg))
        last = self._last_sent
        due = last is None or now_s - last[4] >= STREAM_PERIOD_S
        if not due or self._position is None:
            return
        if self.autopilot.streams_before_arming or (self._keepalive and last is None):
            self.hold_here(self._position[2])  # at the current position, at its time
        elif self._keepalive:
            assert last is not None
            elapsed_ms = int((now_s - last[4]) * 1000.0)
            self.send_target(last[0], last[1], last[2], (last[3] + elapsed_ms) & UINT32_MAX)

    def repeat_unanswered(self, now_s: float, period_ms: int) -> bool:
        """Lockstep: the last setpoint again, with its stamp k*T, when no position stamped
        (k+1)*T has come for :data:`ANSWER_WAIT_S` since it was sent; whether it was.  A
        vehicle emulator restarted from its checkpoint may never have had it (it died with
        it in its socket), and the step waits for its answer.  To a vehicle that had it, the
        repeat is stale and only answered (netsim.vehicle.emulator): nothing changes, so a
        slow vehicle is never driven twice.  Only after the first step's setpoint: the ones
        before arming are a stream, not steps."""
        last, pos = self._last_sent, self._position
        if last is None or now_s - last[4] < ANSWER_WAIT_S:
            return False
        if pos is not None and pos[2] >= (last[3] + period_ms) & UINT32_MAX:
            return False
        self.send_target(last[0], last[1], last[2], last[3])
        self.stats.repeated += 1
        return True

    def hold_here(self, time_boot_ms: int) -> tuple[float, float, int] | None:
        """Send the vehicle's latest reported position as its target; returns that position,
        or None (nothing sent) before the first one."""
        pos = self._position
        if pos is not None:
            down = self._down_m if self._down_m is not None else 0.0
            self.send_target(pos[0], pos[1], down, time_boot_ms)
        return pos

    def _send_heartbeat(self) -> None:
        msg = self._codec.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink.MAV_AUTOPILOT_INVALID,  # not an autopilot
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )
        self._send(self._codec.encode(msg))

    def _send(self, frame: bytes) -> None:
        if self._transport.send(frame):
            self.stats.sent += 1
        else:
            self.stats.unsent += 1

    def close(self) -> None:
        """Close the transport and persist the signing timestamp (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._transport.close()
        if self.signing is not None:
            self.signing.close()

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
