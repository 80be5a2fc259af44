"""The in-process simulator's impaired radio: the relay's deliveries message for message (loss,
latency, jitter and so reordering, same seeded draws), deterministic runs, and the safety
flags of the summary."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agent.codec.mission import MissionSpec, TimeMode, encode_mission
from agent.codec.truth import encode_truth
from agent.codec.wire import decode_batch, encode_message
from agent.core.controller import Method, Mission, initial_message, initial_state
from agent.net import topics
from netsim.radio.relay import Relay, RelayConfig
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR
from netsim.sim.evaluation import inadmissible_move
from netsim.sim.impairment import Impairment, LinkDraws
from netsim.sim.metrics import pair_stats
from netsim.sim.simulator import RobotSwarm, SimConfig, run

S = "t"
SCALE_M = 100.0
N = 6
#: positions on a 1/8 grid (exact in metres and back), some within r = 0.5 of each other
POS = np.array([(0.0, 0.0), (0.25, 0.0), (0.5, 0.125), (0.25, 0.375), (1.5, 0.0), (1.75, 0.0)])


def _mission() -> Mission:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    return Mission(sc.trajectory, sc.mission_params(n=N).with_(r=0.5), Method.PROPOSED, 0)


def _relay_deliveries(radio: Impairment, seed: int, steps: int) -> list[dict[int, list]]:
    mission = _mission()
    spec = MissionSpec(mission, S, TimeMode.LOCKSTEP, 1.0, SCALE_M)
    relay = Relay(RelayConfig(swarm=S, radio=radio, seed=seed), lambda _t: None)
    relay.on_mission(encode_mission(spec), 0.0)
    for i in range(N):
        relay.on_alive(topics.alive(S, "agent", i), False)
    out = []
    for s in range(-1, steps - 1):
        items = [(i, POS[i][1] * SCALE_M, POS[i][0] * SCALE_M) for i in range(N)]
        relay.on_truth(encode_truth(s + 1, items))
        for i in range(N):
            m = replace(initial_message(initial_state(i, mission), tuple(POS[i])), step=s)
            relay.on_tx(topics.tx(S, i), encode_message(m), None, 0.0)
        got: dict[int, list] = {}
        for p in relay.poll(float(s + 2)):
            i = topics.agent_of(p.key)
            if i is not None and p.key.endswith("/rx"):
                got[i] = sorted((m.sender, m.step) for m in decode_batch(p.payload).messages)
        out.append(got)
    return out


def _sim_deliveries(radio: Impairment, seed: int, steps: int) -> list[dict[int, list]]:
    mission = _mission()
    swarm = RobotSwarm(mission, POS, None, LinkDraws(radio, seed))
    neighbours = pair_stats(POS, mission.params.r, 0.0).neighbours
    out = []
    for s in range(-1, steps - 1):
        swarm.outbox = {
            i: replace(initial_message(initial_state(i, mission), tuple(POS[i])), step=s)
            for i in range(N)
        }
        due = swarm._deliver(list(range(N)), neighbours)
        out.append({i: sorted((m.sender, m.step) for m in due.get(i, [])) for i in range(N)})
        swarm.k += 1
    return out


@pytest.mark.parametrize(
    "radio",
    [
        Impairment(),
        Impairment(loss=0.3),
        Impairment(latency_steps=2),
        Impairment(loss=0.5, latency_steps=1, jitter_steps=2),
    ],
)
def test_simulator_delivers_what_the_relay_delivers(radio: Impairment) -> None:
    relay = _relay_deliveries(radio, 5, 12)
    sim = _sim_deliveries(radio, 5, 12)
    assert sim == relay
    heard = [(j, m) for step in sim for msgs in step.values() for j, m in msgs]
    assert heard  # something got through


def test_latency_and_jitter_delay_and_reorder() -> None:
    sim = _sim_deliveries(Impairment(latency_steps=2), 0, 6)
    # the messages of step s reach the receivers with the batch of step s + 2
    assert sim[0] == sim[1] == {i: [] for i in range(N)}
    assert {m for msgs in sim[2].values() for _, m in msgs} == {-1}
    jittered = _sim_deliveries(Impairment(jitter_steps=3), 0, 30)
    late = [(k, m) for k, step in enumerate(jittered) for msgs in step.values() for _, m in msgs]
    assert any(m < k - 1 for k, m in late)  # some arrive late ...
    per_link = {}
    overtaken = False
    for step in jittered:
        for i, msgs in step.items():
            for j, m in msgs:
                if m < per_link.get((j, i), -2):
                    overtaken = True
                per_link[(j, i)] = max(per_link.get((j, i), -2), m)
    assert overtaken  # ... behind a newer one on the same link: reordered


def _config(radio: Impairment, seed: int = 3, max_age: int = 4) -> SimConfig:
    sc = load_scenario(SCENARIO_DIR / "corridor.toml")
    return SimConfig(
        trajectory=sc.trajectory,
        params=sc.mission_params(n=10, max_age=max_age),
        seed=seed,
        fault=sc.fault,
        max_steps=60,
        cvt_tolerance=sc.cvt_tolerance,
        radio=radio,
        vectorised=True,  # ignored: the batch path models no radio
    )


def test_impaired_runs_are_deterministic_and_depend_on_the_seed() -> None:
    radio = Impairment(loss=0.3, latency_steps=1, jitter_steps=1)
    a, b = run(_config(radio)), run(_config(radio))
    assert a.metrics == b.metrics and [p.tobytes() for p in a.positions] == [
        p.tobytes() for p in b.positions
    ]
    c = run(_config(radio, seed=4))
    assert c.metrics != a.metrics
    assert _config(radio).per_robot and not _config(Impairment(), max_age=0).per_robot


def test_an_inadmissible_move_is_no_success() -> None:
    result = run(_config(Impairment(), max_age=0))
    assert result.summary()["admissible"] and not inadmissible_move(result.metrics)
    result.metrics["d_max"][3] = 1.25  # a robot moved 1.25 r in step 3
    assert inadmissible_move(result.metrics) == (
        "inadmissible: a robot moved 1.25 r in one step at step 3"
    )
    assert not result.summary()["admissible"]


def test_a_failed_run_reports_its_figures_up_to_the_failure() -> None:
    config = replace(_config(Impairment(latency_steps=1), max_age=0), max_steps=200)
    result = run(config)  # age-unaware under latency: the failure
    assert result.failure.startswith("disconnected at step") and not result.success
    failed_at = int(result.failure.split()[-1])
    assert len(result.metrics["step"]) > failed_at + 1  # the run went on after it
    s = result.summary()
    end = result.metrics["step"].index(failed_at) + 1
    assert s["until_step"] == failed_at
    assert s["coverage_mean"] == float(np.mean(result.metrics["coverage_cell"][:end]))
    assert s["n_min"] == float(np.min(result.metrics["n_min"][:end]))
