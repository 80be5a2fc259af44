"""The authoritative mission of a running swarm, and the operator's requests that change it.

One :class:`MissionServer` per swarm holds the mission and its waypoint revision
(:mod:`agent.core.plan`).  ``swarm up`` runs one inside its own process; ``swarm gs serve`` runs
one alone (a field deployment without ``swarm up``).  It

* serves the mission queryable ``.../mission``: late joiners and restarted agents get
  the current mission and revision from it;
* answers the operator's requests on the queryable ``.../gs/op`` (one JSON object in,
  one JSON object out: ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``), so a
  short-lived CLI invocation (:mod:`groundstation.operator.commands`) gets a definite answer or a
  clear
  error; only the server edits the mission, so two operators cannot fork it;
* sends every change with congestion control BLOCK: a new revision on ``.../mission``
  (autonomous: every robot gets the whole list) or on ``.../agent/<i>/mission`` of a
  few robots only (teleoperated: it floods through the robots' own broadcasts), and the
  commands ``start``/``pause``/``resume``/``abort`` on ``.../cmd/<name>`` with an id.

The agents acknowledge on ``.../agent/<i>/ack``; the CLI, not the server, waits for
those, so the server never blocks.  Zenoh callbacks only enqueue; :meth:`poll` handles the
requests in the owner's loop.  The server publishes through a ``publish(key, payload)`` function
(:func:`blocking_put` on the session) and reads a :class:`agent.runtime.clock.Clock`, so that
tests/groundstation/test_mission_server.py feeds it requests as bytes, with no session.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import zenoh

from agent.codec.control import ControlError, decode_json_object
from agent.codec.mission import (
    MissionError,
    MissionSpec,
    encode_mission,
    mission_from_dict,
    mission_to_dict,
    trajectory_from_list,
    waypoints_to_list,
    with_plan,
)
from agent.codec.plan_seal import PlanSigner, mission_tag
from agent.core.controller import Method
from agent.core.plan import EditError, Plan, append, clear_after, current_waypoint, replace_after
from agent.core.region import Pose
from agent.net import topics
from agent.net.events import Event, WakeQueue
from agent.net.topics import Command, encode_command
from agent.runtime.clock import Clock

Log = Callable[[str], None]
Publish = Callable[[str, bytes], None]  #: put one payload on one key
BLOCK = zenoh.CongestionControl.BLOCK
OPERATOR_COMMANDS = ("start", "pause", "resume", "abort")
ABORT_GRACE_S = 1.0


class RequestError(ValueError):
    """A request the server refuses; the message says why (the CLI prints it, exit 2)."""


def blocking_put(session: zenoh.Session) -> Publish:
    """Puts on ``session`` with congestion control BLOCK: every change reaches every live agent."""

    def put(key: str, payload: bytes) -> None:
        session.put(key, payload, congestion_control=BLOCK)

    return put


@dataclass
class MissionServer:
    publish: Publish
    swarm: str
    log: Log
    spec: MissionSpec | None = None
    wake: WakeQueue | None = None  #: the owner's loop queue, woken when a request comes
    #: ``swarm up --wait-start``: nobody gets the mission until the operator's ``start``
    held: bool = False
    state: str = "running"  #: running, paused, aborted (start is acknowledged, not a state)
    progress: dict[int, float] = field(default_factory=dict)  #: each robot's latest sigma
    alive: set[int] = field(default_factory=set)
    next_cmd_id: int = 1
    last_command: dict[str, Any] = field(default_factory=dict)
    last_targets: list[int] | None = None  #: teleoperated: the robots of the last revision
    on_change: Callable[[MissionSpec], None] | None = None  #: a new revision (swarm up's monitor)
    aborted_at: float | None = None  #: monotonic time of the abort
    malformed: int = 0  #: requests that failed in a way no check names
    clock: Clock = time

    def __post_init__(self) -> None:
        self._requests: queue.SimpleQueue[zenoh.Query] = queue.SimpleQueue()
        #: seals every revision this server publishes (agent.codec.plan_seal): robots adopt a
        #: revision flooded by a neighbour only with this seal, so none past the server's
        self._signer = PlanSigner()
        if self.spec is not None:
            self.spec = self._sealed(self.spec)
        self._bytes = b"" if self.spec is None else encode_mission(self.spec)
        #: the commands in force (start, and pause or abort), attached to the mission's
        #: queryable replies so a robot that joins late or restarts takes them in too
        self._standing: dict[str, dict[str, Any]] = {}
        self._standing_bytes: bytes | None = None
        self._keep: list[zenoh.Queryable[None]] = []

    @property
    def tag(self) -> str:
        """What names this server's mission in a command (every mission it publishes carries
        its key): ``swarm up``'s stop carries it too."""
        return mission_tag(self._signer.public_key)

    def serve(self, session: zenoh.Session) -> None:
        """Declare the mission and operator queryables on ``session``."""
        s = self.swarm
        self._keep += [
            session.declare_queryable(topics.mission(s), self._serve_mission),
            session.declare_queryable(topics.operator(s), self._enqueue),
        ]

    # -- Zenoh callbacks (only read an immutable value, or enqueue)

    def mission_reply(self) -> tuple[bytes, bytes | None] | None:
        """What the mission queryable answers: the mission and the standing commands (a JSON
        array, for :func:`agent.runtime.orders.decode_standing`); None while none or held."""
        payload, standing = self._bytes, self._standing_bytes
        return (payload, standing) if payload and not self.held else None

    def _serve_mission(self, query: zenoh.Query) -> None:
        reply = self.mission_reply()
        if reply is not None:
            query.reply(topics.mission(self.swarm), reply[0], attachment=reply[1])

    def _enqueue(self, query: zenoh.Query) -> None:
        self._requests.put(query)
        if self.wake is not None:
            self.wake.put(Event("op", topics.operator(self.swarm), b""))

    # -- inputs from the owner's loop

    def on_telemetry(self, robot: int, sigma: float) -> None:
        if math.isfinite(sigma):
            self.progress[robot] = sigma

    def on_alive(self, key: str, deleted: bool) -> None:
        parsed = topics.alive_of(key)
        if parsed is not None and parsed[0] == "agent":
            (self.alive.discard if deleted else self.alive.add)(parsed[1])

    def on_event(self, event: Event) -> None:
        """Feed the owner's queue events (telemetry, liveliness) that concern the server."""
        if event.kind == "telemetry":
            robot = topics.agent_of(event.key)
            with contextlib.suppress(ControlError, KeyError, TypeError):
                sigma = decode_json_object(event.payload, "telemetry")["progress"]
                if robot is not None and isinstance(sigma, int | float):
                    self.on_telemetry(robot, float(sigma))
        elif event.kind == "alive":
            self.on_alive(event.key, event.deleted)

    def ended(self) -> bool:
        """Aborted, and the agents have had ``ABORT_GRACE_S`` to get their acks out before
        the owner stops them (an ack put just before a process exits can be lost)."""
        return (
            self.aborted_at is not None and self.clock.monotonic() - self.aborted_at > ABORT_GRACE_S
        )

    def announce(self) -> None:
        """Put the mission (if any, and not held) to every robot that is subscribed now."""
        if self._bytes and not self.held:
            self.publish(topics.mission(self.swarm), self._bytes)

    def current(self) -> int:
        """The waypoint the swarm is heading to: the furthest robot's (it may not change).
        Held: 0, the waypoint the robots are deployed on."""
        assert self.spec is not None
        if self.held:
            return 0
        sigma = max(self.progress.values(), default=0.0)
        return current_waypoint(self.spec.mission.trajectory, sigma)

    def poll(self) -> None:
        """Answer the requests that came in."""
        while True:
            try:
                query = self._requests.get_nowait()
            except queue.Empty:
                return
            with query:
                payload = query.payload
                reply = self.answer(b"" if payload is None else payload.to_bytes())
                query.reply(topics.operator(self.swarm), reply)

    def close(self) -> None:
        for entity in self._keep:
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        self._keep.clear()

    # -- requests

    def answer(self, request_bytes: bytes) -> bytes:
        """The reply to one operator request (JSON object in, JSON object out)."""
        return json.dumps(self._answer(request_bytes)).encode()

    def _answer(self, request_bytes: bytes) -> dict[str, Any]:
        try:
            request = decode_json_object(request_bytes, "request")
            op = request.get("op")
            handler = _HANDLERS.get(op) if isinstance(op, str) else None
            if handler is None:
                raise RequestError(f"unknown request {op!r}")
            if op != "load" and self.spec is None:
                raise RequestError("no mission loaded yet (swarm gs mission load FILE)")
            return {"ok": True, **handler(self, request)}
        except (RequestError, ControlError, EditError, MissionError) as exc:
            return {"ok": False, "error": str(exc)}
        except (TypeError, ValueError, KeyError, AttributeError) as exc:  # a request of a shape
            # no check foresaw: refused and counted, and the swarm's server carries on
            self.malformed += 1
            self.log(f"gs: refused a malformed request: {exc!r}")
            return {"ok": False, "error": f"malformed request: {exc}"}

    def _describe(self) -> dict[str, Any]:
        assert self.spec is not None
        return {
            "revision": self.spec.revision,
            "state": self.state,
            "held": self.held,
            "current_waypoint": self.current(),
            "alive": sorted(self.alive),
            "last_command": self.last_command,
            "teleop_targets": self.last_targets,
            # the operator's view: the mission as a file holds it (a reload is sealed anew)
            "mission": mission_to_dict(replace(self.spec, plan_key=b"", plan_seal=b"")),
        }

    def _get(self, request: dict[str, Any]) -> dict[str, Any]:
        return self._describe()

    def _sealed(self, spec: MissionSpec) -> MissionSpec:
        """``spec`` with this server's key and its seal of the revision."""
        plan = Plan(spec.revision, spec.mission.trajectory)
        seal = self._signer.seal(spec.swarm, plan)
        return replace(spec, plan_key=self._signer.public_key, plan_seal=seal)

    def _publish(self, spec: MissionSpec, targets: list[int] | None) -> None:
        """Make ``spec`` the authoritative mission and send it (to all, or to ``targets``)."""
        spec = self._sealed(spec)
        self.spec = spec
        self._bytes = encode_mission(spec)
        self.last_targets = targets
        where = "every robot" if targets is None else f"robots {targets} (teleoperated)"
        if self.held:
            self.log(f"gs: mission revision {spec.revision}, held until start")
        elif targets is None:
            self.publish(topics.mission(self.swarm), self._bytes)
        else:
            for i in targets:
                self.publish(topics.agent_mission(self.swarm, i), self._bytes)
        if not self.held:
            self.log(f"gs: mission revision {spec.revision} to {where}")
        if self.on_change is not None:
            self.on_change(spec)

    def _editable(self) -> MissionSpec:
        assert self.spec is not None
        if self.spec.mission.method is not Method.PROPOSED:
            raise RequestError("waypoint edits need the proposed method (the baselines' speed "
                               "schedule is fixed at the start)")  # fmt: skip
        if self.state == "aborted":
            raise RequestError("the mission was aborted")
        return self.spec

    def _targets(self, request: dict[str, Any]) -> list[int] | None:
        to, teleop = request.get("to"), request.get("teleop")
        assert self.spec is not None
        if to is not None:
            if (
                not isinstance(to, list)
                or not to
                or not all(
                    isinstance(i, int) and not isinstance(i, bool) and 0 <= i < self.spec.n
                    for i in to
                )
            ):
                raise RequestError(f"--to: robot ids in 0..{self.spec.n - 1}")
            gone = sorted(set(to) - self.alive) if self.alive else []
            if gone:  # a dead robot would not pass it on
                raise RequestError(f"--to: robot(s) {gone} not alive")
            return sorted(set(to))
        if teleop is not None:
            if isinstance(teleop, bool) or not isinstance(teleop, int) or teleop < 1:
                raise RequestError("--teleop: a number of robots >= 1")
            live = sorted(self.alive) or list(range(self.spec.n))
            return live[:teleop]  # the lowest live ids: any robot will do, the rest hear it
        return None

    def _revise(self, plan: Plan, request: dict[str, Any]) -> dict[str, Any]:
        spec = self._editable()
        targets = self._targets(request)
        self._publish(with_plan(spec, plan.revision, plan.trajectory), targets)
        return {"revision": plan.revision, "targets": targets, **self._describe()}

    def _waypoint_add(self, request: dict[str, Any]) -> dict[str, Any]:
        spec = self._editable()
        traj = spec.mission.trajectory
        last = traj.waypoints[-1]
        center, angle, scale = request.get("center"), request.get("angle_rad"), request.get("scale")
        if scale is None:
            scale = 1.0
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0 < scale < 1e6:
            raise RequestError(f"--scale must be a positive number, got {scale!r}")
        try:
            pose_dict = {  # the last waypoint's shape (scaled) and, by default, its angle
                "center": center,
                "angle_rad": last.angle if angle is None else angle,
                "shape": (np.asarray(last.shape) * scale).tolist(),
            }
            # validated with the waypoints before it: the bounds (agent.core.limits) are
            # relative to the whole mission's extent, and the error names its index
            every = trajectory_from_list([*waypoints_to_list(traj), pose_dict])
            pose: Pose = every.waypoints[-1]
        except MissionError as exc:
            raise RequestError(f"waypoint: {exc}") from exc
        plan = append(Plan(spec.revision, traj), pose)
        return self._revise(plan, request)

    def _clear_after(self, request: dict[str, Any]) -> dict[str, Any]:
        spec = self._editable()
        index = request.get("index")
        if isinstance(index, bool) or not isinstance(index, int):
            raise RequestError("clear-after: INDEX must be an integer")
        plan = clear_after(Plan(spec.revision, spec.mission.trajectory), index, self.current())
        return self._revise(plan, request)

    def _load(self, request: dict[str, Any]) -> dict[str, Any]:
        loaded = mission_from_dict(request.get("mission"))
        if loaded.swarm != self.swarm:
            raise RequestError(f"the mission is for swarm {loaded.swarm!r}, this is {self.swarm!r}")
        if self.spec is None:  # the first mission: everything comes from the file
            self._publish(with_plan(loaded, 0, loaded.mission.trajectory), None)
            return self._describe()
        # running: only the waypoints after the current one may change (agent.core.plan)
        spec = self._editable()
        plan = replace_after(
            Plan(spec.revision, spec.mission.trajectory), loaded.mission.trajectory, self.current()
        )
        return self._revise(plan, request)

    def _command(self, request: dict[str, Any]) -> dict[str, Any]:
        return self.command(request.get("cmd"))

    def command(self, name: Any) -> dict[str, Any]:
        """An operator command (start, pause, resume, abort), from a request or from the
        ground station itself (its pause for a partition, groundstation.launch.silence):
        the reply, with the command's id (raises RequestError)."""
        if name not in OPERATOR_COMMANDS:
            raise RequestError(f"unknown command {name!r} (one of {', '.join(OPERATOR_COMMANDS)})")
        if self.state == "aborted":
            raise RequestError("the mission was aborted")
        if name in ("pause", "abort"):
            self.state = "paused" if name == "pause" else "aborted"
            self.aborted_at = self.clock.monotonic() if name == "abort" else None
        elif name == "resume":
            self.state = "running"
        if self.held and name != "start":  # nobody has the mission: it starts that way
            self.log(f"gs: {name} while held: the mission starts {self.state}")
            return {"cmd_id": None, **self._describe()}
        if name == "start" and self.held:  # the mission first, then the commands, in order
            self.held = False
            self.announce()
            if self.state == "paused":  # paused while held: every robot starts paused
                self._send("pause")
        return {"cmd_id": self._send(name), **self._describe()}

    def _send(self, name: str) -> int:
        """Publish an operator command with a new id (BLOCK: it reaches every live agent)."""
        cid = self.next_cmd_id
        self.next_cmd_id += 1
        # realtime: step 0 a moment from now, common to robots that share a clock
        at = self.clock.time() + 0.3 if name == "start" else None
        payload = encode_command(Command(name, "operator", at_unix_s=at, id=cid, mission=self.tag))
        self.publish(topics.cmd(self.swarm, name), payload)
        if name == "resume":
            self._standing.pop("pause", None)
        else:
            self._standing[name] = json.loads(payload)
        self._standing_bytes = json.dumps(list(self._standing.values())).encode()
        self.last_command = {"cmd": name, "id": cid}
        self.log(f"gs: command {name} (id {cid})")
        return cid


_HANDLERS: dict[str, Callable[[MissionServer, dict[str, Any]], dict[str, Any]]] = {
    "get": MissionServer._get,
    "load": MissionServer._load,
    "waypoint_add": MissionServer._waypoint_add,
    "clear_after": MissionServer._clear_after,
    "command": MissionServer._command,
}
