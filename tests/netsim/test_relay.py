"""netsim.radio.relay.Relay, the protocol logic without Zenoh: gating by TRUE position, the lockstep
barrier (deadline, dead robots, pacing), loss, partitions, counters."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agent.codec.mission import MissionSpec, TimeMode, encode_mission
from agent.codec.plan_seal import PlanSigner, mission_tag
from agent.codec.truth import encode_truth
from agent.codec.wire import decode_batch, decode_tick, encode_message
from agent.core.controller import Method, Mission, initial_message, initial_state
from agent.net import topics
from agent.net.events import EVENT_LIMIT, Event
from agent.net.topics import Ack, Command, decode_done, encode_ack, encode_command
from netsim.radio.relay import Partition, Relay, RelayConfig, event_queue
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.impairment import Impairment

SCALE_M = 100.0
S = "t"


def _spec(n: int = 4, time_mode: TimeMode = TimeMode.LOCKSTEP) -> MissionSpec:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    params = sc.mission_params(n=n).with_(r=0.5)
    return MissionSpec(Mission(sc.trajectory, params, Method.PROPOSED, 0), S, time_mode, 1.0, 100.0)


#: true positions (normalised): 0-1 and 2-3 within r = 0.5 of each other, the pairs 2 apart
TRUE = {0: (0.0, 0.0), 1: (0.4, 0.0), 2: (2.0, 0.0), 3: (2.3, 0.0)}


def _relay(config: RelayConfig | None = None, n: int = 4, **kw) -> tuple[Relay, MissionSpec]:
    spec = _spec(n, **kw)
    relay = Relay(config or RelayConfig(swarm=S), lambda _t: None)
    relay.on_mission(encode_mission(spec), 0.0)
    for i in range(n):
        relay.on_alive(topics.alive(S, "agent", i), False)
    return relay, spec


def _truth(relay: Relay, stamp: int, ids=TRUE) -> None:
    items = [(i, TRUE[i][1] * SCALE_M, TRUE[i][0] * SCALE_M) for i in ids]
    relay.on_truth(encode_truth(stamp, items))


def _tx(relay: Relay, spec: MissionSpec, i: int, step: int, claimed=(0.0, 0.0)) -> None:
    state = initial_state(i, spec.mission)
    message = initial_message(state, claimed)
    if step != -1:
        message = replace(message, step=step)
    relay.on_tx(topics.tx(S, i), encode_message(message), None, 0.0)


def _batches(out) -> dict[int, list[int]]:
    got = {}
    for p in out:
        i = topics.agent_of(p.key)
        if i is not None and p.key.endswith("/rx"):
            got[i] = [m.sender for m in decode_batch(p.payload).messages]
    return got


def test_gates_by_true_position_not_by_what_messages_claim() -> None:
    relay, spec = _relay()
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1, claimed=(2.0, 0.0))  # everyone claims to be next to robot 2
    out = relay.poll(1.0)
    assert _batches(out) == {0: [1], 1: [0], 2: [3], 3: [2]}
    done = decode_done(next(p.payload for p in out if p.key.endswith("relay/done")))
    assert done.step == -1 and done.included == (0, 1, 2, 3) and not done.late
    tick = decode_tick(next(p.payload for p in out if p.key.endswith("/clock")))
    assert tick.step == 0
    stats = relay.stats()
    assert stats["delivered"] == 4 and [0, 1, 1, 0, 0] in stats["links"]


def test_waits_for_truth_of_the_next_step_and_for_every_live_robot() -> None:
    relay, spec = _relay()
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    relay.poll(1.0)
    for i in range(4):
        _tx(relay, spec, i, 0)
    assert relay.poll(1.1) == []  # truth still at stamp 0: the vehicles have not moved yet
    _truth(relay, 1, ids=[0, 1, 2])
    assert relay.poll(1.2) == []  # robot 3's vehicle has not reported
    relay.on_alive(topics.alive(S, "agent", 3), True)  # ... and robot 3 died meanwhile
    out = relay.poll(1.3)
    assert _batches(out) == {0: [1], 1: [0], 2: []}
    done = decode_done(next(p.payload for p in out if p.key.endswith("relay/done")))
    assert done.included == (0, 1, 2) and done.dead == (3,)


def test_a_late_robot_is_left_out_after_the_deadline() -> None:
    relay, spec = _relay(RelayConfig(swarm=S, step_deadline_s=2.0))
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    forwarded = relay.poll(1.0)
    _truth(relay, 1)
    for i in (0, 2, 3):
        _tx(relay, spec, i, 0)
    assert relay.poll(1.9) == []
    # waiting: step -1's batches and tick 0 again every second (lost to a router restart?)
    assert relay.poll(2.0) == forwarded and relay.poll(2.9) == []
    assert relay.stats()["repeated"] == 1
    out = relay.poll(3.1)
    done = decode_done(next(p.payload for p in out if p.key.endswith("relay/done")))
    assert done.late == (1,) and done.included == (0, 2, 3)
    assert _batches(out)[1] == [0]  # alive, so it still hears its neighbours
    assert relay.stats()["late"] == {"1": 1}


def test_paced_waits_for_the_ground_station_which_may_remove_robots() -> None:
    relay, spec = _relay(RelayConfig(swarm=S, paced=True))
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    assert relay.poll(1.0)  # step -1 needs no ack
    _truth(relay, 1)
    for i in range(4):
        _tx(relay, spec, i, 0)
    assert relay.poll(1.1) == []
    relay.on_ack(encode_ack(Ack(0, (1,))))
    assert _batches(relay.poll(1.2)) == {0: [], 2: [3], 3: [2]}
    relay.on_alive(topics.alive(S, "agent", 1), False)  # a stale token cannot bring it back
    assert 1 not in relay.alive


def test_partitions_and_loss_are_counted_per_link() -> None:
    cut = Partition(groups=(frozenset({0}), frozenset({1, 2, 3})))
    relay, spec = _relay(RelayConfig(swarm=S, partition=cut))
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    assert _batches(relay.poll(1.0)) == {0: [], 1: [], 2: [3], 3: [2]}
    assert relay.stats()["dropped_partition"] == 2

    line = Partition(line=((1.0, -1.0), (1.0, 1.0)), from_step=5)  # x = 1, from step 5 on
    assert line.cuts(0, 2, TRUE[0], TRUE[2]) and not line.cuts(0, 1, TRUE[0], TRUE[1])
    assert not line.active(4) and line.active(5)

    relay, spec = _relay(RelayConfig(swarm=S, radio=Impairment(loss=1.0)))
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    assert _batches(relay.poll(1.0)) == {0: [], 1: [], 2: [], 3: []}
    stats = relay.stats()
    assert stats["dropped_loss"] == 4 and stats["delivered"] == 0


def test_the_relay_stops_only_on_its_own_missions_stop() -> None:
    """A stop recorded in another run (another server's key) or naming no mission is
    dropped and counted, as the agents do; before any mission every stop is taken."""
    this, earlier = PlanSigner(), PlanSigner()
    relay = Relay(RelayConfig(swarm=S), lambda _t: None)
    relay.on_mission(encode_mission(replace(_spec(), plan_key=this.public_key)), 0.0)
    for tag in (mission_tag(earlier.public_key), ""):
        relay.on_cmd(topics.cmd(S, "stop"), encode_command(Command("stop", "x", mission=tag)))
    assert not relay.stopped and relay.stats()["cmd_stale"] == 2
    genuine = encode_command(Command("stop", "x", mission=mission_tag(this.public_key)))
    relay.on_cmd(topics.cmd(S, "stop"), genuine)
    assert relay.stopped
    waiting = Relay(RelayConfig(swarm=S), lambda _t: None)
    waiting.on_cmd(topics.cmd(S, "stop"), encode_command(Command("stop", "x", mission="ab")))
    assert waiting.stopped and waiting.stats()["cmd_stale"] == 0


def test_bad_payloads_are_counted() -> None:
    relay, spec = _relay()
    relay.on_tx(topics.tx(S, 0), b"junk", None, 0.0)
    state = initial_state(1, spec.mission)
    relay.on_tx(topics.tx(S, 0), encode_message(initial_message(state, (0.0, 0.0))), None, 0.0)
    relay.on_truth(b"\x01")
    relay.on_mission(b"{", 0.0)
    relay.on_cmd(topics.cmd(S, "stop"), b"stop!")
    relay.on_ack(b"[]")
    assert relay.stats()["malformed"] == {
        "tx": 1,
        "tx_spoofed": 1,
        "truth": 1,
        "mission": 1,
        "cmd": 1,
        "ack": 1,
    }


@pytest.mark.parametrize("latency_ms", [0.0, 50.0])
def test_realtime_forwards_on_arrival_after_the_latency(latency_ms: float) -> None:
    relay, spec = _relay(
        RelayConfig(swarm=S, radio=Impairment(latency_ms=latency_ms)), time_mode=TimeMode.REALTIME
    )
    _truth(relay, 123)
    relay.on_tx(topics.tx(S, 2), _encoded(spec, 2), (7).to_bytes(8, "little"), 10.0)
    if latency_ms:
        assert relay.poll(10.0 + latency_ms / 1000.0 - 1e-3) == []
    out = relay.poll(10.0 + latency_ms / 1000.0)
    assert _batches(out) == {3: [2]}
    assert out[0].attachment == (7).to_bytes(8, "little")
    assert np.isfinite(relay.pos).all()


def _encoded(spec: MissionSpec, i: int) -> bytes:
    return encode_message(initial_message(initial_state(i, spec.mission), (0.0, 0.0)))


def test_poll_returns_when_every_participant_has_died() -> None:
    # the livelock of a loaded CI run: with nobody alive, every step was "complete" at once and
    # poll never returned, so the relay never handled its own stop command
    relay, spec = _relay()
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    tick = next(p.payload for p in relay.poll(1.0) if p.key.endswith("/clock"))
    assert decode_tick(tick).step == 0
    for i in range(4):
        relay.on_alive(topics.alive(S, "agent", i), True)
    assert relay.poll(2.0) == [] and relay.poll(100.0) == []  # returns, forwards nothing
    assert relay.step == 0
    assert relay.wait_s(100.0) == 0.5  # and does not spin: nothing is due without an event


def test_a_restarted_robot_is_taken_back_and_awaited_once_it_steps_again() -> None:
    """Robot 1's process dies at step 0 (its token goes) and comes back at step 2 (a new
    token): it gets its batch at once, and is awaited again from its first tx of a current
    step on; its step -1 announcements are stale.  An ack naming it once its token went
    removes nothing (``swarm up`` names only robots whose agent is still up, so no ack of a
    process gone can overtake the new token)."""
    relay, spec = _relay()
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    relay.poll(1.0)  # step -1 forwarded
    relay.on_alive(topics.alive(S, "agent", 1), True)  # robot 1 killed
    _truth(relay, 1, ids=[0, 2, 3])
    for i in (0, 2, 3):
        _tx(relay, spec, i, 0)
    assert 1 not in _batches(relay.poll(1.1))  # step 0, without it
    relay.on_ack(encode_ack(Ack(0, (1,))))  # the ground's word on the process that went
    relay.on_alive(topics.alive(S, "agent", 1), False)  # restarted: a new token
    assert 1 in relay.alive
    _tx(relay, spec, 1, -1)  # its announcement, stale
    _truth(relay, 2, ids=[0, 2, 3])
    for i in (0, 2, 3):
        _tx(relay, spec, i, 1)
    out = relay.poll(1.2)  # step 1: not awaited (it has not stepped yet), but it hears
    assert _batches(out) == {0: [], 1: [0], 2: [3], 3: [2]}
    assert relay.counts["stale_tx"] == 1
    _truth(relay, 3, ids=[0, 2, 3])
    for i in (0, 1, 2, 3):
        _tx(relay, spec, i, 2)
    assert relay.poll(1.3) == []  # step 2: its vehicle's truth at stamp 3 is awaited now
    _truth(relay, 3, ids=[1])
    assert _batches(relay.poll(1.4)) == {0: [1], 1: [0], 2: [3], 3: [2]}


def test_every_tx_of_a_step_is_forwarded_and_step_minus_1_repeats_replace_each_other() -> None:
    """As the air would: two messages of robot 1 for step 0 (one forged on its own key, then
    the genuine one) both reach robot 0, which judges them (agent.core.plausibility), but
    the step waits for the plausible one; the announcements of step -1, repeated until
    tick 0, reach it once."""
    relay, spec = _relay()
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    _tx(relay, spec, 1, -1, claimed=(0.1, 0.0))  # robot 1 announces again
    out = relay.poll(1.0)
    assert _batches(out)[0] == [1]
    rx0 = next(p.payload for p in out if p.key == topics.rx(S, 0))
    assert decode_batch(rx0).messages[0].position == (0.1, 0.0)  # the latest
    _tx(relay, spec, 1, 0, claimed=(9.0, 0.0))  # teleported: 9 > 2 (1/2 + eta) r
    for i in (0, 2, 3):
        _tx(relay, spec, i, 0)
    _truth(relay, 1)
    assert relay.poll(1.1) == []  # the forged one does not stand for robot 1's tx
    _tx(relay, spec, 1, 0, claimed=(0.1, 0.0))
    assert _batches(relay.poll(1.2))[0] == [1, 1]
    assert relay.stats()["implausible_tx"] == 1


def test_a_repeated_tx_is_forwarded_once() -> None:
    """An agent that waited a step deadline for its tick sends its tx again (the same bytes):
    its neighbours get it once, as without the repeat."""
    relay, spec = _relay()
    _truth(relay, 0)
    for i in range(4):
        _tx(relay, spec, i, -1)
    relay.poll(1.0)
    _truth(relay, 1)
    for i in (0, 1, 1, 2, 3):  # robot 1's tx of step 0 twice
        _tx(relay, spec, i, 0)
    assert _batches(relay.poll(1.1))[0] == [1]


def test_the_relays_full_queue_drops_only_tx() -> None:
    """EVENT_LIMIT events behind, the relay loses the newest tx (the agents repeat theirs),
    never a truth, an ack, a command, a mission or a liveliness change."""
    q = event_queue()
    try:
        for k in range(EVENT_LIMIT + 3):
            q.put(Event("tx", topics.tx("s", k % 5), b""))
        for kind in ("truth", "ack", "cmd", "mission", "alive"):
            q.put(Event(kind, kind, b""))
        kinds = [e.kind for e in q.drain()]
        assert q.dropped == 3 and kinds.count("tx") == EVENT_LIMIT
        assert kinds[EVENT_LIMIT:] == ["truth", "ack", "cmd", "mission", "alive"]
    finally:
        q.close()
