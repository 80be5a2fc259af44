"""The agent's MAVLink link to its own vehicle: position in, position targets out.

Addressing (the same with the emulator and with a real autopilot): the vehicle is system id S
with its autopilot on component 1; the agent joins the same system S as component 191
(MAV_COMP_ID_ONBOARD_COMPUTER).  Positions are read from LOCAL_POSITION_NED of (S, 1) only;
targets go out as SET_POSITION_TARGET_LOCAL_NED addressed to (S, 1), in MAV_FRAME_LOCAL_NED,
with a position-only type_mask.  MAVLink carries float32 metres: see :mod:`agent.units`.

Endpoints are URL-like strings (:mod:`agent.mavlink_transport`): ``udpout:HOST:PORT`` (we send
to the vehicle, which listens, as the emulator's ``udpin`` vehicles do), ``udpin:HOST:PORT``
(we listen and answer whoever last sent us a valid message), ``tcp:HOST:PORT`` (a TCP client)
and ``serial:DEVICE[:BAUD]``.  The first HEARTBEAT goes out on connect so that a listening
vehicle learns our address; until anything is heard from the vehicle,
:meth:`VehicleLink.wait_position` repeats it once a second, so starting the agent before the
vehicle is fine.  With a :class:`agent.mavlink_signing.Signing`, the link signs what it sends
and accepts only what is signed with the same key.

Importing this module selects MAVLink 2 (:mod:`agent.mavlink_setup`).
"""

from __future__ import annotations

import logging
import select
import time
from collections.abc import Callable
from dataclasses import dataclass

from agent.mavlink_codec import (
    AUTOPILOT_COMPONENT,
    ONBOARD_COMPONENT,
    POSITION_ONLY_TYPE_MASK,
    UINT32_MAX,
    DatagramCodec,
    StreamCodec,
    finite,
)
from agent.mavlink_setup import mavlink
from agent.mavlink_signing import Signing
from agent.mavlink_transport import Endpoint, open_transport, parse_endpoint
from agent.units import Point, from_ned_m, to_ned_m

__all__ = ["Endpoint", "LinkStats", "VehicleLink", "parse_endpoint"]  # endpoints: re-exported

HEARTBEAT_PERIOD_S = 1.0
#: ICMP errors a UDP socket may report from an earlier send (the vehicle not up yet)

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
    sent: int = 0  #: datagrams sent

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
    ) -> None:
        """Open the transport and send the first HEARTBEAT.  ``scale_m`` is the metres of one
        normalised unit, used only by :meth:`position_point` / :meth:`send_point`.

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
            if (
                msg.get_srcSystem() != self.system_id
                or msg.get_srcComponent() != AUTOPILOT_COMPONENT
            ):
                self.stats.foreign += 1
                continue
            kind = msg.get_msgId()
            if kind == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                if not finite(msg.x, msg.y, msg.z):
                    self.stats.invalid += 1
                    continue
                self._position = (float(msg.x), float(msg.y), int(msg.time_boot_ms))
                self._down_m = float(msg.z)
                self.stats.positions += 1
            elif kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                self.stats.heartbeats_in += 1
                self.last_heartbeat_monotonic = time.monotonic()
            else:
                self.stats.foreign += 1
                continue
            self._heard_vehicle = True
            self.last_heard_monotonic = time.monotonic()
            self._transport.heard_from(addr)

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
            AUTOPILOT_COMPONENT,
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

    def send_point(self, point: Point, time_boot_ms: int, down_m: float = 0.0) -> None:
        """:meth:`send_target` for a normalised (x east, y north) point, scaled by ``scale_m``
        (so the vehicle lands on :func:`agent.units.vehicle_roundtrip` of it)."""
        north_m, east_m = to_ned_m(point, self.scale_m)
        self.send_target(north_m, east_m, down_m, time_boot_ms)

    def heartbeat_if_due(self, now_s: float) -> None:
        """Send our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) if a second has passed since the
        last one sent by this method, on the caller's clock ``now_s`` [s]."""
        if self._next_heartbeat_s is None or now_s >= self._next_heartbeat_s:
            self._send_heartbeat()
            self._next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S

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
