"""Who may publish and subscribe to what: the router's access control, default deny.

One description (:func:`roles`: identity -> :class:`Grants`, built from the key builders of
:mod:`agent.net.topics`) gives the whole Zenoh ``access_control`` block
(:func:`access_control`), whose subjects are the certificates' common names
(groundstation.keys).  The router applies it to every message that enters or leaves it; what
no rule allows is refused (``default_permission: "deny"``; an explicit allow is needed for a
subscription, a publication, a query, a reply, a liveliness token).

* robot i publishes only its own keys (``agent/<i>/tx``, ``telemetry``, ``status``, ``ack``,
  liveliness ``alive/agent/<i>``) and hears only what it needs: the mission, the commands,
  its own waypoint revisions, the clock, and its ``rx`` (relayed) or every ``tx`` (direct);
* only the ground station publishes commands, missions, waypoints and the ground ack, and
  only it answers the mission and operator queries;
* the relay publishes only the ``rx`` batches, its counters, ``relay/done`` and the clock;
* the simulated truth comes only from the vehicle emulator;
* the recorder only listens;
* another router (a swarm spanning machines) is trusted with everything of this swarm.

Zenoh's matching (eclipse-zenoh 1.10): a rule applies to a message whose key expression its
key expressions *include*, so a subscription to ``agent/*/tx`` needs a rule naming
``agent/*/tx`` (or wider), not one per robot.  The router also tells a client of the
subscribers that match what it publishes (a declaration, egress), and a client that is not
told drops its own puts: every identity is told of every declaration of its swarm
(:attr:`Grants.routes`; measured: without it robot i's ``tx`` never left robot i).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass

from agent.net import topics

__all__ = ["Grants", "access_control", "roles"]


@dataclass(frozen=True, slots=True)
class Grants:
    """What one identity may do, as key expressions."""

    put: tuple[str, ...] = ()  #: publish on
    subscribe: tuple[str, ...] = ()  #: subscribe to (and be sent the samples of)
    query: tuple[str, ...] = ()  #: send queries on (and be sent the replies)
    serve: tuple[str, ...] = ()  #: answer queries on (a queryable)
    tokens: tuple[str, ...] = ()  #: declare liveliness tokens on
    watch: tuple[str, ...] = ()  #: watch liveliness (subscriber, query) on
    #: be told of others' subscribers and queryables on: a publisher that is not sends
    #: nothing (Zenoh's writer-side filtering: the router declares matching subscribers)
    routes: tuple[str, ...] = ()


ROUTER_SUBJECT = "router"


def roles(
    swarm: str,
    robots: Iterable[int],
    direct: bool = False,
    revoked: Collection[str] = (),
) -> dict[str, Grants]:
    """The grants of every identity of swarm ``swarm`` (common name -> grants): robots
    ``robots`` (``robot<i>``), ``ground``, ``relay``, ``vehicles``, ``recorder``, ``router``.
    ``direct``: robots hear every ``tx`` (no relay).  A revoked name gets nothing.

    This is the one description the rules are generated from; the topic registry's
    publisher/subscriber table is to replace its body."""
    s = swarm
    everything = f"swarm/{s}/**"
    told = (everything,)
    table: dict[str, Grants] = {}
    for i in robots:
        table[f"robot{i}"] = Grants(
            put=(topics.tx(s, i), topics.telemetry(s, i), topics.status(s, i),
                 topics.agent_ack(s, i)),
            subscribe=(topics.mission(s), topics.cmd_all(s), topics.agent_mission(s, i),
                       topics.clock(s), topics.tx_all(s) if direct else topics.rx(s, i)),
            query=(topics.mission(s),),
            tokens=(topics.alive(s, "agent", i),),
            routes=told,
        )  # fmt: skip
    table["ground"] = Grants(  # the mission server, the monitor of swarm up, the operator CLI
        put=(topics.mission(s), f"swarm/{s}/agent/*/mission", f"swarm/{s}/cmd/*",
             topics.ground_ack(s)),
        subscribe=(everything,),
        query=(topics.mission(s), topics.operator(s)),
        serve=(topics.mission(s), topics.operator(s)),
        watch=(f"swarm/{s}/alive/**",),
        routes=told,
    )  # fmt: skip
    table["relay"] = Grants(  # the range-gated relay and the lockstep clock (netsim.radio)
        put=(topics.rx_all(s), topics.relay_done(s), topics.relay_stats(s), topics.clock(s)),
        subscribe=(topics.tx_all(s), topics.truth(s), topics.mission(s), topics.cmd_all(s),
                   topics.ground_ack(s), topics.relay_done(s)),
        query=(topics.mission(s),),
        tokens=(topics.alive(s, "netsim", 0), topics.alive(s, "clock", 0)),
        watch=(topics.alive_all(s, "agent"),),
        routes=told,
    )  # fmt: skip
    table["vehicles"] = Grants(  # the emulator: the only source of the simulated truth
        put=(topics.truth(s), f"swarm/{s}/vehicles/stats"),
        tokens=(topics.alive_all(s, "vehicle"),),
        routes=told,
    )
    table["recorder"] = Grants(
        subscribe=(everything,),
        query=(topics.mission(s),),
        tokens=(topics.alive(s, "recorder", 0),),
        watch=(f"swarm/{s}/alive/**",),
        routes=told,
    )
    table[ROUTER_SUBJECT] = Grants(
        put=(everything,), subscribe=(everything,), query=(everything,), serve=(everything,),
        tokens=(everything,), watch=(everything,), routes=told,
    )  # fmt: skip
    return {name: grants for name, grants in table.items() if name not in revoked}


#: (grants field, message types, flow) of every allow rule: what enters the router from the
#: subject (ingress) and what the router sends it (egress)
_RULES = (
    ("put", ("put", "delete"), "ingress"),
    ("subscribe", ("declare_subscriber",), "ingress"),
    ("subscribe", ("put", "delete"), "egress"),
    ("query", ("query",), "ingress"),
    ("query", ("reply",), "egress"),
    ("serve", ("declare_queryable", "reply"), "ingress"),
    ("serve", ("query",), "egress"),
    ("tokens", ("liveliness_token",), "ingress"),
    ("watch", ("declare_liveliness_subscriber", "liveliness_query"), "ingress"),
    ("watch", ("liveliness_token", "reply"), "egress"),
    ("routes", ("declare_subscriber", "declare_queryable"), "egress"),
)


def access_control(table: Mapping[str, Grants]) -> dict:
    """Zenoh's ``access_control`` block for ``table``: default deny, one subject per
    identity (its certificate's common name), one allow rule per (identity, kind, flow)."""
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for name, grants in table.items():
        subjects.append({"id": name, "cert_common_names": [name]})
        ids = []
        for field, messages, flow in _RULES:
            keys = getattr(grants, field)
            if not keys:
                continue
            rule_id = f"{name} {field} {flow}"
            rules.append({
                "id": rule_id, "permission": "allow", "flows": [flow],
                "messages": list(messages), "key_exprs": list(keys),
            })  # fmt: skip
            ids.append(rule_id)
        if ids:
            policies.append({"id": name, "rules": ids, "subjects": [name]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
