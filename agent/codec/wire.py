"""The binary wire format of what robots say to each other: a versioned, strict, lossless codec.

Three payload kinds share one 8-byte header ``magic "SWRM" | version u8 | kind u8 | flags
u16``, all little-endian (flags 0 unless said otherwise below):

* ``KIND_MESSAGE``: one :class:`~agent.core.messages.RobotMessage` (what ``.../agent/<i>/tx``
  carries).  Body: ``sender u32, step i64, position 2 x f64, degree u32, progress f64,
  overspeed (x, z) 2 x f64, velocity (x, z) 2 x f64, region_stamp i64, region_progress f64,
  region_progress_prev f64, flood_n u32, age_width u8`` (101 bytes), then ``flood_n`` ages of
  ``age_width`` bytes (2: u16, 4: u32; the all-ones value of the width is
  :data:`agent.core.consensus.UNKNOWN_AGE`), then ``flood_n x 3`` f64 flood values (n_j, d_j, e_j).
  Header flag bit 0 (:data:`FLAG_PLAN`): a waypoint plan flooded along (teleoperated
  waypoints, :mod:`agent.core.plan`) follows: ``revision u32, length u32, seal_length u8``,
  ``length`` bytes of UTF-8 JSON waypoints (:func:`agent.codec.mission.trajectory_from_list`)
  and ``seal_length`` (0 or 64) bytes of the mission server's seal
  (:mod:`agent.codec.plan_seal`).  Without a plan the bytes are exactly those of a message
  without the extension.
* ``KIND_BATCH``: what the relay hands robot i for one step (``.../agent/<i>/rx``): ``step i64,
  count u32``, then ``count`` times ``length u32`` + a complete ``KIND_MESSAGE`` payload (with
  its own header), so the relay forwards the bytes it received untouched.
* ``KIND_TICK``: a lockstep clock tick (``.../clock``): ``step i64, flags u8`` and, when flag
  bit 0 is set, ``broadcast f64`` (the operator's true region pose for the baselines).

Every float is IEEE float64, so a decoded message equals the encoded one bit for bit (the
lockstep equivalence with the in-process simulator depends on it).  Flood ages take u16 unless
an age does not fit.  :func:`decode_message`, :func:`decode_batch` and :func:`decode_tick`
check the magic, version, kind, every declared count against
:data:`agent.core.limits.MAX_ROBOTS`, the exact total length (no truncation, no trailing bytes),
the payload size against :data:`MAX_PAYLOAD` and the values (finite where the core needs them
finite); anything else raises :class:`WireError`.
"""

from __future__ import annotations

import functools
import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agent.codec.mission import reject_constant, trajectory_from_list, waypoints_json
from agent.core.consensus import UNKNOWN_AGE, ConsensusState, FloodTable
from agent.core.limits import MAX_ROBOTS  # a flood table, a batch: at most a mission's robots
from agent.core.messages import RobotMessage
from agent.core.plan import Plan

MAGIC = b"SWRM"
VERSION = 1
KIND_MESSAGE = 1
KIND_BATCH = 2
KIND_TICK = 3
#: header flag of a message that carries a flooded waypoint plan
FLAG_PLAN = 1

#: largest payload any decoder accepts, in bytes
MAX_PAYLOAD = 16 * 1024 * 1024

_HEADER = struct.Struct("<4sBBH")
_MESSAGE = struct.Struct("<IqddIdddddqddIB")
_BATCH = struct.Struct("<qI")
_LENGTH = struct.Struct("<I")
_TICK = struct.Struct("<qB")
_F64 = struct.Struct("<d")
_PLAN = struct.Struct("<IIB")
_SEAL_SIZES = (0, 64)

_AGE_DTYPES: dict[int, np.dtype[np.unsignedinteger]] = {2: np.dtype("<u2"), 4: np.dtype("<u4")}
_AGE_UNKNOWN = {2: 0xFFFF, 4: 0xFFFF_FFFF}
_INT32_MAX = 2**31 - 1
_UINT32_MAX = 2**32 - 1
_I64_MIN, _I64_MAX = -(2**63), 2**63 - 1


class WireError(ValueError):
    """A payload that is not a valid encoding (or a value that cannot be encoded)."""


@dataclass(frozen=True, slots=True)
class RxBatch:
    """What robot i hears in one step: the relay's step and the messages, raw and decoded."""

    step: int
    messages: tuple[RobotMessage, ...]
    plans: tuple[Plan | None, ...] = ()  #: the flooded plan each message carried, if any


@dataclass(frozen=True, slots=True)
class Tick:
    """Lockstep clock tick: compute step ``step``; ``broadcast`` is the operator's region pose."""

    step: int
    broadcast: float | None = None


# ----------------------------------------------------------------------------------------
# header


def _header(kind: int, flags: int = 0) -> bytes:
    return _HEADER.pack(MAGIC, VERSION, kind, flags)


def peek_kind(payload: bytes) -> int:
    """The kind of a payload after checking its header (raises WireError)."""
    return _check_header(payload, None, FLAG_PLAN)


def _check_header(payload: bytes | memoryview, kind: int | None, allowed_flags: int = 0) -> int:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise WireError(f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD:
        raise WireError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    if len(payload) < _HEADER.size:
        raise WireError(f"truncated header: {len(payload)} bytes")
    magic, version, got, reserved = _HEADER.unpack_from(payload, 0)
    if magic != MAGIC:
        raise WireError(f"bad magic {bytes(magic)!r}")
    if version != VERSION:
        raise WireError(f"unsupported version {version} (this build speaks {VERSION})")
    if reserved & ~allowed_flags:
        raise WireError("reserved header bits set")
    if kind is not None and got != kind:
        raise WireError(f"expected payload kind {kind}, got {got}")
    return got


# ----------------------------------------------------------------------------------------
# messages


def _i64(value: int, name: str) -> int:
    if not _I64_MIN <= value <= _I64_MAX:
        raise WireError(f"{name} {value} does not fit in 64 bits")
    return value


def _u32(value: int, name: str) -> int:
    if not 0 <= value <= _UINT32_MAX:
        raise WireError(f"{name} {value} does not fit in an unsigned 32-bit integer")
    return value


def _age_width(ages: np.ndarray) -> int:
    known = ages[ages != UNKNOWN_AGE]
    if known.size and (int(known.min()) < 0 or int(known.max()) > _INT32_MAX):
        raise WireError("flood ages must be in 0..2**31-1")
    return 2 if not known.size or int(known.max()) < _AGE_UNKNOWN[2] else 4


def encode_message(message: RobotMessage, plan: Plan | None = None) -> bytes:
    """The ``KIND_MESSAGE`` payload of ``message``, with ``plan`` flooded along if given
    (raises WireError if it cannot be encoded)."""
    flood = message.flood
    ages = np.asarray(flood.ages)
    values = np.asarray(flood.values, dtype=np.float64)
    n = ages.shape[0]
    if ages.ndim != 1 or values.shape != (n, 3):
        raise WireError(f"flood table shapes {ages.shape} and {values.shape} do not match")
    if n > MAX_ROBOTS:
        raise WireError(f"flood table of {n} robots exceeds {MAX_ROBOTS}")
    if bool(np.isnan(values).any()):
        raise WireError("flood values must not be NaN")
    for value, name in (
        (message.overspeed.x, "overspeed.x"),
        (message.overspeed.z, "overspeed.z"),
        (message.velocity.x, "velocity.x"),
        (message.velocity.z, "velocity.z"),
        (message.region_progress, "region_progress"),
        (message.region_progress_prev, "region_progress_prev"),
    ):
        _finite(float(value), name)
    width = _age_width(ages)
    wire_ages = ages.astype(np.int64)
    wire_ages[ages == UNKNOWN_AGE] = _AGE_UNKNOWN[width]
    try:
        body = _MESSAGE.pack(
            _u32(message.sender, "sender"),
            _i64(message.step, "step"),
            float(message.position[0]),
            float(message.position[1]),
            _u32(message.degree, "degree"),
            float(message.progress),
            float(message.overspeed.x),
            float(message.overspeed.z),
            float(message.velocity.x),
            float(message.velocity.z),
            _i64(message.region_stamp, "region_stamp"),
            float(message.region_progress),
            float(message.region_progress_prev),
            n,
            width,
        )
    except struct.error as exc:  # a non-number where a number belongs
        raise WireError(f"cannot encode message: {exc}") from exc
    parts = [
        _header(KIND_MESSAGE, 0 if plan is None else FLAG_PLAN),
        body,
        wire_ages.astype(_AGE_DTYPES[width]).tobytes(),
        values.astype("<f8").tobytes(),
    ]
    if plan is not None:
        parts.append(_encode_plan(plan))
    return b"".join(parts)


def _encode_plan(plan: Plan) -> bytes:
    text = waypoints_json(plan.trajectory)
    if len(plan.seal) not in _SEAL_SIZES:
        raise WireError(f"plan seal: {len(plan.seal)} bytes, expected 0 or 64")
    header = _PLAN.pack(_u32(plan.revision, "plan revision"), len(text), len(plan.seal))
    return header + text + plan.seal


def _decode_plan(view: memoryview) -> Plan:
    """The plan trailer occupying exactly ``view``."""
    if len(view) < _PLAN.size:
        raise WireError(f"truncated plan: {len(view)} bytes")
    revision, length, seal_length = _PLAN.unpack_from(view, 0)
    if seal_length not in _SEAL_SIZES:
        raise WireError(f"plan seal: {seal_length} bytes, expected 0 or 64")
    expected = _PLAN.size + length + seal_length
    if len(view) != expected:
        kind = "truncated" if len(view) < expected else "oversized"
        raise WireError(f"{kind} plan: {len(view)} bytes, expected {expected}")
    end = _PLAN.size + length
    return _plan_of(revision, bytes(view[_PLAN.size : end]), bytes(view[end:]))


@functools.lru_cache(maxsize=16)
def _plan_of(revision: int, text: bytes, seal: bytes) -> Plan:
    """The plan of a trailer's JSON.  Memoised: a flooded plan arrives in every neighbour's
    broadcast for many steps, and validating its waypoints costs milliseconds each time.
    (Plans are frozen; a failed decode raises again each time, as it is not cached.)"""
    try:
        data = json.loads(text.decode("utf-8"), parse_constant=reject_constant)
        return Plan(revision, trajectory_from_list(data), seal)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:  # MissionError included
        raise WireError(f"plan: {exc}") from exc


def _finite(value: float, name: str) -> float:
    if not math.isfinite(value):
        raise WireError(f"{name} must be finite, got {value!r}")
    return value


def _decode_message_at(
    payload: bytes | memoryview, start: int, end: int
) -> tuple[RobotMessage, Plan | None]:
    """Decode the message (and plan) occupying exactly payload[start:end] (header included)."""
    view = memoryview(payload)[start:end]
    _check_header(view, KIND_MESSAGE, FLAG_PLAN)
    has_plan = bool(_HEADER.unpack_from(view, 0)[3] & FLAG_PLAN)
    fixed = _HEADER.size + _MESSAGE.size
    if len(view) < fixed:
        raise WireError(f"truncated message: {len(view)} bytes, need at least {fixed}")
    (
        sender,
        step,
        px,
        py,
        degree,
        progress,
        ox,
        oz,
        vx,
        vz,
        region_stamp,
        region_progress,
        region_progress_prev,
        n,
        width,
    ) = _MESSAGE.unpack_from(view, _HEADER.size)
    if width not in _AGE_DTYPES:
        raise WireError(f"flood age width must be 2 or 4, got {width}")
    if n > MAX_ROBOTS:
        raise WireError(f"flood table of {n} robots exceeds {MAX_ROBOTS}")
    expected = fixed + n * width + n * 24
    plan = None
    if has_plan:
        if len(view) <= expected:
            raise WireError("plan flag set but no plan follows the message")
        plan = _decode_plan(view[expected:])
        view = view[:expected]
    if len(view) != expected:
        kind = "truncated" if len(view) < expected else "oversized"
        raise WireError(f"{kind} message: {len(view)} bytes, expected {expected}")
    for value, name in (
        (px, "position.x"),
        (py, "position.y"),
        (progress, "progress"),
        (ox, "overspeed.x"),
        (oz, "overspeed.z"),
        (vx, "velocity.x"),
        (vz, "velocity.z"),
        (region_progress, "region_progress"),
        (region_progress_prev, "region_progress_prev"),
    ):
        _finite(value, name)
    raw_ages = np.frombuffer(view, dtype=_AGE_DTYPES[width], count=n, offset=fixed)
    unknown = raw_ages == _AGE_UNKNOWN[width]
    if width == 4 and bool(np.any(raw_ages[~unknown] > _INT32_MAX)):
        raise WireError("flood age beyond 2**31-1")
    ages = raw_ages.astype(np.int32)
    ages[unknown] = UNKNOWN_AGE
    values = (
        np.frombuffer(view, dtype="<f8", count=3 * n, offset=fixed + n * width)
        .astype(np.float64)
        .reshape(n, 3)
    )
    if bool(np.isnan(values).any()):
        raise WireError("flood values must not be NaN")
    try:
        message = RobotMessage(
            sender=sender,
            step=step,
            position=(px, py),
            degree=degree,
            progress=progress,
            overspeed=ConsensusState(ox, oz),
            velocity=ConsensusState(vx, vz),
            flood=FloodTable(ages, values),
            region_stamp=region_stamp,
            region_progress=region_progress,
            region_progress_prev=region_progress_prev,
        )
    except ValueError as exc:
        raise WireError(f"invalid message: {exc}") from exc
    return message, plan


def decode_message(payload: bytes) -> RobotMessage:
    """The RobotMessage of a ``KIND_MESSAGE`` payload (raises WireError)."""
    return decode_message_plan(payload)[0]


def decode_message_plan(payload: bytes) -> tuple[RobotMessage, Plan | None]:
    """The RobotMessage of a ``KIND_MESSAGE`` payload and the plan it floods, if any (raises
    WireError)."""
    _check_header(payload, KIND_MESSAGE, FLAG_PLAN)
    return _decode_message_at(payload, 0, len(payload))


# ----------------------------------------------------------------------------------------
# rx batches


def encode_batch(step: int, messages: Sequence[bytes]) -> bytes:
    """A ``KIND_BATCH`` payload from already-encoded messages (forwarded as they are)."""
    if len(messages) > MAX_ROBOTS:
        raise WireError(f"batch of {len(messages)} messages exceeds {MAX_ROBOTS}")
    parts = [_header(KIND_BATCH), _BATCH.pack(_i64(step, "step"), len(messages))]
    for m in messages:
        parts.append(_LENGTH.pack(len(m)))
        parts.append(bytes(m))
    out = b"".join(parts)
    if len(out) > MAX_PAYLOAD:
        raise WireError(f"batch of {len(out)} bytes exceeds {MAX_PAYLOAD}")
    return out


def encode_batch_messages(step: int, messages: Sequence[RobotMessage]) -> bytes:
    """A ``KIND_BATCH`` payload from message values."""
    return encode_batch(step, [encode_message(m) for m in messages])


def decode_batch(payload: bytes) -> RxBatch:
    """The step and messages of a ``KIND_BATCH`` payload (raises WireError)."""
    _check_header(payload, KIND_BATCH)
    pos = _HEADER.size
    if len(payload) < pos + _BATCH.size:
        raise WireError(f"truncated batch: {len(payload)} bytes")
    step, count = _BATCH.unpack_from(payload, pos)
    if count > MAX_ROBOTS:
        raise WireError(f"batch of {count} messages exceeds {MAX_ROBOTS}")
    pos += _BATCH.size
    messages = []
    plans: list[Plan | None] = []
    for index in range(count):
        if len(payload) < pos + _LENGTH.size:
            raise WireError(f"truncated batch: message {index} of {count} missing")
        (length,) = _LENGTH.unpack_from(payload, pos)
        pos += _LENGTH.size
        if len(payload) < pos + length:
            raise WireError(f"truncated batch: message {index} needs {length} bytes")
        try:
            message, plan = _decode_message_at(payload, pos, pos + length)
        except WireError as exc:
            raise WireError(f"batch message {index}: {exc}") from exc
        messages.append(message)
        plans.append(plan)
        pos += length
    if pos != len(payload):
        raise WireError(f"oversized batch: {len(payload) - pos} trailing bytes")
    return RxBatch(step, tuple(messages), tuple(plans) if any(plans) else ())


# ----------------------------------------------------------------------------------------
# clock ticks


def encode_tick(tick: Tick) -> bytes:
    """The ``KIND_TICK`` payload of ``tick``."""
    head = _header(KIND_TICK)
    if tick.broadcast is None:
        return head + _TICK.pack(_i64(tick.step, "step"), 0)
    return head + _TICK.pack(_i64(tick.step, "step"), 1) + _F64.pack(float(tick.broadcast))


def decode_tick(payload: bytes) -> Tick:
    """The Tick of a ``KIND_TICK`` payload (raises WireError)."""
    _check_header(payload, KIND_TICK)
    pos = _HEADER.size
    if len(payload) < pos + _TICK.size:
        raise WireError(f"truncated tick: {len(payload)} bytes")
    step, flags = _TICK.unpack_from(payload, pos)
    if flags & ~1:
        raise WireError(f"unknown tick flags {flags:#x}")
    expected = pos + _TICK.size + (_F64.size if flags & 1 else 0)
    if len(payload) != expected:
        kind = "truncated" if len(payload) < expected else "oversized"
        raise WireError(f"{kind} tick: {len(payload)} bytes, expected {expected}")
    if step < 0:
        raise WireError(f"tick step must be >= 0, got {step}")
    broadcast = None
    if flags & 1:
        (broadcast,) = _F64.unpack_from(payload, pos + _TICK.size)
        _finite(broadcast, "broadcast")
    return Tick(step, broadcast)
