"""The operator's client of a swarm's mission server: one short-lived CLI invocation's Zenoh
side (``swarm gs`` commands and ``swarm gs status``).

:class:`Link` asks the server (:mod:`groundstation.operator.mission_server`) on
``swarm/<s>/gs/op`` and returns its answer or raises: :class:`NoServer` when none answered
(exit code 1), ``UsageError`` when it refused the request (exit code 2).  Meanwhile it hears
the agents' acknowledgements (``swarm/<s>/agent/<i>/ack``) and liveliness, so
:meth:`Link.wait_acks` can tell who took a command or revision.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from agent.codec.control import ControlError
from agent.net import topics
from agent.net.events import Event, WakeQueue, sample_callback
from agent.net.topics import AgentAck, decode_agent_ack
from agent.net.zenoh_config import add_zenoh_args, open_session, options_from_args
from groundstation.args import UsageError


class NoServer(RuntimeError):
    """No mission server answered: exit code 1."""


def add_link_args(p: argparse.ArgumentParser) -> None:
    """The flags a :class:`Link` is opened with: the swarm, the timeout, Zenoh's."""
    p.add_argument("--swarm", default="default", help="swarm id <s> of the Zenoh keys")
    p.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the answer and the acks"
    )
    add_zenoh_args(p)


@dataclass(frozen=True)
class Acks:
    live: set[int]  #: alive when asked, and not dead without answering
    acked: set[int]
    refused: set[int]
    gone: set[int]  #: died before they answered


class Link:
    """One CLI invocation's Zenoh side: requests to the server, acks and liveliness heard."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.swarm = args.swarm
        self.timeout_s = args.timeout
        # no retry line: a CLI either reaches the router within --timeout or says so once
        self.session = open_session(
            options_from_args(args), lambda _text: None, give_up_s=self.timeout_s
        )
        self.queue = WakeQueue()
        s = self.swarm
        self.acks: list[AgentAck] = []
        self.alive: set[int] = set()
        self.dead: set[int] = set()
        self.malformed = 0
        # who is alive now, before any request goes out; first, because a liveliness get
        # after declaring a liveliness subscriber with history returns nothing (zenoh 1.x)
        for reply in self.session.liveliness().get(topics.alive_all(s, "agent"), timeout=2.0):
            parsed = None if reply.ok is None else topics.alive_of(str(reply.ok.key_expr))
            if parsed is not None:
                self.alive.add(parsed[1])
        self._keep = [  # then the changes, and the acks
            self.session.declare_subscriber(
                topics.agent_ack_all(s), sample_callback(self.queue, "ack")
            ),
            self.session.liveliness().declare_subscriber(
                topics.alive_all(s, "agent"), sample_callback(self.queue, "alive")
            ),
        ]

    def subscribe(self, key: str, kind: str) -> None:
        """Also queue the samples of ``key`` (as events of ``kind``) for :meth:`take`."""
        self._keep.append(self.session.declare_subscriber(key, sample_callback(self.queue, kind)))

    def request(self, body: dict[str, Any]) -> dict[str, Any]:
        """The server's answer (raises NoServer, or UsageError for a refused request)."""
        replies = self.session.get(
            topics.operator(self.swarm), payload=json.dumps(body).encode(), timeout=self.timeout_s
        )
        for reply in replies:
            ok = reply.ok
            if ok is None:
                continue
            try:
                answer = topics.decode_json_object(ok.payload.to_bytes(), "answer")
            except ControlError as exc:
                raise NoServer(f"the mission server's answer is not valid: {exc}") from exc
            if not answer.get("ok"):
                raise UsageError(str(answer.get("error", "refused")))
            return answer
        raise NoServer(
            f"no mission server for swarm {self.swarm!r} answered within {self.timeout_s:g} s "
            "(is `swarm up` or `swarm gs serve` running, and --connect right?)"
        )

    def take(self, other: Callable[[Event], None] | None = None) -> None:
        """Take the queued acks and liveliness changes in; other events go to ``other``."""
        for event in self.queue.drain():
            if event.kind not in ("ack", "alive"):
                if other is not None:
                    other(event)
            elif event.kind == "ack":
                try:
                    self.acks.append(decode_agent_ack(event.key, event.payload))
                except ControlError:
                    self.malformed += 1
            elif event.kind == "alive":
                parsed = topics.alive_of(event.key)
                if parsed is not None:
                    if event.deleted:
                        self.alive.discard(parsed[1])
                        self.dead.add(parsed[1])
                    else:
                        self.alive.add(parsed[1])

    def wait_acks(self, done: Callable[[AgentAck], bool], deadline: float) -> Acks:
        """Wait until every agent alive when the request went out has sent an ack ``done``
        accepts, or has died (its liveliness token went away), or the deadline."""
        expected = set(self.alive)
        while True:
            self.take()
            expected |= self.alive  # tokens the first look had not seen yet
            acked = {a.robot for a in self.acks if done(a) and a.ok}
            refused = {a.robot for a in self.acks if done(a) and not a.ok} - acked
            gone = (expected & self.dead) - acked - refused - self.alive
            answered = acked | refused | gone
            if (expected and expected <= answered) or time.monotonic() >= deadline:
                return Acks(expected - gone, acked, refused, gone)
            self.queue.wait(0.05)

    def close(self) -> None:
        for entity in self._keep:
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self.session.close()
        self.queue.close()
