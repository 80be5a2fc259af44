"""The operator's commands on a running swarm (``swarm gs mission|waypoint|start|pause|resume|
abort|status|serve``).

Each invocation is short-lived: it asks the swarm's mission server
(:mod:`groundstation.operator.mission_server`, inside ``swarm up`` or ``swarm gs serve``) on
``.../gs/op`` and gets a definite answer or a clear error, then waits (``--timeout``)
until every live agent has acknowledged the command or the new revision on
``.../agent/<i>/ack``.  Exit codes: 0 done and acknowledged by every live agent;
1 no server, or some live agent did not acknowledge (listed); 2 bad input or a refused
request (one line naming what and why).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from agent.codec.mission import (
    SWARM_ID,
    MissionError,
    MissionSpec,
    TimeMode,
    mission_from_dict,
    mission_to_dict,
    waypoints_to_list,
)
from agent.core.controller import Method, Mission
from agent.net import topics
from agent.net.events import WakeQueue, sample_callback
from agent.net.topics import AgentAck
from agent.net.zenoh_config import ZenohSetupError, open_session, options_from_args
from agent.runtime.process import sigterm_as_interrupt
from groundstation.args import (
    UsageError,
    angle_deg,
    coordinate,
    finite,
    robot_count,
    robot_ids,
    scenario_path,
)
from groundstation.operator.link import Acks, Link, NoServer, add_link_args
from groundstation.operator.mission_server import MissionServer, blocking_put

OPS = ("mission", "waypoint", "start", "pause", "resume", "abort", "status", "serve")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog.removeprefix('swarm gs').strip() or 'usage'}: {message}")


def build_parser() -> argparse.ArgumentParser:
    root = _Parser(prog="swarm gs", add_help=False)
    sub = root.add_subparsers(dest="op", required=True, parser_class=_Parser)
    mission = sub.add_parser("mission", help="the mission file")
    msub = mission.add_subparsers(dest="action", required=True, parser_class=_Parser)
    load = msub.add_parser("load", help="load a mission (a scenario file) into the server")
    load.add_argument("file", type=Path, help="scenario file (TOML, scenarios/README.md)")
    load.add_argument(
        "-n", type=robot_count, help="robots (first mission only; default the file's)"
    )
    load.add_argument("--realtime", action="store_true", help="first mission: realtime")
    load.add_argument("--period-s", type=float, help="first mission: T [s]")
    load.add_argument("--scale-m", type=float, help="first mission: metres per unit")
    add_link_args(load)
    wp = sub.add_parser("waypoint", help="the waypoint list")
    wsub = wp.add_subparsers(dest="action", required=True, parser_class=_Parser)
    add = wsub.add_parser("add", help="append a waypoint (normalised units, like scenarios)")
    add.add_argument("x", type=coordinate)
    add.add_argument("y", type=coordinate)
    add.add_argument("theta", type=angle_deg, nargs="?", help="angle [deg] (default the last's)")
    add.add_argument("--scale", type=finite, help="the last waypoint's shape times this")
    who = add.add_mutually_exclusive_group()
    who.add_argument("--to", type=robot_ids, metavar="IDS", help="teleoperated: only these robots")
    who.add_argument("--teleop", type=int, metavar="K", help="teleoperated: K live robots")
    add_link_args(add)
    add_link_args(wsub.add_parser("list", help="the current waypoints and revision"))
    clear = wsub.add_parser("clear-after", help="remove the waypoints after INDEX")
    clear.add_argument("index", type=int)
    clear.add_argument(
        "--to", type=robot_ids, metavar="IDS", help="teleoperated: only these robots"
    )
    add_link_args(clear)
    for name in ("start", "pause", "resume", "abort"):
        add_link_args(sub.add_parser(name, help=f"{name} the mission"))
    status = sub.add_parser("status", help="a live table of the swarm")
    status.add_argument("--json", action="store_true", help="one JSON object per refresh")
    status.add_argument("--once", action="store_true", help="print once and exit")
    status.add_argument("--interval", type=float, default=1.0, help="seconds between refreshes")
    add_link_args(status)
    serve = sub.add_parser("serve", help="a mission server alone (no swarm up)")
    serve.add_argument("file", type=Path, nargs="?", help="first mission (else mission load)")
    serve.add_argument("-n", type=robot_count)
    serve.add_argument("--realtime", action="store_true")
    serve.add_argument("--period-s", type=float)
    serve.add_argument("--scale-m", type=float)
    add_link_args(serve)
    return root


# ----------------------------------------------------------------------------------------
# talking to the server


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _report_acks(link: Link, what: str, acks: Acks) -> int:
    """One line: who acknowledged; exit 1 with the list of those who did not."""
    live, acked, refused = acks.live, acks.acked, acks.refused
    if not live:
        _say(f"{what}: no live agent to acknowledge it")
        return 1
    missing = sorted(live - acked - refused)
    reasons = {a.robot: a.reason for a in link.acks if a.robot in refused and not a.ok}
    line = f"{what}: acknowledged by {len(acked & live)}/{len(live)} live agents"
    if refused:
        first = reasons[min(reasons)] if reasons else ""
        line += f"; refused by {sorted(refused)} ({first})"
    if missing:
        line += f"; not acknowledged by {missing}"
    if acks.gone:
        line += f"; died meanwhile: {sorted(acks.gone)}"
    print(line, flush=True)
    return 0 if not missing and not refused else 1


# ----------------------------------------------------------------------------------------
# the commands


def _mission_dict(args: argparse.Namespace, current: dict[str, Any] | None) -> dict[str, Any]:
    """The mission of a scenario file, validated as scenario files are (UsageError)."""
    # shapely: the sim extra, which the other operator commands do without
    from netsim.scenario.loader import ScenarioError, load_scenario

    try:
        scenario = load_scenario(scenario_path(str(args.file)))
    except (ScenarioError, OSError, UsageError) as exc:
        raise UsageError(str(exc).splitlines()[0]) from None
    if current is not None:  # running: the file gives the waypoints
        return current | {"waypoints": waypoints_to_list(scenario.trajectory)}
    return mission_to_dict(spec_from_scenario(args, scenario))


def spec_from_scenario(args: argparse.Namespace, scenario: Any) -> MissionSpec:
    """A first mission from a scenario file and the flags (proposed method, leader 0)."""
    n = args.n or scenario.n
    if n < 1:
        raise UsageError(f"-n must be >= 1, got {n}")
    params = scenario.mission_params(n=n)
    mode = TimeMode.REALTIME if args.realtime else TimeMode.LOCKSTEP
    period = args.period_s or (0.1 if args.realtime else 1.0)
    scale = args.scale_m or 100.0 / params.r
    try:
        return MissionSpec(Mission(scenario.trajectory, params, Method.PROPOSED, 0), args.swarm,
                           mode, period, scale)  # fmt: skip
    except MissionError as exc:
        raise UsageError(str(exc)) from None


def _revision_done(revision: int) -> Callable[[AgentAck], bool]:
    return lambda a: a.cmd_id is None and (a.revision >= revision or not a.ok)


def run_op(args: argparse.Namespace) -> int:
    if not SWARM_ID.fullmatch(args.swarm):
        raise UsageError(f"--swarm {args.swarm!r}: letters, digits, '_', '.', '-' only")
    if not args.timeout > 0:
        raise UsageError("--timeout must be > 0")
    if args.op == "mission":  # validate the file before talking to anyone
        _mission_dict(args, {"waypoints": []})
    if args.op == "status":
        # netsim.sim.metrics (scipy): the sim extra, which the other operator commands do without
        from groundstation.operator.status import run_status

        return run_status(args)
    if args.op == "serve":
        return serve(args)
    link = Link(args)
    try:
        deadline = time.monotonic() + args.timeout
        if args.op == "waypoint" and args.action == "list":
            answer = link.request({"op": "get"})
            print(format_waypoints(answer))
            return 0
        if args.op in ("start", "pause", "resume", "abort"):
            answer = link.request({"op": "command", "cmd": args.op})
            cid = answer["cmd_id"]
            if cid is None:
                print(f"{args.op}: held; the mission starts {answer['state']}")
                return 0
            acks = link.wait_acks(lambda a: a.cmd_id == cid, deadline)
            return _report_acks(link, f"{args.op} (command {cid})", acks)
        if args.op == "mission":
            answer = link.request({"op": "load", "mission": _mission_dict(args, _current(link))})
        elif args.action == "add":
            answer = link.request(
                {"op": "waypoint_add", "center": [args.x, args.y],
                 "angle_rad": None if args.theta is None else math.radians(args.theta),
                 "scale": args.scale, "to": args.to, "teleop": args.teleop}
            )  # fmt: skip
        else:
            answer = link.request({"op": "clear_after", "index": args.index, "to": args.to})
        rev = answer["revision"]
        waypoints = len(answer["mission"]["waypoints"])
        if answer["held"]:
            print(f"revision {rev} ({waypoints} waypoints): held; every robot gets it at start")
            return 0
        acks = link.wait_acks(_revision_done(rev), deadline)
        to = answer.get("teleop_targets")
        how = f"sent to robots {to}, flooding" if to else "sent to every robot"
        return _report_acks(link, f"revision {rev} ({waypoints} waypoints, {how})", acks)
    finally:
        link.close()


def _current(link: Link) -> dict[str, Any] | None:
    """The server's mission, or None when it has none yet."""
    try:
        return link.request({"op": "get"})["mission"]
    except UsageError:  # "no mission loaded yet"
        return None


def format_waypoints(answer: dict[str, Any]) -> str:
    spec = mission_from_dict(answer["mission"])
    current = answer["current_waypoint"]
    state = answer["state"] + (" (held until start)" if answer["held"] else "")
    lines = [f"revision {spec.revision}, {state}, heading to waypoint {current}"]
    for w, pose in enumerate(spec.mission.trajectory.waypoints):
        mark = "passed" if w < current else ("current" if w == current else "")
        lines.append(
            f"{w:3d}  x {pose.center[0]:9.4f}  y {pose.center[1]:9.4f}  "
            f"theta {math.degrees(pose.angle):8.2f} deg  {mark}".rstrip()
        )
    return "\n".join(lines)


def serve(args: argparse.Namespace) -> int:
    """``swarm gs serve``: the mission server alone, until interrupted."""
    spec = None
    if args.file is not None:
        spec = mission_from_dict(_mission_dict(args, None))
    sigterm_as_interrupt()
    session = open_session(options_from_args(args), _say)
    q = WakeQueue()
    server = MissionServer(blocking_put(session), args.swarm, _say, spec, wake=q)
    server.serve(session)
    keep = [
        session.declare_subscriber(
            topics.telemetry_all(args.swarm), sample_callback(q, "telemetry")
        ),
        session.liveliness().declare_subscriber(
            topics.alive_all(args.swarm, "agent"), sample_callback(q, "alive"), history=True
        ),
    ]
    server.announce()
    _say(
        f"gs serve: swarm {args.swarm}, " + ("no mission yet" if spec is None else f"n = {spec.n}")
    )
    try:
        while True:
            for event in q.drain():
                server.on_event(event)
            server.poll()
            q.wait(1.0)
    except KeyboardInterrupt:
        _say("gs serve: interrupted")
        return 130
    finally:
        for entity in keep:
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        server.close()
        session.close()
        q.close()


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
        return run_op(args)
    except (UsageError, ZenohSetupError) as exc:
        _say(f"swarm gs: {exc}")
        return 2
    except (NoServer, ConnectionError) as exc:
        _say(f"swarm gs: {exc}")
        return 1
