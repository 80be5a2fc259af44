"""The lab's pure parts: partition specs and their schedule, link impairments, the loss filter,
robot addresses.  (What needs root is in tests/e2e/test_lab.py.)"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from netsim.lab.hosts import GROUND_ADDRESS, robot_address, router_address
from netsim.lab.netem import Impairment, loss_bytecode, parse_robot_links, rate_bps
from netsim.lab.partition import Partition, Schedule, parse_partition, parse_robots


def test_partition_spec() -> None:
    assert parse_partition("0-2,7@20+5", 10) == Partition((0, 1, 2, 7), 20.0, 5.0)
    assert parse_partition(" 3@0.5+1.25 ", 4) == Partition((3,), 0.5, 1.25)
    assert parse_robots("4,1-2,2") == (1, 2, 4)


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("0-2", "must look like"),
        ("0-2@5", "must look like"),
        ("a@1+2", "must look like"),
        ("3-1@1+2", "empty robot range"),
        ("0-9@1+2", "names robot 9, but there are 5"),
        ("0-4@1+2", "cuts every robot off"),
        ("0@1+0", "must last > 0 s"),
    ],
)
def test_bad_partition_specs(text: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        parse_partition(text, 5)


def test_schedule_cuts_and_heals_once() -> None:
    calls: list[tuple[int, bool]] = []
    sched = Schedule(
        (Partition((0, 1), 2.0, 3.0), Partition((1, 2), 4.0, 2.0)),
        lambda i, up: calls.append((i, up)),
    )
    assert sched.poll(1.9) == [] and calls == []
    assert sched.poll(2.0) == ["partition: robots [0, 1] cut off"]
    assert sched.poll(3.0) == []  # nothing new: nothing said, nothing done
    assert sched.poll(4.5) == ["partition: robots [2] cut off"]
    assert sched.poll(5.0) == ["partition: robots [0] healed"]  # 1 stays cut (second one)
    assert sched.poll(6.0) == ["partition: robots [1, 2] healed"]
    assert calls == [(0, False), (1, False), (2, False), (0, True), (1, True), (2, True)]
    assert sched.poll(float("inf")) == []


def test_impairment_checks() -> None:
    assert not Impairment().any and Impairment(rate="1mbit").any
    assert rate_bps("1mbit") == 1e6 and rate_bps("500kbit") == 5e5 and rate_bps("2.5Mbit") == 2.5e6
    for bad, why in [
        (dict(loss=1.0), "loss must be in"),
        (dict(loss=-0.1), "loss must be in"),
        (dict(delay_ms=-1.0), "delay ms must be >= 0"),
        (dict(delay_ms=float("nan")), "delay ms must be >= 0"),
        (dict(jitter_ms=5.0), "jitter needs a link delay"),
        (dict(rate="fast"), "must look like 500kbit"),
        (dict(rate="0mbit"), "must be positive"),
    ]:
        with pytest.raises(ValueError, match=why):
            Impairment(**bad)  # type: ignore[arg-type]


@given(st.floats(0.0, 0.999999))
def test_loss_filter_threshold(loss: float) -> None:
    """The filter drops when the kernel's random u32 is below the threshold: P = T / 2**32."""
    prog = loss_bytecode(loss).split(",")
    assert prog[0] == "4" and len(prog) == 5
    threshold = int(prog[2].split()[3])
    assert 0 <= threshold < 2**32
    assert abs(threshold / 2**32 - loss) <= 2**-32
    assert prog[3:] == ["6 0 0 0", "6 0 0 2"]  # TC_ACT_OK when not below, else TC_ACT_SHOT


def test_addresses() -> None:
    assert GROUND_ADDRESS == "10.213.0.1"
    assert [robot_address(i) for i in (0, 1, 253, 254)] == [
        "10.213.0.2", "10.213.0.3", "10.213.0.255", "10.213.1.0",
    ]  # fmt: skip
    with pytest.raises(ValueError, match="does not fit"):
        robot_address(65533)
    assert [router_address(k) for k in (0, 1, 63)] == ["10.213.255.254", "10.213.255.253",
                                                       "10.213.255.191"]  # fmt: skip
    with pytest.raises(ValueError, match="at most 64"):
        router_address(64)


def test_robot_links_override_the_default_per_key() -> None:
    """``--robot-link``: the robots named get their own values; keys not given keep the
    ``--link-*`` default; a later spec changes only its own keys."""
    default = Impairment(loss=0.05, delay_ms=20.0, jitter_ms=5.0)
    links = parse_robot_links(["0-1,3:loss=0.3", "1:delay_ms=40,rate=1mbit"], default, 4)
    assert links == {
        0: Impairment(0.3, 20.0, 5.0),
        1: Impairment(0.3, 40.0, 5.0, "1mbit"),
        3: Impairment(0.3, 20.0, 5.0),
    }
    assert parse_robot_links([], default, 4) == {}


@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("0-1", "must look like 0-2:loss"),
        ("0:", "must look like 0-2:loss"),
        (":loss=0.1", "must look like 0-2:loss"),
        ("5:loss=0.1", "names robot 5, but there are 4"),
        ("0:los=0.1", "not KEY=VALUE with KEY one of loss, delay_ms"),
        ("0:loss", "not KEY=VALUE"),
        ("0:loss=x", "loss must be a number"),
        ("0:loss=1.5", "loss must be in"),
        ("0:jitter_ms=3", "jitter needs a link delay"),
    ],
)
def test_bad_robot_links(spec: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        parse_robot_links([spec], Impairment(), 4)


def test_flags_win_over_the_scenarios_lab_table() -> None:
    """``swarm up``'s lab settings: the scenario's [lab] keys, each replaced by its flag when
    the flag is given; the file's robot links first, then the flags' (a later one wins)."""
    import argparse

    from groundstation.launch.up import _hosts_spec, add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["corridor", "--hosts", "netns", "--link-loss", "0.1",
                              "--robot-link", "1:loss=0.4"])  # fmt: skip
    lab = {"link_loss": 0.5, "link_delay_ms": 20.0, "robot_link": ["0-1:loss=0.2,jitter_ms=5"]}
    spec = _hosts_spec(args, 3, lab, "f.toml")
    assert spec.impairment == Impairment(loss=0.1, delay_ms=20.0)
    assert dict(spec.robot_links) == {
        0: Impairment(0.2, 20.0, 5.0),
        1: Impairment(0.4, 20.0, 5.0),
    }
    assert spec.impairment_of(2) == spec.impairment
