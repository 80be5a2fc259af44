"""Who connects to whom in each Zenoh topology of the lab (groundstation.launch.topology):
the flags and the certificates' addresses, exactly.  (The runs are in tests/e2e/test_lab.py.)"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.launch.topology import Topology, groups_of

ROBOTS = ("10.0.0.2", "10.0.0.3", "10.0.0.4")


def test_clients_of_the_ground_router() -> None:
    top = Topology("client", "tls", "10.0.0.1", ROBOTS)
    assert top.ground == "tls/10.0.0.1:7448"
    assert top.robot_flags(2, ["--access-control", "A"]) == ["--connect", "tls/10.0.0.1:7448"]
    assert top.listeners() == {"router": ("10.0.0.1",)}


def test_peers_mesh_and_enforce_the_rules() -> None:
    """Robot i listens on its address and connects to the ground router and to every robot
    below it (so each pair has exactly one session); it enforces the access control."""
    top = Topology("peer", "tls", "10.0.0.1", ROBOTS)
    assert top.robot_flags(0, ["--access-control", "A"]) == [
        "--zenoh-mode", "peer", "--listen", "tls/10.0.0.2:7448",
        "--connect", "tls/10.0.0.1:7448", "--access-control", "A",
    ]  # fmt: skip
    assert top.robot_flags(2, []) == [
        "--zenoh-mode", "peer", "--listen", "tls/10.0.0.4:7448", "--connect", "tls/10.0.0.1:7448",
        "--connect", "tls/10.0.0.2:7448", "--connect", "tls/10.0.0.3:7448",
    ]  # fmt: skip
    assert top.listeners() == {"router": ("10.0.0.1",), "robot0": ("10.0.0.2",),
                               "robot1": ("10.0.0.3",), "robot2": ("10.0.0.4",)}  # fmt: skip


def test_a_router_per_group() -> None:
    top = Topology("routers", "tcp", "10.0.0.1", ROBOTS, ("10.0.9.1", "10.0.9.2"))
    assert top.groups == ((0, 1), (2,))
    assert [top.robot_flags(i, []) for i in range(3)] == [
        ["--connect", "tcp/10.0.9.1:7448"], ["--connect", "tcp/10.0.9.1:7448"],
        ["--connect", "tcp/10.0.9.2:7448"],
    ]  # fmt: skip
    assert top.router_flags(1) == [
        "--listen", "tcp/10.0.9.2:7448", "--connect", "tcp/10.0.0.1:7448",
    ]  # fmt: skip
    assert top.listeners() == {"router": ("10.0.0.1",), "router-g0": ("10.0.9.1",),
                               "router-g1": ("10.0.9.2",)}  # fmt: skip


def test_bad_topologies() -> None:
    with pytest.raises(ValueError, match="must be one of client, peer, routers"):
        Topology("mesh", "tls", "10.0.0.1", ROBOTS)
    with pytest.raises(ValueError, match="needs the routers' hosts"):
        Topology("routers", "tls", "10.0.0.1", ROBOTS)
    with pytest.raises(ValueError, match=r"--groups must be in 1\.\.3"):
        groups_of(3, 4)


@given(st.integers(1, 200), st.data())
def test_groups_partition_the_robots(n: int, data: st.DataObject) -> None:
    """Every robot in exactly one group, contiguous, sizes differing by at most one."""
    count = data.draw(st.integers(1, n))
    groups = groups_of(n, count)
    assert len(groups) == count
    assert [i for g in groups for i in g] == list(range(n))
    assert max(map(len, groups)) - min(map(len, groups)) <= 1
