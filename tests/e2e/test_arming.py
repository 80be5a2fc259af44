"""An agent process with ``--arm`` whose vehicle refuses to arm: one clear log line, status
phase ``refused`` with the reason, and it never joins the mission (no message on its tx)."""

from __future__ import annotations

import json
import threading

import zenoh
from harness import PY, Procs, client, free_udp_ports, small_mission, swarm, wait_for

from agent.codec.mission import encode_mission
from agent.net import topics


def test_a_refused_arm_is_reported_and_the_robot_stays_out(procs: Procs, endpoint: str) -> None:
    s = "refuse"
    port = free_udp_ports(1)[0]
    zargs = ["--connect", endpoint, "--insecure-plain-tcp"]
    procs.start("router", swarm("router", "--listen", endpoint, "--insecure-plain-tcp"))
    procs.start(
        "vehicles",
        [PY, "-m", "netsim.vehicle.main", "--positions", "[[10.0, 20.0]]", "--ports", str(port),
         "--lockstep", "--swarm", s, "--not-ready", "0", *zargs],
    )  # fmt: skip
    agent = procs.start(
        "agent", swarm("agent", "--id", "0", "--swarm", s, "--vehicle", f"udpout:127.0.0.1:{port}",
                       "--arm", *zargs)
    )  # fmt: skip
    payload = encode_mission(small_mission(s, 1))
    statuses: list[dict] = []
    sent: list[bytes] = []
    lock = threading.Lock()

    def on_status(sample: zenoh.Sample) -> None:
        with lock:
            statuses.append(json.loads(sample.payload.to_bytes()))

    def on_tx(sample: zenoh.Sample) -> None:
        with lock:
            sent.append(sample.payload.to_bytes())

    with client(endpoint) as session:
        keep = [
            session.declare_subscriber(topics.status(s, 0), on_status),
            session.declare_subscriber(topics.tx(s, 0), on_tx),
            session.declare_queryable(topics.mission(s), lambda q: q.reply(q.key_expr, payload)),
        ]
        session.put(topics.mission(s), payload)

        def refused() -> dict | None:
            with lock:
                return next((x for x in statuses if x["phase"] == "refused"), None)

        status = wait_for(refused, 30, "the agent to report the refusal")
        reason = (
            "arming refused: MAV_RESULT_DENIED "
            "(autopilot: 'Arming denied: pre-arm check failed (not ready)')"
        )
        assert status["autopilot"]["refusal"] == reason and not status["autopilot"]["armed"]
        log = procs.log("agent")
        assert log.count(f"autopilot: {reason}; not flying") == 1
        assert agent.poll() is None  # it stays up, reporting, out of the mission
        with lock:
            assert sent == []  # not even the step -1 message
        del keep
