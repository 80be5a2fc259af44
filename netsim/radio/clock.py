"""The lockstep clock: ticks step k once the relay reports step k-1 forwarded.

Runs inside ``swarm netsim`` by default (the relay hands it each step it completes); with
``swarm netsim --no-clock`` it runs as its own process (``python -m netsim.radio.clock``) and hears
``.../relay/done`` instead.  A tick is ``agent.codec.wire.Tick``: the step and, for the
baselines, the operator's true region pose at that step (the constant-speed schedule of
``netsim.sim.simulator``), which only the robots that are told it use (all for Lloyd, the leader for
[14]).  Realtime missions need no clock: robots step on their own wall clock.

``relay/done`` payload (JSON): ``{"step": k, "included": [...], "late": [...], "dead": [...]}``
- the robots whose tx(k) was forwarded, those waited for in vain, and those whose liveliness
token went away.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agent.codec.control import ControlError
from agent.codec.mission import MissionError, MissionSpec, TimeMode, decode_mission
from agent.codec.wire import Tick, encode_tick
from agent.core.controller import Method
from agent.net import topics
from agent.net.events import Declared, WakeQueue, reply_callback, sample_callback
from agent.net.topics import decode_done
from agent.net.zenoh_config import (
    ZenohSetupError,
    add_zenoh_args,
    open_session,
    options_from_args,
)
from agent.runtime.process import sigterm_as_interrupt, stderr_log
from netsim.sim.simulator import constant_speed_schedule


class Clock:
    """Tick k+1 after step k; the operator's broadcast for the baselines."""

    def __init__(self, spec: MissionSpec) -> None:
        self.spec = spec
        self.last_tick = -1
        self._schedule: list[float] = []

    def broadcast(self, k: int) -> float | None:
        mission = self.spec.mission
        if mission.method is Method.PROPOSED:
            return None
        if k >= len(self._schedule):
            eta = self.spec.constant_eta if self.spec.constant_eta is not None else 0.1
            self._schedule = constant_speed_schedule(
                mission.trajectory, eta, mission.params.r, max(2 * k, 64)
            )
        return self._schedule[k]

    def tick_after(self, step: int) -> bytes:
        k = step + 1
        self.last_tick = max(self.last_tick, k)
        return encode_tick(Tick(k, self.broadcast(k)))


def main(argv: Sequence[str] | None = None) -> int:
    """A standalone clock process: ticks on ``relay/done`` (relay started with --no-clock)."""
    parser = argparse.ArgumentParser(prog="python -m netsim.radio.clock")
    parser.add_argument("--swarm", default="default")
    add_zenoh_args(parser)
    try:
        args = parser.parse_args(argv)
        options = options_from_args(args)
    except SystemExit as exc:
        return int(exc.code or 0) and 2
    except ZenohSetupError as exc:
        print(f"clock: {exc}", file=sys.stderr)
        return 2

    log = stderr_log("clock")
    sigterm_as_interrupt()
    q = WakeQueue()
    session = open_session(options, log)
    s = args.swarm
    keep: list[Declared] = [
        session.declare_subscriber(topics.mission(s), sample_callback(q, "mission")),
        session.declare_subscriber(topics.relay_done(s), sample_callback(q, "done")),
        session.liveliness().declare_token(topics.alive(s, "clock", 0)),
    ]
    session.get(topics.mission(s), reply_callback(q, "mission"), timeout=5.0)
    import zenoh

    pub = session.declare_publisher(
        topics.clock(s), congestion_control=zenoh.CongestionControl.BLOCK
    )
    clock: Clock | None = None
    malformed = 0
    try:
        while True:
            q.wait(1.0)
            for event in q.drain():
                if event.kind == "mission" and clock is None:
                    try:
                        spec = decode_mission(event.payload)
                    except MissionError:
                        malformed += 1
                        continue
                    if spec.time_mode is TimeMode.LOCKSTEP and spec.swarm == s:
                        clock = Clock(spec)
                elif event.kind == "done" and clock is not None:
                    try:
                        done = decode_done(event.payload)
                    except ControlError:
                        malformed += 1
                        continue
                    if done.step + 1 > clock.last_tick:
                        pub.put(clock.tick_after(done.step))
    except KeyboardInterrupt:
        log(f"stopped ({malformed} malformed payloads dropped)")
        return 0
    finally:
        for entity in keep:
            entity.undeclare()
        session.close()


if __name__ == "__main__":
    sys.exit(main())
