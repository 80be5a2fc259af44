"""agent.codec.wire: lossless round trips (hypothesis) and strict rejection of bad payloads."""

from __future__ import annotations

import struct
from dataclasses import replace

import numpy as np
import pytest
from harness import robot_message
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.codec.wire import (
    MAX_PAYLOAD,
    Tick,
    WireError,
    decode_batch,
    decode_message,
    decode_message_plan,
    decode_tick,
    encode_batch,
    encode_batch_messages,
    encode_message,
    encode_tick,
)
from agent.core.consensus import UNKNOWN_AGE, ConsensusState, FloodTable
from agent.core.limits import MAX_ROBOTS
from agent.core.messages import RobotMessage
from agent.core.plan import Plan, same_pose
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR

finite = st.floats(allow_nan=False, allow_infinity=False)
flood_value = st.floats(allow_nan=False)  # n_j is inf for a robot without neighbours
age = st.one_of(
    st.integers(0, 40), st.integers(0, 2**31 - 1), st.just(UNKNOWN_AGE), st.just(0xFFFF)
)


@st.composite
def flood_tables(draw: st.DrawFn) -> FloodTable:
    n = draw(st.integers(0, 12))
    ages = np.array(draw(st.lists(age, min_size=n, max_size=n)), dtype=np.int32)
    values = np.array(
        draw(st.lists(flood_value, min_size=3 * n, max_size=3 * n)), dtype=np.float64
    ).reshape(n, 3)
    return FloodTable(ages, values)


@st.composite
def messages(draw: st.DrawFn) -> RobotMessage:
    return RobotMessage(
        sender=draw(st.integers(0, 2**32 - 1)),
        step=draw(st.integers(-(2**63), 2**63 - 1)),
        position=(draw(finite), draw(finite)),
        degree=draw(st.integers(0, 2**32 - 1)),
        progress=draw(finite),
        overspeed=ConsensusState(draw(finite), draw(finite)),
        velocity=ConsensusState(draw(finite), draw(finite)),
        flood=draw(flood_tables()),
        region_stamp=draw(st.integers(-(2**63), 2**63 - 1)),
        region_progress=draw(finite),
        region_progress_prev=draw(finite),
    )


def _bits(m: RobotMessage) -> tuple:
    """Every float as its bit pattern: equality that also tells -0.0 from 0.0."""

    def f(x: float) -> bytes:
        return struct.pack("<d", x)

    return (
        m.sender,
        m.step,
        f(m.position[0]),
        f(m.position[1]),
        m.degree,
        f(m.progress),
        f(m.overspeed.x),
        f(m.overspeed.z),
        f(m.velocity.x),
        f(m.velocity.z),
        m.region_stamp,
        f(m.region_progress),
        f(m.region_progress_prev),
        m.flood.ages.tolist(),
        m.flood.values.tobytes(),
    )


@settings(max_examples=300)
@given(messages())
def test_message_round_trip_is_bit_exact(message: RobotMessage) -> None:
    decoded = decode_message(encode_message(message))
    assert decoded == message
    assert _bits(decoded) == _bits(message)
    assert decoded.flood.ages.dtype == np.int32


@settings(max_examples=100)
@given(st.integers(-(2**63), 2**63 - 1), st.lists(messages(), max_size=5))
def test_batch_round_trip(step: int, batch: list[RobotMessage]) -> None:
    decoded = decode_batch(encode_batch_messages(step, batch))
    assert decoded.step == step
    assert [_bits(m) for m in decoded.messages] == [_bits(m) for m in batch]


@given(st.integers(0, 2**63 - 1), st.one_of(st.none(), finite))
def test_tick_round_trip(step: int, broadcast: float | None) -> None:
    assert decode_tick(encode_tick(Tick(step, broadcast))) == Tick(step, broadcast)


def test_small_ages_take_two_bytes_and_large_ones_four() -> None:
    small = encode_message(robot_message(10))
    big_flood = FloodTable.empty(10)
    big_flood.ages[0] = 70_000
    big = encode_message(
        RobotMessage(1, 1, (0.0, 0.0), 0, 0.0, ConsensusState(), ConsensusState(), big_flood)
    )
    assert len(big) - len(small) == 20
    assert decode_message(big).flood.ages[0] == 70_000
    assert decode_message(big).flood.ages[1] == UNKNOWN_AGE


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda b: b[:-1], "truncated"),
        (lambda b: b + b"\0", "oversized"),
        (lambda b: b[:5], "truncated header"),
        (lambda b: b"XXXX" + b[4:], "bad magic"),
        (lambda b: b[:4] + bytes([2]) + b[5:], "unsupported version 2"),
        (lambda b: b[:5] + bytes([3]) + b[6:], "expected payload kind"),
        (lambda b: b[:6] + b"\2\0" + b[8:], "reserved"),
        (lambda b: b[:6] + b"\1\0" + b[8:], "plan flag set but no plan"),
        (lambda b: b"", "truncated header"),
        (lambda b: b[:30], "truncated message"),
    ],
)
def test_bad_messages_are_rejected(mutate, match: str) -> None:
    with pytest.raises(WireError, match=match):
        decode_message(mutate(encode_message(robot_message())))


def test_non_finite_and_absurd_values_are_rejected() -> None:
    good = bytearray(encode_message(robot_message()))
    # position.x sits right after header (8) + sender (4) + step (8)
    bad = good.copy()
    bad[20:28] = struct.pack("<d", float("nan"))
    with pytest.raises(WireError, match=r"position\.x must be finite"):
        decode_message(bytes(bad))
    # an absurd flood count cannot allocate anything: it fails on the length check
    bad = good.copy()
    bad[8 + 96 : 8 + 100] = struct.pack("<I", MAX_ROBOTS + 1)
    with pytest.raises(WireError, match="exceeds"):
        decode_message(bytes(bad))
    bad = good.copy()
    bad[8 + 100] = 3
    with pytest.raises(WireError, match="age width"):
        decode_message(bytes(bad))
    with pytest.raises(WireError, match="exceeds"):
        decode_message(b"\0" * (MAX_PAYLOAD + 1))
    with pytest.raises(WireError, match="bytes"):
        decode_message("not bytes")  # type: ignore[arg-type]


def test_bad_batches_and_ticks_are_rejected() -> None:
    one = encode_message(robot_message())
    batch = encode_batch(3, [one, one])
    for cut in (len(batch) - 1, len(batch) - len(one), 20, 9):
        with pytest.raises(WireError, match="truncated"):
            decode_batch(batch[:cut])
    with pytest.raises(WireError, match="trailing"):
        decode_batch(batch + b"x")
    with pytest.raises(WireError, match="batch message 0"):
        decode_batch(encode_batch(3, [one[:-3]]))
    with pytest.raises(WireError, match="expected payload kind"):
        decode_batch(one)
    tick = encode_tick(Tick(5, 0.5))
    with pytest.raises(WireError, match="truncated"):
        decode_tick(tick[:-1])
    with pytest.raises(WireError, match="oversized"):
        decode_tick(encode_tick(Tick(5)) + b"\0")
    with pytest.raises(WireError, match="flags"):
        decode_tick(tick[:16] + b"\x02" + tick[17:])
    with pytest.raises(WireError, match=">= 0"):
        decode_tick(encode_tick(Tick(-1)))


def test_encoder_refuses_what_the_decoder_would_reject() -> None:
    flood = FloodTable.empty(2)
    flood.values[0, 0] = float("nan")
    m = RobotMessage(0, 0, (0.0, 0.0), 0, 0.0, ConsensusState(), ConsensusState(), flood)
    with pytest.raises(WireError, match="NaN"):
        encode_message(m)
    m = RobotMessage(
        0,
        0,
        (0.0, 0.0),
        0,
        0.0,
        ConsensusState(float("inf")),
        ConsensusState(),
        FloodTable.empty(2),
    )
    with pytest.raises(WireError, match="finite"):
        encode_message(m)


def test_the_codec_carries_every_field_of_robot_message() -> None:
    """A field added to RobotMessage must be added to the wire format (and VERSION bumped):
    otherwise it would silently not travel, and lockstep runs would stop matching the sim."""
    from dataclasses import fields

    assert [f.name for f in fields(RobotMessage)] == [
        "sender",
        "step",
        "position",
        "degree",
        "progress",
        "overspeed",
        "velocity",
        "flood",
        "region_stamp",
        "region_progress",
        "region_progress_prev",
    ]


def _corridor_plan(revision: int = 3) -> Plan:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    return Plan(revision, sc.trajectory)


def test_a_flooded_plan_rides_on_the_message_and_leaves_it_unchanged() -> None:
    m = robot_message()
    plan = _corridor_plan()
    bare = encode_message(m)
    carried = encode_message(m, plan)
    assert bare[6:8] == b"\0\0" and carried[6:8] == b"\1\0"  # the flag, nothing else
    assert carried[8 : len(bare)] == bare[8:]  # the message itself is the same bytes
    back, got = decode_message_plan(carried)
    assert _bits(back) == _bits(m) and decode_message_plan(bare) == (decode_message(bare), None)
    assert got is not None and got.revision == 3
    pairs = zip(got.trajectory.waypoints, plan.trajectory.waypoints, strict=True)
    assert all(same_pose(a, b) for a, b in pairs)
    batch = decode_batch(encode_batch(5, [bare, carried]))
    assert batch.plans[0] is None and batch.plans[1] is not None
    assert decode_batch(encode_batch(5, [bare, bare])).plans == ()


@pytest.mark.parametrize(
    ("cut", "match"),
    [
        (lambda b: b[:-1], "truncated plan"),
        (lambda b: b + b"x", "oversized plan"),
        (lambda b: b.replace(b'"center"', b'"centre"', 1), "plan: waypoints\\[0\\].centre"),
        (lambda b: b.replace(b"[0.0,0.0]", b"[NaN,0.0]", 1), "plan: non-finite"),
    ],
)
def test_bad_plans_are_rejected(cut, match: str) -> None:
    carried = encode_message(robot_message(), _corridor_plan())
    with pytest.raises(WireError, match=match):
        decode_message_plan(cut(carried))


def test_a_plans_seal_rides_along_and_only_0_or_64_bytes_decode() -> None:
    sealed = replace(_corridor_plan(), seal=bytes(range(64)))
    carried = encode_message(robot_message(), sealed)
    got = decode_message_plan(carried)[1]
    assert got is not None and got.seal == bytes(range(64))
    unsealed = encode_message(robot_message(), _corridor_plan())
    assert len(carried) == len(unsealed) + 64
    with pytest.raises(WireError, match="plan seal: 63 bytes"):
        encode_message(robot_message(), replace(sealed, seal=bytes(63)))
    header = len(encode_message(robot_message())) + 8  # revision u32, length u32: seal_length
    bad = carried[:header] + b"\x3f" + carried[header + 1 :]
    with pytest.raises(WireError, match="plan seal: 63 bytes, expected 0 or 64"):
        decode_message_plan(bad)
