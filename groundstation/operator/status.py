"""``swarm gs status``: a live table of a running swarm, refreshed in place.

It listens (telemetry, status, acks, the relay's link counters, liveliness) and asks the
mission server for the mission, its revision and the last operator command, then prints one
table per refresh: per robot alive, phase, step, current waypoint, v, o, n_i, e_i, revision
and last command held, link counters (messages delivered to / lost for it); for the swarm the
robots alive, n_min and e_max (over the robots' reports, / r), the cell coverage of the region
at the mean progress, and who has not acknowledged the last command or revision.
``--json`` prints the same as one JSON object per refresh; ``--once`` prints one and exits.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from typing import Any, TypedDict

import numpy as np

from agent.codec.control import ControlError, decode_json_object
from agent.codec.mission import MissionError, mission_from_dict
from agent.codec.telemetry import Telemetry
from agent.core.cell import polygon_halfplanes
from agent.core.plan import current_waypoint
from agent.core.region import as_points, polygon_area
from agent.net import topics
from agent.net.events import Event
from groundstation.args import UsageError
from groundstation.operator.link import Link, NoServer
from netsim.sim.metrics import cell_coverage


class RobotRow(TypedDict):
    """One robot's line of the table (None: not heard from yet)."""

    robot: int
    alive: bool
    phase: Any  #: as the robot's status said it (a string), None before any status
    step: int | None
    waypoint: int | None
    v: float | None
    o: float | None
    n_i: Any  #: from the telemetry as sent (a float, or None)
    e_i: float | None
    revision: int  #: the highest waypoint-list revision it acknowledged
    cmd_id: int | None  #: the last operator command it acknowledged
    delivered: int
    lost: int


#: ``--once``: how long at most to wait for the status of every live agent (1 Hz each)
ONCE_WAIT_S = 10.0


class Watch:
    """What ``status`` has heard so far."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.telemetry: dict[int, Telemetry] = {}
        self.status: dict[int, dict[str, Any]] = {}
        self.links: list[list[int]] = []
        self.malformed = 0
        s = link.swarm
        link.subscribe(topics.telemetry_all(s), "telemetry")
        link.subscribe(topics.status_all(s), "status")
        link.subscribe(topics.relay_stats(s), "stats")

    def take(self) -> None:
        self.link.take(self._on_event)

    def _on_event(self, event: Event) -> None:
        try:
            if event.kind == "telemetry":
                t = topics.TELEMETRY.decode(event.key, event.payload)
                self.telemetry[t.robot] = t
            elif event.kind == "status":
                robot = topics.agent_of(event.key)
                if robot is not None:
                    self.status[robot] = decode_json_object(event.payload, "status")
            elif event.kind == "stats":
                links = decode_json_object(event.payload, "relay stats").get("links", [])
                if isinstance(links, list):
                    self.links = links
        except ControlError:
            self.malformed += 1

    def everyone_spoke(self) -> bool:
        """Whether a status came from every agent alive (what ``--once`` waits for)."""
        return self.link.alive <= set(self.status)

    def table(self, server: dict[str, Any]) -> dict[str, Any]:
        """One refresh, as a JSON-ready object."""
        spec = mission_from_dict(server["mission"])
        traj = spec.mission.trajectory
        r = spec.mission.params.r
        revision = spec.revision
        cmd_id = server.get("last_command", {}).get("id")
        alive = self.link.alive
        delivered: dict[int, int] = {}
        lost: dict[int, int] = {}
        for row in self.links:
            if isinstance(row, list) and len(row) == 5:
                _j, i, d, loss, cut = row
                delivered[i] = delivered.get(i, 0) + d
                lost[i] = lost.get(i, 0) + loss + cut
        robots: list[RobotRow] = []
        for i in sorted(set(range(spec.n)) | set(self.telemetry) | set(self.status)):
            t = self.telemetry.get(i)
            st = self.status.get(i, {})
            acked_rev = max(self._acked_revision(i), st.get("revision") or 0)
            acked_cmd = max(self._acked_cmd(i), st.get("cmd_id") or 0)
            robots.append(
                {
                    "robot": i,
                    "alive": i in alive,
                    "phase": st.get("phase"),
                    "step": None if t is None else t.step,
                    "waypoint": None if t is None else current_waypoint(traj, t.progress),
                    "v": None if t is None else t.v,
                    "o": None if t is None else t.o,
                    "n_i": None if t is None else t.raw.get("n_i"),
                    "e_i": None if t is None else t.e_i,
                    "revision": acked_rev,
                    "cmd_id": acked_cmd or None,
                    "delivered": delivered.get(i, 0),
                    "lost": lost.get(i, 0),
                }
            )
        live = [self.telemetry[i] for i in sorted(alive) if i in self.telemetry]
        summary: dict[str, Any] = {
            "swarm": self.link.swarm,
            "robots": spec.n,
            "alive": len(alive),
            "state": server["state"],
            "held": server["held"],
            "revision": revision,
            "waypoints": len(traj.waypoints),
            "current_waypoint": server["current_waypoint"],
            "last_command": server.get("last_command") or None,
            "v": None,
            "o": None,
            "n_min": None,
            "e_max": None,
            "coverage": None,
        }
        if live:
            sigma = float(np.mean([t.progress for t in live]))
            region = traj.vertices_at(sigma)
            n_is = [t.raw.get("n_i") for t in live]
            finite = [x for x in n_is if isinstance(x, int | float)]
            summary |= {
                "v": float(np.mean([t.v for t in live])),
                "o": float(np.mean([t.o for t in live])),
                "n_min": min(finite) / r if finite else None,
                "e_max": max(t.e_i for t in live) / r,
                "coverage": cell_coverage(
                    [t.cell for t in live],
                    polygon_halfplanes(as_points(region)),
                    polygon_area(region),
                ),
            }
        summary["not_acknowledged"] = sorted(
            rb["robot"]
            for rb in robots
            if rb["alive"]
            and not server["held"]
            and (rb["revision"] < revision or (cmd_id is not None and (rb["cmd_id"] or 0) < cmd_id))
        )
        summary["per_robot"] = robots
        return summary

    def _acked_revision(self, i: int) -> int:
        return max((a.revision for a in self.link.acks if a.robot == i and a.ok), default=0)

    def _acked_cmd(self, i: int) -> int:
        ids = [a.cmd_id for a in self.link.acks if a.robot == i and a.cmd_id is not None]
        return max(ids, default=0)


def _fmt(value: Any, spec: str = ".3f") -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    return format(value, spec) if isinstance(value, float) else str(value)


def format_table(t: dict[str, Any]) -> str:
    cmd = t["last_command"]
    last = "-" if not cmd else f"{cmd['cmd']} (id {cmd['id']})"
    lines = [
        f"swarm {t['swarm']}: {t['alive']}/{t['robots']} alive, {t['state']}"
        f"{' (held until start)' if t['held'] else ''}, revision "
        f"{t['revision']} ({t['waypoints']} waypoints), heading to waypoint "
        f"{t['current_waypoint']}, last command "
        f"{last}",
        f"v {_fmt(t['v'])}  o {_fmt(t['o'])}  n_min {_fmt(t['n_min'])}  e_max {_fmt(t['e_max'])}"
        f"  coverage {_fmt(t['coverage'])}  not acknowledged: "
        f"{', '.join(map(str, t['not_acknowledged'])) or 'none'}",
        f"{'robot':>5} {'alive':>5} {'phase':>15} {'step':>5} {'wp':>3} {'v':>7} {'o':>7} "
        f"{'n_i':>7} {'e_i':>7} {'rev':>4} {'cmd':>4} {'rx ok':>7} {'rx lost':>7}",
    ]
    for rb in t["per_robot"]:
        lines.append(
            f"{rb['robot']:>5} {_fmt(rb['alive']):>5} {_fmt(rb['phase']):>15} "
            f"{_fmt(rb['step']):>5} {_fmt(rb['waypoint']):>3} {_fmt(rb['v']):>7} "
            f"{_fmt(rb['o']):>7} {_fmt(rb['n_i']):>7} {_fmt(rb['e_i']):>7} "
            f"{rb['revision']:>4} {_fmt(rb['cmd_id']):>4} {rb['delivered']:>7} {rb['lost']:>7}"
        )
    return "\n".join(lines)


def run_status(args: argparse.Namespace) -> int:
    if not args.interval > 0:
        raise UsageError("--interval must be > 0")
    link = Link(args)
    try:
        watch = Watch(link)
        tty = sys.stdout.isatty() and not args.json
        while True:
            # one status period (1 s) at least; --once also until every live agent has spoken
            # (on a loaded machine a status can come later: the robot would seem not to have
            # acknowledged), for at most ONCE_WAIT_S.  The queue's wait ends with each event
            start = time.monotonic()
            least = start + max(args.interval, 1.1 if args.once else 0.0)
            most = start + ONCE_WAIT_S if args.once else least
            while (now := time.monotonic()) < most and (now < least or not watch.everyone_spoke()):
                link.queue.wait((least if now < least else most) - now)
                watch.take()
            answer = link.request({"op": "get"})
            try:
                table = watch.table(answer)
            except (MissionError, KeyError) as exc:
                raise NoServer(f"the mission server's answer is not valid: {exc}") from exc
            if args.json:
                print(json.dumps(table), flush=True)
            else:
                text = format_table(table)
                print(("\x1b[H\x1b[J" + text) if tty else text + "\n", flush=True)
            if args.once:
                return 0
    except KeyboardInterrupt:
        return 130
    finally:
        with contextlib.suppress(Exception):
            link.close()
