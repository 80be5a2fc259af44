"""agent.core.plan: the merge rule of waypoint revisions (newest wins, append-only beyond the
current waypoint) and the server's edits, as properties; agent.runtime.orders' acknowledgements."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.codec.control import ControlError
from agent.core.plan import (
    EditError,
    Plan,
    append,
    clear_after,
    current_waypoint,
    merge,
    replace_after,
    same_pose,
)
from agent.core.region import Pose, Trajectory
from agent.net.topics import Command
from agent.runtime.orders import Orders, decode_standing

SQUARE = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


def pose(x: float, y: float = 0.0) -> Pose:
    return Pose((x, y), 0.0, SQUARE.copy())


def traj(xs: list[float]) -> Trajectory:
    return Trajectory(tuple(pose(x) for x in xs))


def prefix(t: Trajectory, upto: int) -> list[Pose]:
    return list(t.waypoints[: upto + 1])


coords = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


@st.composite
def server_history(draw: st.DrawFn) -> tuple[Plan, list[Plan], float]:
    """A mission, the revisions a server makes of it while its furthest robot is at some
    progress, and the progress of a robot at or behind that one."""
    start = traj(draw(st.lists(coords, min_size=2, max_size=6)))
    furthest = draw(st.floats(0.0, start.final))
    robot = draw(st.floats(0.0, furthest))
    plan = Plan(0, start)
    revisions = []
    for _ in range(draw(st.integers(1, 6))):
        current = current_waypoint(plan.trajectory, furthest)
        if draw(st.booleans()):
            plan = append(plan, pose(draw(coords), draw(coords)))
        else:
            index = draw(st.integers(current, len(plan.trajectory.waypoints) - 1))
            try:
                plan = clear_after(plan, index, current)
            except EditError:
                continue
        revisions.append(plan)
    return Plan(0, start), revisions, robot


@settings(max_examples=200, deadline=None)
@given(server_history(), st.randoms())
def test_any_order_of_hearing_ends_with_the_newest_revision(history, rnd) -> None:
    own, revisions, sigma = history
    if not revisions:
        return
    heard = revisions * 2  # some twice, as a flood delivers them
    rnd.shuffle(heard)
    plan = own
    for incoming in heard:
        plan = merge(plan, incoming, sigma).plan
    assert plan == revisions[-1]


@settings(max_examples=300, deadline=None)
@given(
    st.lists(coords, min_size=1, max_size=6),
    st.lists(coords, min_size=1, max_size=6),
    st.integers(0, 5),
    st.integers(0, 5),
    st.floats(0.0, 6.0),
)
def test_merge_never_changes_a_passed_or_approached_waypoint(a, b, ra, rb, sigma) -> None:
    own, incoming = Plan(ra, traj(a)), Plan(rb, traj(b))
    result = merge(own, incoming, sigma)
    upto = current_waypoint(own.trajectory, sigma)
    kept = prefix(result.plan.trajectory, upto)
    assert len(kept) == len(prefix(own.trajectory, upto))
    assert all(same_pose(x, y) for x, y in zip(kept, prefix(own.trajectory, upto), strict=True))
    assert result.plan.revision >= own.revision  # never goes back
    assert result.adopted == (result.plan is incoming)
    again = merge(result.plan, incoming, sigma)  # idempotent
    assert again.plan == result.plan and not again.adopted


def test_newest_wins_when_it_keeps_the_prefix() -> None:
    own = Plan(1, traj([0.0, 1.0, 2.0]))
    newer = Plan(2, traj([0.0, 1.0, 2.0, 3.0]))
    assert merge(own, newer, 0.5).adopted
    assert not merge(newer, own, 0.5).adopted  # an older one changes nothing
    moved = Plan(3, traj([0.0, 1.5, 2.0, 3.0]))  # moves waypoint 1, being approached
    result = merge(own, moved, 0.5)
    assert not result.adopted and "waypoint 1" in result.reason
    assert merge(own, moved, 0.0).plan is own
    # once waypoint 1 is passed (heading to 2), waypoint 2 is the one that cannot move
    later = Plan(3, traj([0.0, 1.0, 2.0, 5.0]))
    assert merge(own, later, 1.5).adopted


def test_edits() -> None:
    plan = Plan(0, traj([0.0, 1.0, 2.0, 3.0]))
    assert len(append(plan, pose(4.0)).trajectory.waypoints) == 5
    assert append(plan, pose(4.0)).revision == 1
    cut = clear_after(plan, 1, current=1)
    assert cut.revision == 1 and len(cut.trajectory.waypoints) == 2
    with pytest.raises(EditError, match="cannot remove waypoint 1: the swarm has passed"):
        clear_after(plan, 0, current=1)
    with pytest.raises(EditError, match="does not exist"):
        clear_after(plan, 9, current=1)
    with pytest.raises(EditError, match="nothing after waypoint 3"):
        clear_after(plan, 3, current=1)
    with pytest.raises(EditError, match="vertices"):
        append(plan, Pose((0.0, 0.0), 0.0, SQUARE[:3].copy()))
    with pytest.raises(EditError, match="waypoint 1 differs"):
        replace_after(plan, traj([0.0, 9.0]), current=1)
    assert replace_after(plan, traj([0.0, 1.0, 7.0]), current=1).revision == 1


def test_orders_acknowledge_commands_and_revisions() -> None:
    orders = Orders(3, Plan(0, traj([0.0, 1.0, 2.0])), flood_steps=4)
    # the mission's own plan is flooded by nobody, not even on the step -1 announcement
    assert orders.flooded_plan(-1) is None and orders.flooded_plan(0) is None
    ack = orders.on_command(Command("pause", id=7))
    assert orders.paused and ack is not None and (ack.robot, ack.cmd_id, ack.ok) == (3, 7, True)
    orders.on_command(Command("resume", id=8))
    assert not orders.paused and orders.last_cmd_id == 8
    adopted, ack = orders.on_plan(Plan(1, traj([0.0, 1.0, 2.0, 3.0])), 0.2, direct=False)
    assert adopted and ack is not None and ack.revision == 1 and ack.ok
    # a flooded copy heard again: nothing to say; the ground station asking again: "have it"
    assert orders.on_plan(Plan(1, traj([0.0, 1.0, 2.0, 3.0])), 0.2, direct=False) == (False, None)
    _, ack = orders.on_plan(Plan(1, traj([0.0, 1.0, 2.0, 3.0])), 0.2, direct=True)
    assert ack is not None and ack.ok
    # a refused revision is acknowledged as refused, once
    _, ack = orders.on_plan(Plan(2, traj([0.0, 5.0])), 0.2, direct=False)
    assert ack is not None and not ack.ok and ack.revision == 1
    assert orders.on_plan(Plan(2, traj([0.0, 5.0])), 0.2, direct=False) == (False, None)
    orders.flood_from(10)
    assert orders.flooded_plan(14) is orders.plan and orders.flooded_plan(15) is None
    orders.on_command(Command("abort", id=9))
    ack = orders.on_command(Command("resume", id=10))
    assert orders.aborted and ack is not None and not ack.ok
    assert orders.on_command(Command("stop")) is None


def test_an_older_command_replayed_after_a_newer_one_is_stale() -> None:
    orders = Orders(0, Plan(0, traj([0.0, 1.0])), flood_steps=4)
    pause, resume = Command("pause", id=3), Command("resume", id=4)
    for c in (Command("start", id=1), pause, resume):
        assert not orders.stale(c)
        orders.on_command(c)
    assert orders.stale(pause) and not orders.paused  # the recorded pause, replayed: dropped
    assert not orders.stale(resume)  # the same id again (a standing command): taken
    assert not orders.stale(Command("start", id=1))  # another group: start stands
    assert not orders.stale(Command("pause", id=5)) and not orders.stale(Command("pause"))
    orders.on_command(Command("abort", id=6))
    assert orders.stale(Command("abort", id=2)) and not orders.stale(Command("abort", id=6))


def test_standing_commands_decode_strictly() -> None:
    got = decode_standing("s", b'[{"cmd": "start", "reason": "", "id": 1}, {"cmd": "pause"}]')
    assert [(c.name, c.id) for c in got] == [("start", 1), ("pause", None)]
    assert decode_standing("s", None) == []
    for bad in (b"{", b'{"cmd": "pause"}', b'[{"cmd": "fly"}]', b'[{"cmd": "pause", "id": -1}]'):
        with pytest.raises(ControlError):
            decode_standing("s", bad)
