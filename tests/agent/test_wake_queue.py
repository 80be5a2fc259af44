"""The bounded event queue (agent.net.events.WakeQueue): over its limit the newest events are
dropped and counted, except the kinds it keeps (liveliness changes)."""

from __future__ import annotations

from agent.net.events import Event, WakeQueue


def test_over_the_limit_the_newest_are_dropped_and_counted_the_kept_kinds_not() -> None:
    q = WakeQueue(3, kept=frozenset({"alive"}))
    try:
        for k in range(5):
            q.put(Event("telemetry", f"t/{k}", b""))
        q.put(Event("alive", "a/1", b"", deleted=True))
        q.put(Event("telemetry", "t/5", b""))
        got = [(e.kind, e.key) for e in q.drain()]
        assert got == [("telemetry", "t/0"), ("telemetry", "t/1"), ("telemetry", "t/2"),
                       ("alive", "a/1")]  # fmt: skip
        assert q.dropped == 3
        q.put(Event("telemetry", "t/6", b""))  # room again once drained
        assert [e.key for e in q.drain()] == ["t/6"]
    finally:
        q.close()


def test_without_a_limit_nothing_is_dropped() -> None:
    q = WakeQueue()
    try:
        for k in range(1000):
            q.put(Event("s", str(k), b""))
        assert (len(q.drain()), q.dropped) == (1000, 0)
    finally:
        q.close()
