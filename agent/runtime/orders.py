"""What the operator has ordered one robot while its mission runs: pause, abort, the waypoint
plan and whether to flood it; and the acknowledgement each order gets.

The runtime (:mod:`agent.runtime.loop`) feeds it commands and plan revisions and asks it two
things per step: whether the region is held (``paused``: the ``hold`` input of
:func:`agent.core.controller.step`) and which plan, if any, to flood on the robot's broadcast.
Pure: no clock, no I/O.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from agent.codec.control import ControlError
from agent.core.plan import Plan, merge
from agent.net import topics
from agent.net.topics import AgentAck, Command, decode_command


@dataclass
class Orders:
    robot: int
    plan: Plan
    #: steps a robot keeps flooding a plan it learnt from the ground station's teleoperated
    #: message or from a neighbour: enough hops to cross the swarm
    flood_steps: int
    paused: bool = False
    aborted: bool = False
    #: the last step whose broadcast carries the plan; None: nothing to flood (a plan every
    #: robot got from the mission itself, whose step -1 announcement must not carry it either)
    flood_until: int | None = None
    refused: int = -1  #: the newest revision refused (acknowledged once, not per hearing)
    last_cmd_id: int | None = None  #: the newest operator command taken (status reports it)
    #: the newest command id taken per group of commands that undo each other (pause and
    #: resume are one), so an older one replayed later cannot undo a newer one
    newest: dict[str, int] = field(default_factory=dict)

    def stale(self, command: Command) -> bool:
        """Whether ``command`` is older than one taken since that it would undo (a replay, or
        a late duplicate): dropped, counted, not acknowledged.  The same id again is not
        stale (the mission server's standing commands repeat it to late joiners)."""
        group = _GROUP.get(command.name)
        if command.id is None or group is None:
            return False
        return command.id < self.newest.get(group, -1)

    def on_command(self, command: Command) -> AgentAck | None:
        """Take an operator command in; its acknowledgement (None for ``stop``)."""
        name = command.name
        ok, reason = True, ""
        if command.id is not None:
            self.last_cmd_id = max(command.id, self.last_cmd_id or 0)
            group = _GROUP.get(name)
            if group is not None:
                self.newest[group] = max(command.id, self.newest.get(group, -1))
        if self.aborted and name in ("start", "pause", "resume"):
            ok, reason = False, "the mission was aborted"
        elif name == "pause":
            self.paused = True
        elif name == "resume":
            self.paused = False
        elif name == "abort":
            self.aborted = True
        elif name != "start":
            return None
        return AgentAck(self.robot, self.plan.revision, command.id, name, ok, reason)

    def on_plan(self, plan: Plan, sigma: float, direct: bool) -> tuple[bool, AgentAck | None]:
        """A revision heard from the ground station (``direct``) or flooded by a neighbour,
        for a robot at progress ``sigma``: whether it was adopted (:func:`agent.core.plan.merge`),
        and the acknowledgement, if one is due."""
        result = merge(self.plan, plan, sigma)
        if result.adopted:
            self.plan = result.plan
            return True, AgentAck(self.robot, self.plan.revision)
        if plan.revision > self.plan.revision and plan.revision != self.refused:
            self.refused = plan.revision
            return False, AgentAck(self.robot, self.plan.revision, ok=False, reason=result.reason)
        if direct:  # the ground station sent it again: say where this robot stands
            ok = plan.revision == self.plan.revision
            reason = "" if ok else result.reason
            return False, AgentAck(self.robot, self.plan.revision, ok=ok, reason=reason)
        return False, None

    def flood_from(self, step: int) -> None:
        """Pass the current plan on for the next :attr:`flood_steps` broadcasts."""
        self.flood_until = step + self.flood_steps

    def flooded_plan(self, step: int) -> Plan | None:
        """The plan to put on the broadcast of ``step``, or None."""
        return self.plan if self.flood_until is not None and step <= self.flood_until else None


#: operator commands that undo each other share a group (Orders.stale)
_GROUP = {"pause": "pause", "resume": "pause", "start": "start", "abort": "abort"}


def decode_standing(swarm: str, attachment: bytes | None) -> list[Command]:
    """The commands in force that the mission server attaches to its mission queryable's
    reply (a JSON array of commands), so a robot that joins late takes them in too (raises
    ControlError)."""
    if not attachment:
        return []
    try:
        items = json.loads(attachment)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ControlError(f"standing commands: not JSON: {exc}") from exc
    if not isinstance(items, list) or not all(isinstance(c, dict) for c in items):
        raise ControlError("standing commands: expected a list of commands")
    return [
        decode_command(topics.cmd(swarm, str(c.get("cmd"))), json.dumps(c).encode())
        for c in items
    ]
