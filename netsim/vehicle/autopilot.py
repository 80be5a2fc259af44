"""One emulated vehicle's autopilot: modes, arming, commands, failsafe, and the MAVLink it
reports.  Pure: messages and time in, messages out; no socket, no clock of its own.

It presents itself as PX4 (default) or ArduPilot (``swarm vehicles --autopilot ardupilot``):
HEARTBEAT type QUADROTOR, autopilot MAV_AUTOPILOT_PX4 / ARDUPILOTMEGA, base_mode with
CUSTOM_MODE_ENABLED (and SAFETY_ARMED when armed), custom_mode in the autopilot's encoding
(:mod:`agent.mavlink.autopilot`), system_status STANDBY when disarmed, ACTIVE when armed, CRITICAL
in a
failsafe.

* **Boot.** Disarmed, in hold (PX4 AUTO.LOITER, ArduCopter LOITER), landed state ON_GROUND.
  ``start_engaged`` boots armed and in offboard instead, for scripts that only send setpoints.
* **Moves only when armed and in offboard** (PX4 OFFBOARD, ArduCopter GUIDED).  Setpoints that
  come otherwise are remembered (and echoed in POSITION_TARGET_LOCAL_NED), not followed.
* **COMMAND_LONG** answered with COMMAND_ACK (to the sender):
  MAV_CMD_COMPONENT_ARM_DISARM: arm is TEMPORARILY_REJECTED without a position estimate,
  DENIED when a pre-arm check fails (``ready=False``: ``--not-ready``); disarm is DENIED in the
  air unless forced (param2 = 21196).  MAV_CMD_DO_SET_MODE (and the SET_MODE message): hold,
  land, offboard (ArduCopter BRAKE and POSHOLD count as hold); MAV_CMD_NAV_LAND lands where it
  is; offboard is TEMPORARILY_REJECTED on PX4 unless a setpoint came within the
  setpoint timeout (PX4 wants the stream first; ArduCopter GUIDED does not); other modes DENIED.
  MAV_CMD_REQUEST_MESSAGE (AUTOPILOT_VERSION, HOME_POSITION, ...), REQUEST_AUTOPILOT_CAPABILITIES,
  SET_MESSAGE_INTERVAL (accepted, rates unchanged); anything else UNSUPPORTED.  A PING request
  is answered (:func:`ping_reply`).  Every answer
  other than ACCEPTED is counted in :attr:`Autopilot.counters` and explained in a STATUSTEXT.
* **Failsafe.** In offboard, when no setpoint came for more than ``setpoint_timeout_ms``: hold
  (where it is), then, ``hold_before_land_ms`` later, land: descend at ``land_speed_mps`` to the
  ground (down = 0), then disarm.  Setpoints coming back do not return it to offboard: like PX4,
  someone must ask for offboard again.
* **Time** is whatever clock the caller passes (``now_ms``).  The emulator passes wall-clock ms
  in realtime and emulated time (k*T) in lockstep (:mod:`netsim.vehicle.emulator`); in lockstep a
  setpoint for the current step is never late, so a gap of one step does not count as a loss
  (``step_ms``).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, TypeAlias

from agent.mavlink.autopilot import (
    Flavour,
    Mode,
    custom_mode_for,
    mode_from_command,
    mode_name,
    mode_of,
)
from agent.mavlink.codec import POSITION_ONLY_TYPE_MASK
from agent.mavlink.setup import mavlink
from netsim.vehicle.checkpoint import finite_vector

__all__ = [
    "FORCE_MAGIC",
    "GEODETIC_ORIGIN",
    "Autopilot",
    "AutopilotConfig",
    "AutopilotCounters",
    "AutopilotOptions",
    "LandedState",
    "Origin",
    "add_autopilot_arguments",
    "autopilot_options_from_args",
    "ping_reply",
    "position_messages",
    "total_counters",
]

FORCE_MAGIC = 21196  #: param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces it (PX4, ArduPilot)
GROUND_DOWN_M = 0.0  #: the ground is down = 0 of the local frame
EARTH_RADIUS_M = 6_378_137.0  #: WGS84 equatorial radius: the local tangent plane's scale


@dataclass(frozen=True, slots=True)
class Origin:
    """The geodetic point of local NED (0, 0, 0): degrees, metres above mean sea level."""

    lat_deg: float
    lon_deg: float
    alt_m: float


#: local NED (0, 0, 0) is PX4 SITL's default home (Zurich), so tools show a sensible place
GEODETIC_ORIGIN = Origin(47.397742, 8.545594, 488.0)


class LandedState(IntEnum):
    """MAV_LANDED_STATE."""

    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    LANDING = mavlink.MAV_LANDED_STATE_LANDING


#: SYS_STATUS sensors reported present, enabled and healthy (what MAVSDK's health reads)
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
)
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
#: capabilities announced in AUTOPILOT_VERSION
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)
#: flight_sw_version: major.minor.patch, type FIRMWARE_VERSION_TYPE_OFFICIAL
_SW_VERSION = {Flavour.PX4: (1, 15, 0), Flavour.ARDUPILOT: (4, 5, 0)}


@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    """How one emulated autopilot behaves (module docstring)."""

    flavour: Flavour = Flavour.PX4
    #: offboard setpoints missing this long: failsafe hold (PX4's COM_OF_LOSS_T default, 1.0 s:
    #: 0.5 s lost robots of a realtime swarm on a loaded machine, bench/soak.py)
    setpoint_timeout_ms: int = 1000
    hold_before_land_ms: int = 2000  #: in the failsafe hold this long, then land
    land_speed_mps: float = 1.0  #: descent rate when landing
    ready: bool = True  #: False: a pre-arm check fails, arming is DENIED
    start_engaged: bool = False  #: boot armed and in offboard
    step_ms: int = 0  #: lockstep T: a gap up to one step is not a lost stream (0: realtime)
    system_id: int = 1  #: for AUTOPILOT_VERSION's uid


@dataclass(frozen=True, slots=True)
class AutopilotOptions:
    """The autopilot options of one vehicles process (flags: :func:`add_autopilot_arguments`)."""

    flavour: Flavour = Flavour.PX4  #: what the vehicles present as
    not_ready: frozenset[int] = frozenset()  #: vehicle indices whose arming is DENIED
    estimate_delay_s: float = 0.0  #: no position estimate (nor arming) until this, wall clock
    start_engaged: bool = False  #: boot armed and in offboard (scripts that only send setpoints)
    setpoint_timeout_ms: int = 1000  #: offboard setpoints missing longer: failsafe hold
    hold_before_land_ms: int = 2000  #: in the failsafe hold this long, then land

    def __post_init__(self) -> None:
        if not (self.estimate_delay_s >= 0 and math.isfinite(self.estimate_delay_s)):
            raise ValueError(f"estimate delay must be >= 0 s, got {self.estimate_delay_s}")
        if self.setpoint_timeout_ms < 1 or self.hold_before_land_ms < 0:
            raise ValueError("setpoint timeout must be >= 1 ms, hold before land >= 0 ms")

    def config_for(self, index: int, step_ms: int) -> AutopilotConfig:
        """The :class:`AutopilotConfig` of vehicle ``index`` (``step_ms``: lockstep T, else 0)."""
        return AutopilotConfig(
            flavour=self.flavour,
            setpoint_timeout_ms=self.setpoint_timeout_ms,
            hold_before_land_ms=self.hold_before_land_ms,
            ready=index not in self.not_ready,
            start_engaged=self.start_engaged,
            step_ms=step_ms,
            system_id=index % 254 + 1,
        )


def add_autopilot_arguments(parser: argparse.ArgumentParser) -> None:
    """The autopilot flags of ``swarm vehicles``."""
    a = parser.add_argument_group("autopilot (netsim.vehicle.autopilot)")
    a.add_argument("--autopilot", choices=[f.value for f in Flavour], default="px4",
                   help="present as PX4 (default) or ArduPilot (ArduCopter modes)")  # fmt: skip
    a.add_argument("--not-ready", metavar="I,J,...", default="",
                   help="vehicle indices whose pre-arm check fails: arming is DENIED")  # fmt: skip
    a.add_argument(
        "--estimate-delay-s",
        type=float,
        default=0.0,
        help="no position estimate (no positions, arming TEMPORARILY_REJECTED) until this [s]",
    )
    a.add_argument(
        "--start-offboard",
        action="store_true",
        help="boot armed and in offboard/GUIDED (for tools that only send setpoints)",
    )


def autopilot_options_from_args(args: argparse.Namespace) -> AutopilotOptions:
    """The :class:`AutopilotOptions` of parsed flags; ValueError naming the bad one."""
    try:
        not_ready = frozenset(int(i) for i in args.not_ready.split(",") if i.strip())
    except ValueError:
        raise ValueError(f"--not-ready: not a list of indices: {args.not_ready!r}") from None
    return AutopilotOptions(
        flavour=Flavour(args.autopilot),
        not_ready=not_ready,
        estimate_delay_s=args.estimate_delay_s,
        start_engaged=args.start_offboard,
    )


@dataclass(slots=True)
class AutopilotCounters:
    """What the autopilot refused or did on its own."""

    commands: int = 0  #: COMMAND_LONG / SET_MODE received for it
    refused: int = 0  #: answered with anything but ACCEPTED
    failsafes: int = 0  #: offboard setpoint streams lost
    landings: int = 0  #: failsafe landings completed (then disarmed)

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


def total_counters(autopilots: Iterable[Autopilot]) -> AutopilotCounters:
    """The counters of several autopilots, summed."""
    total = AutopilotCounters()
    for ap in autopilots:
        for name in AutopilotCounters.__slots__:
            setattr(total, name, getattr(total, name) + getattr(ap.counters, name))
    return total


#: pymavlink has no types, so this is Any to mypy; at run time the pymavlink class
Message: TypeAlias = mavlink.MAVLink_message


@dataclass(slots=True)
class Autopilot:
    """One vehicle's autopilot state machine (module docstring).

    The vehicle (:mod:`netsim.vehicle.emulator`) owns the position; it asks :attr:`following` before
    moving toward a setpoint, :meth:`land_down_m` where to be while landing, and
    sends what :meth:`handle`, :meth:`update` and the ``*_message`` methods return;
    when it stops following, the vehicle stops where it is (hold)."""

    config: AutopilotConfig = field(default_factory=AutopilotConfig)
    has_estimate: bool = True  #: a position estimate exists (the vehicle reports positions)
    armed: bool = False
    mode: Mode = Mode.HOLD
    landed: LandedState = LandedState.ON_GROUND
    failsafe: bool = False  #: in a failsafe hold or landing
    target: tuple[float, float, float] | None = None  #: the latest setpoint (active or not)
    last_setpoint_ms: int | None = None
    counters: AutopilotCounters = field(default_factory=AutopilotCounters)
    _since_ms: int = 0  #: when the current failsafe stage began
    _land_from: tuple[int, float] | None = None  #: (ms, down_m) at the start of the descent

    def __post_init__(self) -> None:
        if self.config.start_engaged:
            self.armed, self.mode, self.landed = True, Mode.OFFBOARD, LandedState.IN_AIR

    # -- what the vehicle asks

    @property
    def following(self) -> bool:
        """Armed and in offboard / GUIDED: the vehicle moves toward the setpoint."""
        return self.armed and self.mode is Mode.OFFBOARD

    @property
    def custom_mode(self) -> int:
        return custom_mode_for(self.config.flavour, self.mode)

    @property
    def mode_name(self) -> str:
        return mode_name(self.config.flavour, self.custom_mode)

    def on_setpoint(self, now_ms: int, target: tuple[float, float, float]) -> bool:
        """A valid setpoint arrived; returns whether the vehicle follows it."""
        self.target = target
        self.last_setpoint_ms = now_ms
        return self.following

    def land_down_m(self, now_ms: int) -> float | None:
        """While landing: the down coordinate [m] now (descending from where it began); None
        otherwise."""
        if self._land_from is None:
            return None
        t0, down0 = self._land_from
        return min(GROUND_DOWN_M, down0 + self.config.land_speed_mps * (now_ms - t0) / 1000.0)

    # -- time

    def update(self, now_ms: int, down_m: float) -> list[Message]:
        """Advance the failsafe to ``now_ms`` (the vehicle at ``down_m``); returns the
        STATUSTEXTs of what happened."""
        cfg = self.config
        out: list[Message] = []
        if self.following and self.last_setpoint_ms is not None:
            gap = now_ms - self.last_setpoint_ms
            if gap > cfg.setpoint_timeout_ms and gap > cfg.step_ms:
                self.failsafe, self.mode, self._since_ms = True, Mode.HOLD, now_ms
                self.counters.failsafes += 1
                out.append(_text(mavlink.MAV_SEVERITY_WARNING,
                                 f"Failsafe: offboard lost, {self.mode_name}"))  # fmt: skip
        held = self.failsafe and self.armed and self.mode is Mode.HOLD
        if held and now_ms - self._since_ms >= cfg.hold_before_land_ms:  # hold, then land
            self._start_landing(now_ms, down_m)
            out.append(_text(mavlink.MAV_SEVERITY_WARNING, f"Failsafe: {self.mode_name}"))
        if self._land_from is not None:
            if self.mode is not Mode.LAND or not self.armed:
                self._land_from = None
            elif (self.land_down_m(now_ms) or 0.0) >= GROUND_DOWN_M:
                self._land_from = None
                self.armed, self.landed = False, LandedState.ON_GROUND
                if self.failsafe:
                    self.counters.landings += 1
                out.append(_text(mavlink.MAV_SEVERITY_INFO, "Landing detected, disarmed"))
        return out

    # -- a checkpoint (netsim.vehicle.checkpoint): the emulator restarted, the vehicle not

    def state(self) -> dict[str, Any]:
        """Everything that changes in flight, as JSON values (:meth:`restore` takes it back)."""
        return {
            "has_estimate": self.has_estimate,
            "armed": self.armed,
            "mode": self.mode.value,
            "landed": int(self.landed),
            "failsafe": self.failsafe,
            "target": None if self.target is None else list(self.target),
            "last_setpoint_ms": self.last_setpoint_ms,
            "counters": self.counters.as_dict(),
            "since_ms": self._since_ms,
            "land_from": None if self._land_from is None else list(self._land_from),
        }

    def restore(self, doc: dict[str, Any]) -> None:
        """Take back a :meth:`state`.  Raises ValueError (or KeyError, TypeError) on a
        malformed one."""
        target, land_from = doc["target"], doc["land_from"]
        last = doc["last_setpoint_ms"]
        self.has_estimate = _flag(doc["has_estimate"])
        self.armed = _flag(doc["armed"])
        self.mode = Mode(doc["mode"])
        self.landed = LandedState(doc["landed"])
        self.failsafe = _flag(doc["failsafe"])
        self.target = None if target is None else _point(target)
        self.last_setpoint_ms = None if last is None else _ms(last)
        self.counters = AutopilotCounters(**{k: _ms(v) for k, v in doc["counters"].items()})
        self._since_ms = _ms(doc["since_ms"])
        self._land_from = None if land_from is None else (_ms(land_from[0]),
                                                          finite_vector(land_from[1:], 1)[0])

    def _start_landing(self, now_ms: int, down_m: float) -> None:
        self.mode, self.landed = Mode.LAND, LandedState.LANDING
        self._land_from = (now_ms, down_m)

    # -- messages in

    def handle(self, now_ms: int, msg: Message, down_m: float, home: Message) -> list[Message]:
        """A COMMAND_LONG (or SET_MODE) addressed to this autopilot; returns the replies
        (COMMAND_ACK, a STATUSTEXT explaining a refusal, a requested message).  ``home`` is the
        vehicle's HOME_POSITION, sent when asked for."""
        self.counters.commands += 1
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_SET_MODE:
            custom = (
                msg.custom_mode
                if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                else None
            )
            result, why = self._set_mode(now_ms, custom, down_m)
            return self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, why, msg)
        command, p = msg.command, (msg.param1, msg.param2, msg.param3)
        extra: list[Message] = []
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result, why = self._arm(p[0], p[1])
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            custom = mode_from_command(self.config.flavour, *p)
            result, why = self._set_mode(now_ms, custom, down_m)
        elif command == mavlink.MAV_CMD_NAV_LAND:  # land here (MAVSDK's action.land())
            land = custom_mode_for(self.config.flavour, Mode.LAND)
            result, why = self._set_mode(now_ms, land, down_m)
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            wanted = (
                None
                if not math.isfinite(p[0])
                else {
                    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version_message,
                    mavlink.MAVLINK_MSG_ID_HOME_POSITION: lambda: home,
                    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state_message,
                    mavlink.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status_message,
                }.get(int(p[0]))
            )
            result, why = (mavlink.MAV_RESULT_ACCEPTED, None) if wanted else (
                mavlink.MAV_RESULT_UNSUPPORTED, None)  # fmt: skip
            extra = [wanted()] if wanted else []
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result, why = mavlink.MAV_RESULT_ACCEPTED, None
            extra = [self.autopilot_version_message()]
        elif command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result, why = mavlink.MAV_RESULT_ACCEPTED, None  # the rates stay what they are
        else:
            result, why = mavlink.MAV_RESULT_UNSUPPORTED, None
        return self._ack(command, result, why, msg) + extra

    def _ack(self, command: int, result: int, why: str | None, msg: Message) -> list[Message]:
        if result != mavlink.MAV_RESULT_ACCEPTED:
            self.counters.refused += 1
        ack = mavlink.MAVLink_command_ack_message(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        return [ack] if why is None else [_text(mavlink.MAV_SEVERITY_CRITICAL, why), ack]

    def _arm(self, arm: float, force: float) -> tuple[int, str | None]:
        forced = force == FORCE_MAGIC  # floats compare exactly; NaN (unused) is never equal
        if arm == 1.0:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED, None
            if not self.config.ready and not forced:
                return mavlink.MAV_RESULT_DENIED, "Arming denied: pre-arm check failed (not ready)"
            if not self.has_estimate and not forced:
                return (mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                        "Arming denied: no position estimate yet")  # fmt: skip
            self.armed, self.landed, self.failsafe = True, LandedState.IN_AIR, False
            return mavlink.MAV_RESULT_ACCEPTED, None
        if arm == 0.0:
            if not self.armed:
                return mavlink.MAV_RESULT_ACCEPTED, None
            if self.landed is not LandedState.ON_GROUND and not forced:
                return mavlink.MAV_RESULT_DENIED, "Disarming denied: not landed"
            self.armed, self.landed, self._land_from = False, LandedState.ON_GROUND, None
            return mavlink.MAV_RESULT_ACCEPTED, None
        return mavlink.MAV_RESULT_DENIED, f"Arming: bad param1 {arm}"

    def _set_mode(self, now_ms: int, custom: int | None, down_m: float) -> tuple[int, str | None]:
        flavour = self.config.flavour
        mode = None if custom is None else mode_of(flavour, custom)
        if mode is None:
            name = "no custom mode" if custom is None else mode_name(flavour, custom)
            return mavlink.MAV_RESULT_DENIED, f"Mode change denied: {name} not available"
        if mode is Mode.OFFBOARD and flavour is Flavour.PX4 and not self._streaming(now_ms):
            return (mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                    "Switching to Offboard denied: no setpoint stream")  # fmt: skip
        if mode is Mode.LAND and self.armed and self.mode is not Mode.LAND:
            self._start_landing(now_ms, down_m)
        elif mode is not Mode.LAND:
            self._land_from = None
            if self.armed:
                self.landed = LandedState.IN_AIR
        self.mode, self.failsafe = mode, False
        return mavlink.MAV_RESULT_ACCEPTED, None

    def _streaming(self, now_ms: int) -> bool:
        last = self.last_setpoint_ms
        if last is None:
            return False
        gap = now_ms - last
        return gap <= max(self.config.setpoint_timeout_ms, self.config.step_ms)

    # -- messages out

    def heartbeat_message(self) -> Message:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode is Mode.OFFBOARD:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        if self.failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        autopilot = (
            mavlink.MAV_AUTOPILOT_PX4
            if self.config.flavour is Flavour.PX4
            else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        )
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, autopilot, base, self.custom_mode, status, 3
        )

    def sys_status_message(self) -> Message:
        """SYS_STATUS: sensors healthy; PREARM_CHECK healthy only when arming would pass."""
        present = _SENSORS | _PREARM
        healthy = _SENSORS | (_PREARM if self.config.ready and self.has_estimate else 0)
        return mavlink.MAVLink_sys_status_message(
            present, present, healthy, 0, 16800, -1, -1, 0, 0, 0, 0, 0, 0
        )

    def extended_sys_state_message(self) -> Message:
        return mavlink.MAVLink_extended_sys_state_message(
            mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.landed)
        )

    def autopilot_version_message(self) -> Message:
        major, minor, patch = _SW_VERSION[self.config.flavour]
        official = 0xFF  # FIRMWARE_VERSION_TYPE_OFFICIAL
        version = (major << 24) | (minor << 16) | (patch << 8) | official
        return mavlink.MAVLink_autopilot_version_message(
            _CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.config.system_id,
        )  # fmt: skip

    def position_target_message(self, time_ms: int) -> Message | None:
        """POSITION_TARGET_LOCAL_NED: the echo of the latest setpoint (None before one)."""
        if self.target is None:
            return None
        n, e, d = self.target
        return mavlink.MAVLink_position_target_local_ned_message(
            time_ms & 0xFFFFFFFF, mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY_TYPE_MASK,
            n, e, d, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        )  # fmt: skip


def _flag(value: object) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"not true or false: {value!r}")
    return value


def _ms(value: object) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ValueError(f"not a count of ms >= 0: {value!r}")
    return value


def _point(value: object) -> tuple[float, float, float]:
    n, e, d = finite_vector(value, 3)
    return n, e, d


def ping_reply(msg: Message) -> Message | None:
    """The answer to a PING request (target 0/0, as MAVSDK sends): the same time and sequence,
    addressed to the sender; None for a PING that is itself an answer."""
    if msg.target_system != 0 or msg.target_component != 0:
        return None
    return mavlink.MAVLink_ping_message(
        msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
    )


def _text(severity: int, text: str) -> Message:
    return mavlink.MAVLink_statustext_message(severity, text.encode()[:50])


def _geodetic(origin: Origin, n: float, e: float, d: float) -> tuple[int, int, int]:
    """(lat, lon) in degE7 and altitude AMSL in mm of local NED (n, e, d) [m]: the local
    tangent plane at ``origin`` (flat-earth; exact enough over a few km)."""
    lat = origin.lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = origin.lon_deg + math.degrees(
        e / (EARTH_RADIUS_M * math.cos(math.radians(origin.lat_deg)))
    )
    return round(lat * 1e7), round(lon * 1e7), round((origin.alt_m - d) * 1000.0)


def position_messages(
    time_ms: int,
    position: tuple[float, float, float],
    velocity: tuple[float, float, float],
    origin: Origin = GEODETIC_ORIGIN,
    full: bool = True,
) -> list[Message]:
    """LOCAL_POSITION_NED and, with ``full``, GLOBAL_POSITION_INT of one vehicle state and
    ATTITUDE (level, facing north)."""
    n, e, d = position
    vn, ve, vd = velocity
    t = time_ms & 0xFFFFFFFF
    local = mavlink.MAVLink_local_position_ned_message(t, n, e, d, vn, ve, vd)
    if not full:
        return [local]
    lat, lon, alt = _geodetic(origin, n, e, d)
    cms = [max(-32768, min(32767, round(v * 100.0))) for v in velocity]
    return [
        local,
        mavlink.MAVLink_global_position_int_message(
            t, lat, lon, alt, round(-d * 1000.0), cms[0], cms[1], cms[2], 0
        ),
        mavlink.MAVLink_attitude_message(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    ]


def home_message(origin: Origin, home_ned: tuple[float, float, float]) -> Message:
    """HOME_POSITION at local NED ``home_ned`` (where the vehicle booted)."""
    lat, lon, alt = _geodetic(origin, *home_ned)
    n, e, d = home_ned
    return mavlink.MAVLink_home_position_message(
        lat, lon, alt, n, e, d, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0
    )
