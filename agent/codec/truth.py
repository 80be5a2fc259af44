"""Wire format of ``.../truth``: where the vehicles really are (simulation only).

Little-endian, no padding::

    header  u8  version (= 1)
            i64 stamp: the step k in lockstep, the emulator's time_boot_ms in realtime
            u32 count
    count x u32 vehicle index
            f64 north_m
            f64 east_m

13 + 20 * count bytes, exactly.  A sample may carry any subset of the vehicles; indices are
unique within a sample.  In lockstep the emulator publishes, for each vehicle update caused by a
setpoint for step k, that vehicle at stamp k+1 (updates with the same stamp that arrive in the
same loop round share one sample), and every vehicle at stamp 0 until it gets its first
setpoint.  In realtime it publishes all of its vehicles at the telemetry rate.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

TRUTH_VERSION = 1
_HEADER = struct.Struct("<BqI")
_ITEM = struct.Struct("<Idd")
_U32_MAX = 0xFFFFFFFF

TruthItem = tuple[int, float, float]  #: (vehicle_index, north_m, east_m)


def encode_truth(step_or_time_ms: int, items: Sequence[TruthItem]) -> bytes:
    """The payload for one truth sample.  Raises ValueError on a negative or oversized stamp,
    an index outside uint32, a repeated index or a non-finite coordinate."""
    if not 0 <= step_or_time_ms < 2**63:
        raise ValueError(f"truth stamp must be in 0..2**63-1, got {step_or_time_ms}")
    out = bytearray(_HEADER.pack(TRUTH_VERSION, step_or_time_ms, len(items)))
    seen: set[int] = set()
    for index, north_m, east_m in items:
        if not 0 <= index <= _U32_MAX:
            raise ValueError(f"vehicle index must fit in uint32, got {index}")
        if index in seen:
            raise ValueError(f"vehicle {index} appears twice in one truth sample")
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            raise ValueError(f"vehicle {index}: non-finite position ({north_m}, {east_m})")
        seen.add(index)
        out += _ITEM.pack(index, north_m, east_m)
    return bytes(out)


def decode_truth(payload: bytes) -> tuple[int, list[TruthItem]]:
    """(stamp, [(vehicle_index, north_m, east_m), ...]) of a truth payload.  Raises ValueError
    on a wrong version, a length that does not match the count, a negative stamp, a repeated
    index or a non-finite coordinate."""
    data = bytes(payload)
    if len(data) < _HEADER.size:
        raise ValueError(f"truth payload too short: {len(data)} bytes")
    version, stamp, count = _HEADER.unpack_from(data, 0)
    if version != TRUTH_VERSION:
        raise ValueError(f"truth payload version {version}, expected {TRUTH_VERSION}")
    if stamp < 0:
        raise ValueError(f"negative truth stamp {stamp}")
    expected = _HEADER.size + count * _ITEM.size
    if len(data) != expected:
        raise ValueError(f"truth payload of {len(data)} bytes, expected {expected} for {count}")
    items: list[TruthItem] = []
    seen: set[int] = set()
    for index, north_m, east_m in _ITEM.iter_unpack(data[_HEADER.size :]):
        if index in seen:
            raise ValueError(f"vehicle {index} appears twice in one truth sample")
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            raise ValueError(f"vehicle {index}: non-finite position")
        seen.add(index)
        items.append((index, north_m, east_m))
    return stamp, items
