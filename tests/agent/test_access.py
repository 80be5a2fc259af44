"""agent.net.access: the access-control block generated from the roles table."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from agent.net import topics
from agent.net.access import access_control, roles

S = "s"


def _allowed(acl: dict, subject: str, message: str, flow: str) -> set[str]:
    rules = {r["id"]: r for r in acl["rules"]}
    out: set[str] = set()
    for policy in acl["policies"]:
        if subject in policy["subjects"]:
            for rid in policy["rules"]:
                r = rules[rid]
                if message in r["messages"] and flow in r["flows"]:
                    assert r["permission"] == "allow"
                    out.update(r["key_exprs"])
    return out


def test_default_deny_and_only_allow_rules() -> None:
    acl = access_control(roles(S, range(3)))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert {r["permission"] for r in acl["rules"]} == {"allow"}
    assert len({r["id"] for r in acl["rules"]}) == len(acl["rules"])
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects["robot2"] == ["robot2"] and subjects["ground"] == ["ground"]


@given(st.integers(0, 299))
def test_a_robot_publishes_only_its_own_keys(i: int) -> None:
    acl = access_control(roles(S, [i, i + 1]))
    puts = _allowed(acl, f"robot{i}", "put", "ingress")
    assert puts == {topics.tx(S, i), topics.telemetry(S, i), topics.status(S, i),
                    topics.agent_ack(S, i)}  # fmt: skip
    assert _allowed(acl, f"robot{i}", "liveliness_token", "ingress") == {
        topics.alive(S, "agent", i)
    }
    heard = _allowed(acl, f"robot{i}", "declare_subscriber", "ingress")
    assert topics.rx(S, i) in heard and topics.rx(S, i + 1) not in heard
    assert topics.tx_all(S) not in heard  # relayed: the range gate is not bypassed
    assert _allowed(acl, f"robot{i}", "declare_queryable", "ingress") == set()


def test_direct_robots_hear_every_tx() -> None:
    acl = access_control(roles(S, range(2), direct=True))
    assert topics.tx_all(S) in _allowed(acl, "robot0", "declare_subscriber", "ingress")


def test_only_the_ground_station_commands_and_only_the_emulator_tells_the_truth() -> None:
    acl = access_control(roles(S, range(4)))
    names = [s["id"] for s in acl["subjects"]]
    for name in names:
        puts = _allowed(acl, name, "put", "ingress")
        commands = {topics.mission(S), topics.cmd(S, "*"), topics.ground_ack(S)}
        if name not in ("ground", "router"):
            assert not puts & commands, name
            assert not any(k.endswith("/mission") for k in puts), name
            assert topics.operator(S) not in _allowed(acl, name, "query", "ingress"), name
        if name not in ("vehicles", "router"):
            assert topics.truth(S) not in puts, name
        if name not in ("relay", "router"):
            assert topics.clock(S) not in puts and topics.rx_all(S) not in puts, name
    assert _allowed(acl, "recorder", "put", "ingress") == set()


def test_a_revoked_identity_has_no_subject() -> None:
    acl = access_control(roles(S, range(3), revoked={"robot1", "recorder"}))
    names = {s["id"] for s in acl["subjects"]}
    assert "robot1" not in names and "recorder" not in names and "robot2" in names


def test_other_routers_are_trusted_as_the_router_is() -> None:
    """A router per group (``router-g<k>``) forwards its robots' traffic: it has the router's
    grants; a revoked one has none."""
    table = roles(S, range(2), routers=["router-g0", "router-g1"], revoked={"router-g1"})
    assert table["router-g0"] == table["router"]
    assert "router-g1" not in table
