"""The autopilot protocol as the agent speaks it: flight modes of PX4 and ArduPilot, and the
arming / offboard sequence (:class:`Sequencer`), a pure state machine over messages and time.

Modes.  The agent needs three: *offboard* (the vehicle follows our setpoints: PX4 OFFBOARD,
ArduCopter GUIDED), *hold* (PX4 AUTO.LOITER, ArduCopter LOITER) and *land* (PX4 AUTO.LAND,
ArduCopter LAND).  HEARTBEAT.custom_mode encodes them per autopilot: PX4 puts its main mode in
bits 16..23 and its sub mode in bits 24..31 (``px4_custom_mode.h``); ArduCopter uses its mode
number.  MAV_CMD_DO_SET_MODE carries the same with param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
param2 = PX4 main mode or ArduCopter mode number, param3 = PX4 sub mode.  The emulator
(:mod:`netsim.vehicle.autopilot`) uses these tables too, so both sides agree by construction.

Sequence (:class:`Sequencer`, driven by :class:`agent.mavlink.link.VehicleLink`):

1. wait for the autopilot's HEARTBEAT; its ``autopilot`` field says PX4 or ArduPilot;
2. when asked to engage (``swarm agent --arm``) and a position is known, stream setpoints at
   the current position for :data:`STREAM_BEFORE_S` (PX4 refuses offboard without a stream);
3. MAV_CMD_COMPONENT_ARM_DISARM (skipped when the HEARTBEAT already says armed), then
   MAV_CMD_DO_SET_MODE to offboard / GUIDED (skipped when already in it);
4. each command waits for its COMMAND_ACK: no answer within :data:`ACK_TIMEOUT_S` is re-sent
   (confirmation + 1), TEMPORARILY_REJECTED is retried after :data:`RETRY_S` (streaming on),
   both at most :data:`MAX_TRIES` times; DENIED, FAILED or UNSUPPORTED end it at once;
5. engaged; from then on a HEARTBEAT saying disarmed or another mode (a failsafe, an operator)
   is reported and respected: the agent does not re-arm or take control back by itself.  One
   exception: until a HEARTBEAT has said armed and in offboard, the engagement rests on what
   the vehicle said before our commands took effect; a vehicle taken over in its failsafe hold
   may land and disarm in between, and is then armed again, once (step 3).

Every refusal is one log line naming the command, the result and the autopilot's last
STATUSTEXT, and stays in :meth:`Sequencer.status` (the agent's status/telemetry).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

from agent.mavlink.setup import mavlink

__all__ = [
    "ACK_TIMEOUT_S",
    "MAX_TRIES",
    "RETRY_S",
    "STREAM_BEFORE_S",
    "Flavour",
    "Mode",
    "Phase",
    "Request",
    "Sequencer",
    "custom_mode_for",
    "flavour_of",
    "mode_from_command",
    "mode_name",
    "mode_of",
    "result_name",
    "set_mode_params",
]

STREAM_BEFORE_S = 0.5  #: setpoints streamed at the current position before arming
ACK_TIMEOUT_S = 1.0  #: a command without COMMAND_ACK this long is sent again
RETRY_S = 1.0  #: wait after TEMPORARILY_REJECTED before trying again
MAX_TRIES = 5  #: sends of one command before giving up
GRACE_S = 0.5  #: after our mode change, heartbeats this young may still show the old state


class Flavour(StrEnum):
    """The autopilot software, from HEARTBEAT.autopilot."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Mode(StrEnum):
    """The flight modes the swarm uses (module docstring)."""

    HOLD = "hold"
    OFFBOARD = "offboard"
    LAND = "land"


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


# PX4_CUSTOM_MAIN_MODE_* and PX4_CUSTOM_SUB_MODE_AUTO_* (px4_custom_mode.h)
_PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
             7: "STABILIZED", 8: "RATTITUDE"}  # fmt: skip
_PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                 8: "FOLLOW_TARGET", 9: "PRECLAND"}  # fmt: skip
# ArduCopter flight mode numbers (ArduCopter/mode.h)
_COPTER = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
           9: "LAND", 16: "POSHOLD", 17: "BRAKE"}  # fmt: skip

_CUSTOM_MODES: dict[Flavour, dict[Mode, int]] = {
    Flavour.PX4: {Mode.HOLD: _px4(4, 3), Mode.OFFBOARD: _px4(6), Mode.LAND: _px4(4, 6)},
    Flavour.ARDUPILOT: {Mode.HOLD: 5, Mode.OFFBOARD: 4, Mode.LAND: 9},
}


#: other custom modes that mean one of ours (MAVSDK's hold on ArduCopter asks for BRAKE)
_ALIASES: dict[Flavour, dict[int, Mode]] = {
    Flavour.PX4: {},
    Flavour.ARDUPILOT: {17: Mode.HOLD, 16: Mode.HOLD},  # BRAKE, POSHOLD
}


def flavour_of(autopilot: int) -> Flavour | None:
    """The :class:`Flavour` of a HEARTBEAT.autopilot value, or None for any other."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return Flavour.PX4
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Flavour.ARDUPILOT
    return None


def custom_mode_for(flavour: Flavour, mode: Mode) -> int:
    """HEARTBEAT.custom_mode of ``mode`` on ``flavour``."""
    return _CUSTOM_MODES[flavour][mode]


def mode_of(flavour: Flavour, custom_mode: int) -> Mode | None:
    """The :class:`Mode` a HEARTBEAT.custom_mode means, None for modes the swarm does not use."""
    for mode, value in _CUSTOM_MODES[flavour].items():
        if value == custom_mode:
            return mode
    return _ALIASES[flavour].get(custom_mode)


def mode_name(flavour: Flavour | None, custom_mode: int) -> str:
    """The autopilot's own name of a custom_mode (``AUTO.LOITER``, ``GUIDED``, ...)."""
    if flavour is Flavour.PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = _PX4_MAIN.get(main, f"main {main}")
        return f"{name}.{_PX4_AUTO_SUB.get(sub, sub)}" if main == 4 else name
    if flavour is Flavour.ARDUPILOT:
        return _COPTER.get(custom_mode, f"mode {custom_mode}")
    return f"custom_mode {custom_mode}"


def set_mode_params(flavour: Flavour, mode: Mode) -> tuple[float, float, float]:
    """param1..3 of MAV_CMD_DO_SET_MODE that selects ``mode``."""
    custom = custom_mode_for(flavour, mode)
    enabled = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if flavour is Flavour.PX4:
        return enabled, float((custom >> 16) & 0xFF), float((custom >> 24) & 0xFF)
    return enabled, float(custom), 0.0


def mode_from_command(flavour: Flavour, param1: float, param2: float, param3: float) -> int | None:
    """The custom_mode a MAV_CMD_DO_SET_MODE asks for, or None when it is not a custom mode
    (param1 without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) or not whole numbers."""
    if not all(math.isfinite(p) and p == int(p) and 0 <= p <= 255 for p in (param1, param2)):
        return None  # NaN (MAVLink's "unused"), fractions, out of range
    if not int(param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    if flavour is Flavour.PX4 and not (math.isfinite(param3) and param3 == int(param3)):
        param3 = 0.0  # no sub mode
    if flavour is Flavour.PX4:
        return _px4(int(param2), int(param3) & 0xFF)
    return int(param2)


def result_name(result: int) -> str:
    """``MAV_RESULT_DENIED`` etc. for a COMMAND_ACK result."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT {result}"


# --- the sequence ------------------------------------------------------------------------------


class Phase(StrEnum):
    """Where the agent is in the sequence (module docstring)."""

    WAITING = "waiting_heartbeat"  #: no autopilot HEARTBEAT yet
    IDLE = "idle"  #: heard the autopilot; not asked to engage (or no position yet)
    STREAMING = "streaming"  #: setpoints at the current position before arming
    ARMING = "arming"  #: MAV_CMD_COMPONENT_ARM_DISARM sent, waiting for its ACK
    SWITCHING = "switching"  #: MAV_CMD_DO_SET_MODE sent, waiting for its ACK
    ENGAGED = "engaged"  #: armed and in offboard / GUIDED
    REFUSED = "refused"  #: the autopilot refused (or never answered); the agent gave up
    RELEASED = "released"  #: was engaged; the autopilot or an operator took control


@dataclass(frozen=True, slots=True)
class Request:
    """A COMMAND_LONG to send: the command, its 7 params and the confirmation counter."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirmation: int


def _seven(*p: float) -> tuple[float, float, float, float, float, float, float]:
    q = (*p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[:7]
    return (q[0], q[1], q[2], q[3], q[4], q[5], q[6])


class Sequencer:
    """The agent's arming / offboard sequence (module docstring).  Feed it the autopilot's
    HEARTBEATs, COMMAND_ACKs and STATUSTEXTs; call :meth:`poll` on every loop round and send
    the :class:`Request` it returns.  ``now_s`` is any monotonic clock [s]."""

    def __init__(self, log: Callable[[str], None]) -> None:
        self.log = log
        self.phase = Phase.WAITING
        self.flavour: Flavour | None = None
        self.autopilot_type: int | None = None  #: HEARTBEAT.autopilot as heard
        self.armed = False
        self.custom_mode: int | None = None
        self.refusal: str | None = None  #: why the sequence ended without engaging
        self.released: str | None = None  #: why the vehicle is no longer engaged
        self.last_text: str | None = None  #: the autopilot's latest STATUSTEXT
        self.wanted = False
        self._have_position = False
        self._since_s = 0.0  #: when the current phase began
        self._sent_s = 0.0  #: when the pending command was last sent
        self._retry_at_s: float | None = None  #: TEMPORARILY_REJECTED: when to try again
        self._pending: Request | None = None
        self._tries = 0
        self._confirmed = False  #: a HEARTBEAT said armed and in offboard since we engaged
        self._rearmed = False  #: armed again once, the vehicle disarmed before confirming

    # -- inputs

    def request(self, now_s: float) -> None:
        """Ask to arm and switch to offboard / GUIDED (``--arm``)."""
        self.wanted = True
        if self.phase is Phase.IDLE:
            self._advance(now_s)

    def on_heartbeat(self, now_s: float, autopilot: int, base_mode: int, custom_mode: int) -> None:
        """A HEARTBEAT from the vehicle's autopilot component."""
        self.autopilot_type = autopilot
        self.flavour = flavour_of(autopilot)
        self.armed = bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.custom_mode = (
            custom_mode if base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
        )
        if self.phase is Phase.WAITING:
            self.phase = Phase.IDLE
            self.log(f"autopilot: {self._describe()}")
            if self.wanted:
                self._advance(now_s)
        elif (self.phase is Phase.ARMING and self.armed) or (
            self.phase is Phase.SWITCHING and self._in_offboard()
        ):  # done, though its COMMAND_ACK was lost: go on
            self._pending = None
            self._advance(now_s)
        elif self.phase is Phase.ENGAGED and now_s - self._since_s >= GRACE_S:
            if self.armed and self._in_offboard():
                self._confirmed = True
            elif not self.armed and not self._confirmed and not self._rearmed:
                # engaged on an "armed" the vehicle left before our mode change took effect:
                # taken over in its failsafe hold, it landed and disarmed meanwhile (a
                # restarted robot in the soak).  The sequence is not over: arm it, once
                self._rearmed = True
                self.log("autopilot: the vehicle disarmed before it was seen engaged; arming again")
                self._enter(Phase.ARMING, now_s)
                self._queue(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            elif not self.armed:
                self._release("the vehicle disarmed")
            elif not self._in_offboard():
                self._release(f"the vehicle left offboard: now {self._mode_text()}")

    def on_position(self, now_s: float) -> None:
        """A position arrived (the stream before arming needs one)."""
        if not self._have_position:
            self._have_position = True
            if self.phase is Phase.IDLE and self.wanted:
                self._advance(now_s)

    def on_statustext(self, text: str) -> None:
        self.last_text = text

    def on_ack(self, now_s: float, command: int, result: int) -> None:
        """A COMMAND_ACK; ignored unless it answers the command we wait for."""
        pending = self._pending
        if pending is None or command != pending.command or self._retry_at_s is not None:
            return
        if result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._sent_s = now_s  # it is working on it: wait a full timeout again
            return
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._pending = None
            if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = True
            else:
                assert self.flavour is not None
                self.custom_mode = custom_mode_for(self.flavour, Mode.OFFBOARD)
            self._advance(now_s)
            return
        what = self._command_text(command)
        if result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and self._tries < MAX_TRIES:
            self._retry_at_s = now_s + RETRY_S  # keep streaming; try again
            return
        self._refuse(
            f"{what} refused: {result_name(result)}"
            + (f" after {self._tries} tries" if self._tries > 1 else "")
        )

    # -- outputs

    def poll(self, now_s: float) -> Request | None:
        """The command to send now (a first send or a retry), or None."""
        if self.phase is Phase.STREAMING and now_s - self._since_s >= STREAM_BEFORE_S:
            self._advance(now_s)
        pending = self._pending
        if pending is None or self.phase not in (Phase.ARMING, Phase.SWITCHING):
            return None
        if self._retry_at_s is not None:
            if now_s < self._retry_at_s:
                return None
            self._retry_at_s = None
            return self._send(now_s)
        if self._tries == 0:
            return self._send(now_s)
        if now_s - self._sent_s >= ACK_TIMEOUT_S:
            if self._tries >= MAX_TRIES:
                what = self._command_text(pending.command)
                self._refuse(f"{what}: no COMMAND_ACK after {self._tries} tries")
                return None
            return self._send(now_s)
        return None

    @property
    def streams_before_arming(self) -> bool:
        """Whether setpoints at the current position should go out now: from the start of the
        stream until the mode change is asked for (the runtime streams after that itself in
        realtime; in lockstep nothing may be sent between engagement and step 0)."""
        return self.phase in (Phase.STREAMING, Phase.ARMING)

    @property
    def engaged(self) -> bool:
        return self.phase is Phase.ENGAGED

    def status(self) -> dict[str, object]:
        """The agent's status/telemetry field ``autopilot``."""
        return {
            "phase": self.phase.value,
            "autopilot": self.flavour.value if self.flavour else self.autopilot_type,
            "armed": self.armed,
            "mode": None if self.custom_mode is None else self._mode_text(),
            "refusal": self.refusal,
            "released": self.released,
        }

    # -- internals

    def _advance(self, now_s: float) -> None:
        """Move on from wherever the sequence is, as far as it can go without an answer."""
        if not self.wanted or self.phase in (Phase.WAITING, Phase.REFUSED, Phase.RELEASED):
            return
        if self.flavour is None:
            self._refuse(
                f"autopilot type {self.autopilot_type}: not PX4 or ArduPilot, "
                "no offboard mode known"
            )
            return
        if self.phase is Phase.IDLE:
            if not self._have_position:
                return
            self._enter(Phase.STREAMING, now_s)
            return
        if self.phase is Phase.STREAMING and now_s - self._since_s < STREAM_BEFORE_S:
            return
        if not self.armed:
            if self.phase is not Phase.ARMING:
                self._enter(Phase.ARMING, now_s)
                self._queue(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            return
        if not self._in_offboard():
            if self.phase is not Phase.SWITCHING:
                self._enter(Phase.SWITCHING, now_s)
                self._queue(
                    mavlink.MAV_CMD_DO_SET_MODE, *set_mode_params(self.flavour, Mode.OFFBOARD)
                )
            return
        self._enter(Phase.ENGAGED, now_s)
        self._confirmed = False
        self.log(f"autopilot: armed and in {self._mode_text()}")

    def _enter(self, phase: Phase, now_s: float) -> None:
        self.phase = phase
        self._since_s = now_s

    def _queue(self, command: int, *params: float) -> None:
        self._pending = Request(command, _seven(*params), 0)
        self._tries = 0
        self._retry_at_s = None

    def _send(self, now_s: float) -> Request:
        assert self._pending is not None
        request = Request(self._pending.command, self._pending.params, self._tries)
        self._tries += 1
        self._sent_s = now_s
        return request

    def _refuse(self, why: str) -> None:
        said = f" (autopilot: {self.last_text!r})" if self.last_text else ""
        self.refusal = why + said
        self.phase = Phase.REFUSED
        self._pending = None
        self.log(f"autopilot: {self.refusal}; not flying")

    def _release(self, why: str) -> None:
        self.released = why
        self.phase = Phase.RELEASED
        self.log(f"autopilot: {why}; not taking control back")

    def _in_offboard(self) -> bool:
        return (
            self.flavour is not None
            and self.custom_mode is not None
            and mode_of(self.flavour, self.custom_mode) is Mode.OFFBOARD
        )

    def _mode_text(self) -> str:
        return mode_name(self.flavour, self.custom_mode or 0)

    def _command_text(self, command: int) -> str:
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return "arming"
        assert self.flavour is not None
        offboard = custom_mode_for(self.flavour, Mode.OFFBOARD)
        return f"switching to {mode_name(self.flavour, offboard)}"

    def _describe(self) -> str:
        name = self.flavour.value if self.flavour else f"type {self.autopilot_type}"
        armed = "armed" if self.armed else "disarmed"
        return f"{name}, {armed}, mode {self._mode_text()}"
