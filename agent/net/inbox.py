"""Where a robot's neighbours' messages come from, chosen once, as an object.

:class:`RelayedInbox` hears ``.../agent/<i>/rx`` batches from the range-gated relay
(simulation); :class:`DirectInbox` hears every ``.../agent/*/tx`` (real radios: the physical
range gates).  Both decode strictly and count what they drop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from agent.codec.wire import WireError, decode_batch, decode_message_plan
from agent.core.messages import RobotMessage
from agent.core.plan import Plan
from agent.core.plausibility import Screen
from agent.net import topics
from agent.net.counters import Counters
from agent.net.events import Event


class InboxMode(StrEnum):
    RELAYED = "relayed"
    DIRECT = "direct"


@dataclass(frozen=True, slots=True)
class Heard:
    """What one rx sample brought: the relay's step (None in direct mode) and the messages,
    with the senders' publication times [ns] when they were attached."""

    step: int | None
    messages: tuple[RobotMessage, ...]
    sent_ns: tuple[int, ...] = ()
    plans: tuple[Plan | None, ...] = ()  #: waypoint plans flooded along (agent.core.plan)


class InboxSource(Protocol):
    def key(self, swarm: str, robot: int) -> str: ...
    def decode(self, event: Event, robot: int, counters: Counters) -> Heard | None: ...


def _sent_times(attachment: bytes | None, count: int) -> tuple[int, ...]:
    if attachment is None or len(attachment) != 8 * count:
        return ()
    return tuple(int.from_bytes(attachment[8 * j : 8 * j + 8], "little") for j in range(count))


class RelayedInbox:
    """``.../agent/<i>/rx``: one batch per step from the relay (simulation)."""

    def key(self, swarm: str, robot: int) -> str:
        return topics.rx(swarm, robot)

    def decode(self, event: Event, robot: int, counters: Counters) -> Heard | None:
        try:
            batch = decode_batch(event.payload)
        except WireError:
            counters.rx_malformed += 1
            return None
        sent = _sent_times(event.attachment, len(batch.messages))
        return Heard(batch.step, batch.messages, sent, batch.plans)


class DirectInbox:
    """Every ``.../agent/*/tx``: what the radio hears (real robots; range is physical)."""

    def key(self, swarm: str, robot: int) -> str:
        return topics.tx_all(swarm)

    def decode(self, event: Event, robot: int, counters: Counters) -> Heard | None:
        sender = topics.agent_of(event.key)
        if sender == robot:
            return None
        try:
            message, plan = decode_message_plan(event.payload)
        except WireError:
            counters.rx_malformed += 1
            return None
        if sender != message.sender:
            counters.rx_spoofed += 1
            return None
        return Heard(None, (message,), _sent_times(event.attachment, 1), (plan,) if plan else ())


def screened(heard: Heard, n: int, screen: Screen, counters: Counters) -> Heard:
    """``heard`` without the messages of robots outside the mission's ``n`` (counted
    ``rx_foreign``) and those that move farther than possible since their sender's last
    (``rx_implausible``, :mod:`agent.core.plausibility`), with their send times and plans."""
    keep = []
    for m in heard.messages:
        foreign = m.sender >= n
        ok = not foreign and screen.admits(m)
        counters.rx_foreign += foreign
        counters.rx_implausible += not (foreign or ok)
        keep.append(ok)
    if all(keep):
        return heard
    sent = tuple(t for t, k in zip(heard.sent_ns, keep, strict=False) if k)
    plans = tuple(p for p, k in zip(heard.plans, keep, strict=False) if k)
    messages = tuple(m for m, k in zip(heard.messages, keep, strict=True) if k)
    return Heard(heard.step, messages, sent if heard.sent_ns else (), plans if heard.plans else ())


INBOX_SOURCES: dict[InboxMode, Callable[[], InboxSource]] = {
    InboxMode.RELAYED: RelayedInbox,
    InboxMode.DIRECT: DirectInbox,
}
