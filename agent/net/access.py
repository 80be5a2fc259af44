"""Who may publish and subscribe to what: the router's access control, default deny.

The topic registry (:data:`agent.net.topics.TOPICS`: each key's publishers and subscribers,
by role) is the one description; :func:`roles` turns it into what each identity may do
(:class:`Grants`, identities named as in groundstation.keys) and :func:`access_control` into
Zenoh's ``access_control`` block, whose subjects are the certificates' common names.  The
router applies it to every message that enters or leaves it; what no rule allows is refused
(``default_permission: "deny"``: an explicit allow is needed for a subscription, a
publication, a query, a reply, a liveliness token).  So, as the registry says:

* robot i publishes only its own keys (``agent/<i>/tx``, ``telemetry``, ``status``, ``ack``,
  liveliness ``alive/agent/<i>``) and hears only what it needs: the mission, the commands,
  its own waypoint revisions, the clock, and its ``rx`` (relayed) or every ``tx`` (direct);
* only the ground station publishes commands, missions, waypoints and the ground ack, and
  only it answers the mission and operator queries;
* the relay (and the lockstep clock in its process) publishes only the ``rx`` batches, its
  counters, ``relay/done`` and the clock; the simulated truth comes only from the emulator;
* the recorder only listens (to everything); another router (a swarm spanning machines) is
  trusted with everything of this swarm.

Zenoh's matching (eclipse-zenoh 1.10): a rule applies to a message whose key expression its
key expressions *include*, so a subscription to ``agent/*/tx`` needs a rule naming
``agent/*/tx`` (or wider), not one per robot.  The router also tells a client of the
subscribers that match what it publishes (a declaration, egress), and a client that is not
told drops its own puts: every identity is told of every declaration of its swarm
(:attr:`Grants.routes`; measured: without it robot i's ``tx`` never left robot i).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass, fields, replace

from agent.net import topics
from agent.net.topics import TOPICS, Kind, Role, Topic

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

    def plus(self, **more: Iterable[str]) -> Grants:
        """These grants and ``more`` (key expressions by field), without repeats."""
        return replace(self, **{
            name: tuple(dict.fromkeys((*getattr(self, name), *keys)))
            for name, keys in more.items()
        })  # fmt: skip


ROUTER_SUBJECT = "router"
#: the identity (certificate common name, groundstation.keys) of each registry role; the
#: lockstep clock runs in the relay's process, with its identity
IDENTITY = {
    Role.RELAY: "relay", Role.CLOCK: "relay", Role.VEHICLES: "vehicles",
    Role.GROUND: "ground", Role.RECORDER: "recorder",
}  # fmt: skip
#: the ``<role>`` of each role's liveliness token ``alive/<role>/<i>``
ALIVE_ROLE = {
    Role.AGENT: "agent", Role.RELAY: "netsim", Role.CLOCK: "clock", Role.VEHICLES: "vehicle",
    Role.RECORDER: "recorder",
}  # fmt: skip
#: what publishers and subscribers of each kind of topic may do (Grants fields)
_PUBLISHER = {Kind.PUT: ("put",), Kind.PUT_QUERY: ("put", "serve"), Kind.QUERY: ("query",),
              Kind.LIVELINESS: ("tokens",)}  # fmt: skip
_SUBSCRIBER = {Kind.PUT: ("subscribe",), Kind.PUT_QUERY: ("subscribe", "query"),
               Kind.QUERY: ("serve",), Kind.LIVELINESS: ("watch",)}  # fmt: skip


def _keys(topic: Topic, s: str, role: Role, robot: int | None, publishing: bool) -> str:
    """The key expression of ``topic`` for ``role`` (robot ``robot`` for an agent)."""
    fixed: dict[str, object] = {}
    if topic.kind is Kind.LIVELINESS:
        if publishing:
            fixed["role"] = ALIVE_ROLE[role]
        else:
            return topics.alive_any(s)  # watchers watch every role (alive/**)
    if robot is not None and "i" in topic.fields():
        fixed["i"] = robot  # an agent's own keys: its own <i>
    return topic.wildcard(s, **fixed)


def roles(
    swarm: str,
    robots: Iterable[int],
    direct: bool = False,
    revoked: Collection[str] = (),
    routers: Iterable[str] = (),
) -> dict[str, Grants]:
    """What every identity of swarm ``swarm`` may do (common name -> grants), from the
    topic registry: robots ``robots`` (``robot<i>``), ``ground``, ``relay``, ``vehicles``,
    ``recorder``, ``router`` and the other routers ``routers`` (``router-<name>``, e.g. a
    router per group: trusted with everything of the swarm, as the router is).  ``direct``:
    robots hear every ``tx`` (real radios; without it only the relay's ``rx`` for them).
    A revoked name gets nothing."""
    s = swarm
    told = (topics.everything(s),)
    table: dict[str, Grants] = {}

    def grant(name: str, role: Role, robot: int | None) -> None:
        g = table.get(name, Grants(routes=told))
        for topic in TOPICS:
            if role in topic.publishers:
                key = _keys(topic, s, role, robot, publishing=True)
                g = g.plus(**dict.fromkeys(_PUBLISHER[topic.kind], (key,)))
            if role in topic.subscribers:
                if role is Role.AGENT and Role.AGENT in topic.publishers and not direct:
                    continue  # relayed: a robot hears its neighbours only through the relay
                mine = robot if Role.AGENT not in topic.publishers else None
                key = _keys(topic, s, role, mine, publishing=False)
                g = g.plus(**dict.fromkeys(_SUBSCRIBER[topic.kind], (key,)))
        if _hears_everything(role):  # one subscription to the whole swarm (the recorder)
            g = replace(g, subscribe=told)
        table[name] = g

    for i in robots:
        grant(f"robot{i}", Role.AGENT, i)
    for role, name in IDENTITY.items():
        grant(name, role, None)
    every = {f.name: told for f in fields(Grants)}
    for name in (ROUTER_SUBJECT, *routers):
        table[name] = Grants(**every)
    return {name: grants for name, grants in table.items() if name not in revoked}


def _hears_everything(role: Role) -> bool:
    """Whether ``role`` subscribes to every published topic of the registry."""
    published = [t for t in TOPICS if t.kind in (Kind.PUT, Kind.PUT_QUERY)]
    return all(role in t.subscribers for t in published)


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
