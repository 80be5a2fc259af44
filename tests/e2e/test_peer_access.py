"""Robots as peers (``--topology peer``, docs/lab.md) take messages straight from each other,
past any router: each peer enforces the access control itself.  Two real Zenoh peers on
loopback, mutual TLS with keystore identities, the swarm's generated rules: robot 1's own tx
reaches robot 0; robot 1 publishing as robot 0 is refused by robot 0, whichever side dialled."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
import zenoh
from harness import free_tcp_port, wait_for

from agent.net.access import access_control, roles
from agent.net.zenoh_config import TlsFiles, ZenohOptions, zenoh_config
from groundstation.keys import create_keystore, issue

S = "peeracl"


@pytest.mark.parametrize(
    ("listener", "rules"),
    [("robot0", True), ("robot1", True), ("robot0", False)],
    ids=["robot0-listens", "robot1-listens", "control-without-rules"],
)
def test_a_peer_refuses_a_peer_that_publishes_as_another_robot(
    tmp_path: Path, listener: str, rules: bool
) -> None:
    """Robot 1 publishes its own tx and a forged one as robot 0, straight to peer robot 0:
    only its own arrives.  The control: the same two peers without the rules
    (--insecure-plain-tcp lets a peer run without them) let the forgery through, so what
    refuses it is robot 0's own access control."""
    store = create_keystore(tmp_path / "ks", 2)
    for name in ("robot0", "robot1"):  # each may be dialled: its certificate names 127.0.0.1
        issue(store, name, ips=["127.0.0.1"])
    acl = tmp_path / "acl.json"
    acl.write_text(json.dumps(access_control(roles(S, range(2), direct=True))))
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"

    def options(name: str) -> ZenohOptions:
        tls = TlsFiles(store.ca_certificate, store.certificate(name), store.key(name))
        listens = name == listener
        return ZenohOptions("peer", () if listens else (endpoint,),
                            (endpoint,) if listens else (), tls=tls, insecure_plain_tcp=not rules,
                            access_control=acl if rules else None)  # fmt: skip

    heard: list[str] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            heard.append(f"{sample.key_expr} {sample.payload.to_bytes().decode()}")

    first, second = sorted(("robot0", "robot1"), key=lambda n: n != listener)
    sessions = {first: zenoh.open(zenoh_config(options(first)))}
    sessions[second] = zenoh.open(zenoh_config(options(second)))
    try:
        robot0, robot1 = sessions["robot0"], sessions["robot1"]
        sub = robot0.declare_subscriber(f"swarm/{S}/agent/*/tx", on_sample)

        def own_heard() -> bool:
            # the forgery first, then robot 1's own tx on the same link: once the own one is
            # heard, the forgery (sent before it, in order) has been let through or refused
            robot1.put(f"swarm/{S}/agent/0/tx", b"forged")
            robot1.put(f"swarm/{S}/agent/1/tx", b"own")
            with lock:
                return heard.count(f"swarm/{S}/agent/1/tx own") >= 3

        wait_for(own_heard, 60.0, "robot 1's own tx at robot 0", poll_s=0.1)
        own, forged = f"swarm/{S}/agent/1/tx own", f"swarm/{S}/agent/0/tx forged"
        with lock:
            assert set(heard) == ({own} if rules else {own, forged})
        sub.undeclare()
    finally:
        for session in sessions.values():
            session.close()
