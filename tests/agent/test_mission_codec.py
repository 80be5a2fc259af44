"""agent.codec.mission: exact round trips and validation that names the field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.codec.mission import (
    MissionError,
    MissionSpec,
    TimeMode,
    decode_mission,
    encode_mission,
    mission_to_dict,
    same_but_plan,
    with_plan,
)
from agent.core.controller import Method, Mission
from agent.core.region import Trajectory
from netsim.scenario.loader import load_scenario
from netsim.scenario.shipped import SCENARIO_DIR

SCENARIOS = SCENARIO_DIR


def _spec(name: str = "corridor", n: int = 10) -> MissionSpec:
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    mission = Mission(scenario.trajectory, scenario.mission_params(n=n), Method.PROPOSED, 3)
    return MissionSpec(mission, "s1", TimeMode.LOCKSTEP, 0.1, 417.25, None)


@pytest.mark.parametrize("name", ["corridor", "two_rooms"])
def test_round_trip_is_exact(name: str) -> None:
    spec = _spec(name)
    back = decode_mission(encode_mission(spec))
    assert mission_to_dict(back) == mission_to_dict(spec)
    assert back.mission.params == spec.mission.params
    for a, b in zip(
        back.mission.trajectory.waypoints, spec.mission.trajectory.waypoints, strict=True
    ):
        assert a.shape.tobytes() == b.shape.tobytes()
        assert a.angle == b.angle and a.center == b.center
    assert back.mission.trajectory.leg_lengths == spec.mission.trajectory.leg_lengths
    sigma = 1.2345678
    assert np.array_equal(
        back.mission.trajectory.vertices_at(sigma), spec.mission.trajectory.vertices_at(sigma)
    )
    assert back.period_ms == 100


def _mutated(change) -> bytes:
    data = mission_to_dict(_spec())
    change(data)
    return json.dumps(data).encode()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d.update(version=2), "version: unsupported version 2"),
        (lambda d: d.update(format="x"), "format"),
        (lambda d: d.pop("scale_m"), "scale_m: missing"),
        (lambda d: d.update(extra=1), "extra: unknown key"),
        (lambda d: d.update(period_s=-1.0), "period_s: must be a positive"),
        (lambda d: d.update(period_s="1"), "period_s: must be a number"),
        (lambda d: d.update(time_mode="fast"), "time_mode"),
        (lambda d: d.update(method="magic"), "method"),
        (lambda d: d.update(swarm="a/b"), "swarm"),
        (lambda d: d.update(leader=99), "leader"),
        (lambda d: d["params"].update(eta=2.0), "params: eta must be in"),
        (lambda d: d["params"].update(n=1.5), "params.n: must be an integer"),
        (lambda d: d["params"].pop("r"), "params.r: missing"),
        (lambda d: d.update(waypoints=[]), "waypoints: must be a non-empty array"),
        (lambda d: d["waypoints"][1]["shape"].pop(), "waypoints\\[1\\].shape: must have as many"),
        (lambda d: d["waypoints"][0]["shape"].reverse(), "counter-clockwise"),
        (lambda d: d["waypoints"][0].update(center=[0.0]), "waypoints\\[0\\].center"),
    ],
)
def test_invalid_missions_name_the_field(change, match: str) -> None:
    with pytest.raises(MissionError, match=match):
        decode_mission(_mutated(change))


def test_garbage_is_rejected() -> None:
    good = encode_mission(_spec())
    for bad in (b"", b"\xff\xfe", good[:-5], b"[1, 2]", b"null", b'{"a": NaN}', b"1" * 10):
        with pytest.raises(MissionError):
            decode_mission(bad)
    with pytest.raises(MissionError, match="exceeds"):
        decode_mission(b" " * (5 * 1024 * 1024))
    nan = _mutated(lambda d: d.update(scale_m=float("nan")))
    with pytest.raises(MissionError, match="non-finite"):
        decode_mission(nan)


def test_revision_round_trips_and_is_checked() -> None:
    spec = _spec()
    assert mission_to_dict(spec)["revision"] == 0
    shorter = with_plan(spec, 4, Trajectory(spec.mission.trajectory.waypoints[:3]))
    back = decode_mission(encode_mission(shorter))
    assert back.revision == 4 and len(back.mission.trajectory.waypoints) == 3
    assert same_but_plan(back, spec) and not same_but_plan(back, _spec(n=11))
    data = mission_to_dict(spec)
    del data["revision"]  # absent: revision 0 (missions written before revisions existed)
    assert decode_mission(json.dumps(data).encode()).revision == 0
    for bad, match in ((-1, "revision: must be in 0"), (1.5, "revision: must be an integer")):
        with pytest.raises(MissionError, match=match):
            decode_mission(json.dumps(mission_to_dict(spec) | {"revision": bad}).encode())
