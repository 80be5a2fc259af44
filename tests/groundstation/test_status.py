"""groundstation.operator.status.Watch: ``swarm gs status --once`` prints when every live
agent's status has come, not after a fixed second (a loaded machine delays them: the robots
whose status had not come looked as if they had not acknowledged the last command)."""

from __future__ import annotations

import json
from collections.abc import Callable

from agent.net import topics
from agent.net.events import Event
from groundstation.operator.status import Watch


class _Link:
    """What Watch uses of groundstation.operator.link.Link: the swarm, subscriptions, the
    agents alive, and ``take``, which hands the queued events other than acks and
    liveliness to its callback."""

    swarm = "st"

    def __init__(self, alive: set[int]) -> None:
        self.alive = alive
        self.queued: list[Event] = []

    def subscribe(self, key: str, kind: str) -> None:
        pass

    def take(self, other: Callable[[Event], None]) -> None:
        for event in self.queued:
            other(event)
        self.queued.clear()


def test_everyone_spoke_once_a_status_came_from_each_live_agent() -> None:
    link = _Link({0, 1, 2})
    watch = Watch(link)  # type: ignore[arg-type]  # a stand-in for the Zenoh side
    for robot in (0, 2):
        payload = json.dumps({"phase": "flying", "cmd_id": 4}).encode()
        link.queued.append(Event("status", topics.status("st", robot), payload))
    watch.take()
    assert not watch.everyone_spoke()
    link.queued.append(Event("status", topics.status("st", 1), b'{"phase": "flying"}'))
    watch.take()
    assert watch.everyone_spoke()
    link.alive.add(3)  # a robot that came back: waited for too
    assert not watch.everyone_spoke()
