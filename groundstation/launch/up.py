"""``swarm up SCENARIO -n N``: the whole swarm as real processes, from one command.

It computes the initial CVT deployment exactly as ``netsim.sim.simulator.run`` does (same seed, same
start; positions through ``agent.core.units.vehicle_roundtrip``), then starts, each as its own OS
process in its own process group: the embedded Zenoh router, the vehicle emulator, the relay
(with the lockstep clock) and N agents.  It serves the mission on ``.../mission``,
watches truth and telemetry (:mod:`groundstation.record.monitor`), injects the scenario's fault (or
``--kill-at``) by SIGKILLing agents, decides the end as the simulator does, sends
``.../cmd/stop``, stops everything and prints the same summary as ``swarm sim``.

Exit code: 0 mission success, 1 mission failure (or an infrastructure child that crashed, or a
stalled run), 2 bad input, 130 interrupted.  Ctrl-C / SIGTERM stop every child.  An agent
process that ends on its own (killed, crashed, or left because its vehicle is lost), or whose
vehicle refused to arm, is a lost robot: the paper's failure, the swarm goes on without it
and the summary names it and why (docs/failures.md); one whose agent comes back rejoins.  With
``--strict`` it ends the run.  A router, a relay or a vehicle emulator that dies is started
again, with or without ``--strict`` (the sessions reconnect, the relay resumes at the agents'
step, the emulator resumes its checkpoint on the same ports; docs/failures.md); a recorder
that dies is restarted into the next segment of the recording, the gap marked
(groundstation.launch.recording).
Children also get SIGTERM from the kernel if this process dies (PR_SET_PDEATHSIG), so none is
left behind.

Secure by default (docs/security.md): a throwaway keystore per run (``LOG_DIR/keys``, or
``--keystore DIR``): every process connects with its own certificate over mutual TLS, the
router enforces the access control generated for this swarm (agent.net.access), and every
vehicle requires MAVLink 2 signing with its own key, shared only with its agent.
``--insecure-plain-tcp`` runs the old way: plain TCP, no access control, no signing.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from agent.codec.mission import MissionSpec, TimeMode
from agent.core import limits
from agent.core.controller import Method, Mission
from agent.core.units import to_ned_m, vehicle_roundtrip
from agent.net import topics
from agent.net.events import EVENT_LIMIT, WakeQueue, sample_callback
from agent.net.topics import Ack, Command, encode_ack, encode_command
from agent.net.zenoh_config import TlsFiles, ZenohOptions, ZenohSetupError, check, open_session
from groundstation.analysis.summary import format_summary
from groundstation.args import (
    UsageError,
    add_radio_arguments,
    eta,
    radio_from_args,
    robot_count,
    scenario_path,
    step_count,
)
from groundstation.launch.hosts import Hosts, HostsSpec, Loopback, Netns
from groundstation.launch.recording import Recording, recorder_argv
from groundstation.launch.silence import Change, SilenceWatch
from groundstation.launch.supervisor import Child, Supervisor
from groundstation.operator.mission_server import MissionServer, blocking_put
from groundstation.record.monitor import Monitor
from groundstation.record.run_record import FileRecord
from netsim.lab.netns import LabError, LabUnavailable, check_rights
from netsim.scenario.loader import load_scenario
from netsim.sim.evaluation import central_leader, fault_due, fault_victims
from netsim.sim.simulator import SimConfig, SimResult, initial_deployment, write_metrics_csv
from netsim.vehicle.main import UsageError as VehicleUsageError
from netsim.vehicle.main import parse_freeze

if TYPE_CHECKING:  # the keystore needs `cryptography`: imported when a run makes one
    from groundstation.keys import Keystore

#: metres of the communication radius r (the mission's scale makes normalised r this long)
DEFAULT_RANGE_M = 100.0


# ----------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class UpConfig:
    sim: SimConfig
    spec: MissionSpec
    start_positions: np.ndarray  #: (n, 2) normalised, after the vehicle round trip
    kill_at: int | None
    kill_fraction: float
    use_scenario_fault: bool
    endpoint: str
    log_dir: Path
    out: Path | None
    positions_out: Path | None
    report_out: Path | None
    json_output: bool
    scenario_name: str
    relay_args: tuple[str, ...] = ()
    vehicle_args: tuple[str, ...] = ()
    step_timeout_s: float = 5.0
    stall_s: float = 60.0
    start_timeout_s: float = 180.0
    direct: bool = False
    #: niceness of the agent processes: the simulated world (router, relay, vehicles) must
    #: not be starved by the simulated robots when they all share this machine's cores
    agent_nice: int = 0
    record: Path | None = None  #: ``--record``: an MCAP file (groundstation.record.recorder)
    live: int | None = None  #: ``--live``: the recorder's Foxglove WebSocket port
    wait_start: bool = False  #: ``--wait-start``: the mission goes out at ``swarm gs start``
    insecure: bool = False  #: ``--insecure-plain-tcp``: no TLS, no access control, no signing
    keystore: Path | None = None  #: ``--keystore``: use these identities (default: make some)
    hosts: HostsSpec = field(default_factory=HostsSpec)  #: ``--hosts``: where children run
    strict: bool = False  #: ``--strict``: a robot that dies ends the run (a crash)


def build_config(args: argparse.Namespace) -> UpConfig:
    if args.hosts == "netns":  # before anything else: without the rights, stop at once
        try:
            check_rights()
        except LabUnavailable as exc:
            raise UsageError(str(exc)) from None
    scenario = load_scenario(scenario_path(args.scenario))
    n = args.n or scenario.n
    overrides = (
        {"eta": args.eta} if (args.eta is not None and args.method is Method.PROPOSED) else {}
    )
    time_mode = TimeMode.REALTIME if args.realtime else TimeMode.LOCKSTEP
    if time_mode is TimeMode.REALTIME and args.method is not Method.PROPOSED:
        raise UsageError("--realtime runs the proposed method only (baselines need the clock)")
    if args.direct and time_mode is TimeMode.LOCKSTEP:
        raise UsageError("--direct needs --realtime (no relay, no clock)")
    period_s = args.period_s if args.period_s is not None else (
        0.1 if time_mode is TimeMode.REALTIME else 1.0
    )  # fmt: skip
    if not (period_s > 0 and abs(period_s * 1000 - round(period_s * 1000)) < 1e-6):
        raise UsageError(f"--period-s must be a positive whole number of ms, got {period_s}")
    radio, radio_overrides = radio_from_args(
        args, period_s if time_mode is TimeMode.REALTIME else None
    )
    params = scenario.mission_params(n=n, **overrides, **radio_overrides)
    scale_m = args.scale_m if args.scale_m is not None else DEFAULT_RANGE_M / params.r
    if not (scale_m > 0 and math.isfinite(scale_m)):
        raise UsageError(f"--scale-m must be positive, got {scale_m}")
    try:  # before the deployment takes the vehicles' float32 metres
        limits.check_metres(scenario.trajectory, params.r, scale_m, "--scale-m")
    except limits.OutOfBounds as exc:
        raise UsageError(str(exc)) from None
    seed = scenario.seed if args.seed is None else args.seed
    constant_eta = args.eta if args.eta is not None else 0.1
    sim = SimConfig(
        trajectory=scenario.trajectory,
        params=params,
        method=args.method,
        seed=seed,
        constant_eta=constant_eta,
        fault=scenario.fault,
        max_steps=args.max_steps or scenario.max_steps,
        cvt_tolerance=scenario.cvt_tolerance,
        vehicle_scale_m=scale_m,
        radio=radio,
    )
    deployed, _ = initial_deployment(sim)
    start = np.array([vehicle_roundtrip(tuple(q), scale_m) for q in deployed])
    q0 = scenario.trajectory.vertices_at(0.0)
    mission = Mission(scenario.trajectory, params, args.method, leader=central_leader(start, q0))
    swarm = args.swarm or f"up{os.getpid()}"
    spec = MissionSpec(
        mission,
        swarm,
        time_mode,
        period_s,
        scale_m,
        constant_eta if args.method is not Method.PROPOSED else None,
    )
    if args.kill_at is not None and args.kill_at < 0:
        raise UsageError("--kill-at must be >= 0")
    if not 0.0 < args.kill_fraction < 1.0:
        raise UsageError("--kill-fraction must be in (0, 1)")
    if args.record is not None and not args.record.parent.is_dir():
        raise UsageError(f"--record: no such folder {args.record.parent}")
    if args.live is not None and args.record is None:
        raise UsageError("--live serves the recorder's channels: it needs --record FILE")
    insecure = args.insecure_plain_tcp
    hosts = _hosts_spec(args, n, scenario.lab, scenario.source)
    if hosts.kind == "netns" and args.endpoint:
        raise UsageError("--endpoint: the lab (--hosts netns) chooses its own endpoints")
    # port 0: the router binds a port the kernel chooses and reports it (_start_router)
    endpoint = args.endpoint or f"{'tcp' if insecure else 'tls'}/127.0.0.1:0"
    try:
        check(ZenohOptions("client", (endpoint,), insecure_plain_tcp=insecure))
    except ZenohSetupError as exc:
        if insecure or not endpoint.startswith("tls/"):
            raise UsageError(f"--endpoint: {exc}") from None
    if args.keystore is not None and insecure:
        raise UsageError("--keystore is for TLS: not with --insecure-plain-tcp")
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix=f"swarm-{swarm}-"))
    log_dir.mkdir(parents=True, exist_ok=True)
    relay_args: list[str] = [] if args.unpaced else ["--paced"]
    # the relay draws what the simulator draws: same impairment, same seed
    relay_args += ["--seed", str(seed)]
    for flag, value in (
        ("--loss", radio.loss),
        ("--latency-steps", radio.latency_steps),
        ("--jitter-steps", radio.jitter_steps),
        ("--latency-ms", radio.latency_ms),
        ("--jitter-ms", radio.jitter_ms),
    ):
        if value:
            relay_args += [flag, repr(value)]
    vehicle_args: list[str] = []
    for text in args.freeze or ():  # a stuck robot, on purpose (docs/failures.md)
        try:
            index, _ = parse_freeze(text)
        except VehicleUsageError as exc:
            raise UsageError(str(exc)) from None
        if index >= n:
            raise UsageError(f"--freeze {text!r}: no robot {index} in a swarm of {n}")
        vehicle_args += ["--freeze", text]
    if time_mode is TimeMode.REALTIME:
        speed = args.max_speed_mps or 2.0 * params.r * scale_m / period_s
        vehicle_args += [
            "--max-speed-mps",
            repr(speed),
            "--max-accel-mps2",
            repr(args.max_accel_mps2 or 20.0 * speed / period_s),
            "--rate-hz",
            repr(max(20.0, 2.0 / period_s)),
        ]
    return UpConfig(
        sim=sim,
        spec=spec,
        start_positions=start,
        kill_at=args.kill_at,
        kill_fraction=args.kill_fraction,
        use_scenario_fault=not args.no_fault and args.kill_at is None,
        endpoint=endpoint,
        log_dir=log_dir,
        out=args.out,
        positions_out=args.positions_out,
        report_out=args.report,
        json_output=args.json,
        scenario_name=scenario.name,
        relay_args=tuple(relay_args),
        vehicle_args=tuple(vehicle_args),
        step_timeout_s=args.step_timeout_s,
        stall_s=args.stall_s,
        direct=args.direct,
        agent_nice=args.agent_nice,
        record=args.record,
        live=args.live,
        wait_start=args.wait_start,
        insecure=insecure,
        keystore=args.keystore,
        hosts=hosts,
        strict=args.strict,
    )


def _hosts_spec(
    args: argparse.Namespace, n: int, lab: Mapping[str, Any], source: str
) -> HostsSpec:
    """``--hosts`` and the lab's link flags (groundstation.launch.hosts, docs/lab.md), over
    the scenario's [lab] table ``lab`` (netsim.scenario.loader.LAB_KEYS): a flag given wins
    over the file's key, and the file's robot links come before the flags'."""
    from groundstation.launch.topology import groups_of
    from netsim.lab.netem import Impairment, parse_robot_links
    from netsim.lab.partition import parse_partition

    links = ("link_loss", "link_delay_ms", "link_jitter_ms", "link_rate")
    flagged = [key for key in links if getattr(args, key) is not None]
    value = {key: getattr(args, key) if key in flagged else lab.get(key) for key in links}
    try:
        impairment = Impairment(
            value["link_loss"] or 0.0, value["link_delay_ms"] or 0.0,
            value["link_jitter_ms"] or 0.0, value["link_rate"],
        )  # fmt: skip
        robot_links = parse_robot_links(
            [*lab.get("robot_link", ()), *(args.robot_link or ())], impairment, n
        )
        partitions = tuple(parse_partition(text, n) for text in args.partition or ())
        if args.topology == "routers":
            groups_of(n, args.groups)
    except ValueError as exc:
        raise UsageError(f"{exc}{f' (the flags, or [lab] in {source})' if lab else ''}") from None
    if args.hosts != "netns" and (flagged or partitions or args.robot_link):
        raise UsageError(
            "--link-*, --robot-link and --partition act on the lab's links: add --hosts netns"
        )
    if args.hosts != "netns" and args.topology != "client":
        raise UsageError("--topology places robots on hosts of their own: add --hosts netns")
    return HostsSpec(args.hosts, impairment, partitions, args.topology, args.groups, robot_links)


# ----------------------------------------------------------------------------------------
# the run


class _Interrupted(Exception):
    pass


class _ChildFailed(Exception):
    """A child of the world did not come up (it exited, or never reported what it bound)."""


def _on_signal(signum: int, frame: FrameType | None) -> None:
    raise _Interrupted


@dataclass
class Outcome:
    result: SimResult | None
    failure: str = ""
    crashed: list[str] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)
    lost: dict[int, str] = field(default_factory=dict)  #: robot -> why it was lost
    rejoined: dict[int, int] = field(default_factory=dict)  #: robot -> step it came back at
    out: set[int] = field(default_factory=set)  #: lost and not back: the removed robots


@dataclass(frozen=True)
class Security:
    """The identities of one run: each process's Zenoh flags, the vehicles' signing keys."""

    endpoint: str  #: the router's
    store: Keystore | None  #: None: --insecure-plain-tcp
    acl: Path | None = None

    def access_control(self) -> list[str]:
        """``--access-control FILE`` for a process that enforces it (a router, a peer)."""
        return [] if self.acl is None else ["--access-control", str(self.acl)]

    def zargs(self, name: str) -> list[str]:
        """The Zenoh flags of the client process that is ``name``: the router, its identity."""
        return ["--connect", self.endpoint, *self.identity(name)]

    def identity(self, name: str) -> list[str]:
        """The identity flags of the process that is ``name``."""
        if self.store is None:
            return ["--insecure-plain-tcp"]
        return ["--tls-ca", str(self.store.ca_certificate),
                "--tls-certificate", str(self.store.certificate(name)),
                "--tls-key", str(self.store.key(name))]  # fmt: skip

    def tls(self, name: str) -> TlsFiles | None:
        if self.store is None:
            return None
        store = self.store
        return TlsFiles(store.ca_certificate, store.certificate(name), store.key(name))

    def signing(self, vehicle: int | str) -> list[str]:
        """``--signing-key`` of a vehicle (``{i}``: the emulator, one key per vehicle)."""
        if self.store is None:
            return []
        return ["--signing-key", str(self.store.signing_key(vehicle))]


def make_security(config: UpConfig, hosts: Hosts) -> Security:
    """Insecure: nothing.  Else the keystore (made in LOG_DIR/keys unless --keystore; every
    listener's certificate names the addresses ``hosts`` has it listen on), a signing key per
    vehicle, and this swarm's access control (LOG_DIR/access_control.json)."""
    endpoint = hosts.endpoint
    if config.insecure:
        return Security(endpoint, None)
    from agent.net.access import access_control, roles
    from groundstation.keys import (
        ROUTER,
        Keystore,
        create_keystore,
        create_signing_keys,
        issue,
        robots_of,
    )

    n = config.spec.n
    listeners = hosts.listeners
    if config.keystore is None:
        store = create_keystore(config.log_dir / "keys", n, ips=listeners.get(ROUTER, ()))
        for name, ips in listeners.items():  # the lab's group routers, or robots as peers
            if name != ROUTER:
                issue(store, name, ips=ips)
    else:
        store = Keystore(config.keystore)
        missing = sorted(set(range(n)) - set(robots_of(store)))
        if missing:
            raise UsageError(f"--keystore {store.root}: no identity for robots {missing}")
        absent = sorted(set(listeners) - set(store.names()))
        if absent:
            raise UsageError(f"--keystore {store.root}: no identity {absent[0]} (swarm keys "
                             f"issue {store.root} {absent[0]} --ip ...)")  # fmt: skip
    create_signing_keys(store, range(n))
    others = [name for name in listeners if name.startswith(f"{ROUTER}-")]  # group routers
    table = roles(config.spec.swarm, range(n), config.direct, store.revoked(), others)
    acl = config.log_dir / "access_control.json"
    acl.write_text(json.dumps(access_control(table), indent=1))
    return Security(endpoint, store, acl)


def _operator_hint(sec: Security, operator: str, log: Any) -> None:
    """How an operator connects (swarm gs ...), once the router's endpoint is known
    (``operator``: what the command starts with to reach it, ``ip netns exec ...`` in the lab)."""
    if sec.store is None:
        return
    store = sec.store
    log(
        f"up: TLS + access control, keystore {store.root} (operator: {operator}swarm gs ... "
        f"--connect {sec.endpoint} --tls-ca {store.ca_certificate} "
        f"--tls-certificate {store.certificate('ground')} --tls-key {store.key('ground')})"
    )


def run(config: UpConfig, log: Any) -> Outcome:
    """The whole run: the ground side, the simulated world, the robots, the supervision loop
    until the end, the stop; every child and Zenoh entity is gone when it returns or raises."""
    spec = config.spec
    sup = Supervisor(config.log_dir, log)
    hosts: Hosts = Loopback(config.endpoint)
    session = None
    keep: list[Any] = []
    # full (agent.net.events.EVENT_LIMIT): samples dropped, counted as the report's
    # events_dropped; liveliness changes kept
    q = WakeQueue(EVENT_LIMIT, kept=frozenset({"alive"}))
    inside = contextlib.ExitStack()
    try:
        if config.hosts.kind == "netns":
            started = lambda c, path: sup.wait_ready(c, path, 30.0) is not None  # noqa: E731
            hosts = Netns(config.hosts, spec.n, sup.start, log, started,
                          config.endpoint.split("/", 1)[0])  # fmt: skip
        inside.enter_context(hosts.inside())  # where this process's Zenoh session runs
        sup.place = hosts.wrap
        sec = make_security(config, hosts)
        bound = _start_router(config, hosts, sup, sec)
        if config.hosts.kind == "loopback":  # the port the router chose
            hosts = Loopback(bound[0])
        ep = hosts.endpoint
        sec = replace(sec, endpoint=ep)
        _operator_hint(sec, hosts.operator, log)
        ground = ZenohOptions(
            "client", (ep,), tls=sec.tls("ground"), insecure_plain_tcp=config.insecure
        )
        session = open_session(ground, lambda text: log(f"up: {text}"), give_up_s=30.0)
        s = spec.swarm
        recorder = _start_recorder(config, sup, session, s, sec.zargs("recorder"), log)
        server = _serve_mission(config, session, q, keep, log)
        ports = _start_world(config, sup, sec, hosts.vehicle_args(spec.n))
        agents = _start_agents(config, sup, ports, sec, hosts)
        ack_pub = session.declare_publisher(
            topics.ground_ack(s), congestion_control=zenoh.CongestionControl.BLOCK
        )
        server.announce()  # the mission to every robot (held: at the operator's start)
        log(
            f"up: {spec.n} agents, {spec.time_mode.value}, swarm {s}, router {ep}, "
            f"logs {config.log_dir}"
        )
        watch = _Supervision(
            config, log, sup, session, server, q, agents, ack_pub, hosts, recorder
        )
        while not watch.monitor.done() and watch.step():
            pass
        watch.stop_mission()
        return watch.outcome()
    finally:
        _ignore_signals()  # a second Ctrl-C must not interrupt the cleanup
        for entity in keep:
            with contextlib.suppress(zenoh.ZError):
                entity.close() if isinstance(entity, MissionServer) else entity.undeclare()
        if session is not None:
            session.close()
        sup.stop_all()
        inside.close()
        hosts.close()
        q.close()


def _start_router(config: UpConfig, hosts: Hosts, sup: Supervisor, sec: Security) -> list[str]:
    """The embedded Zenoh router as a child (its identity and this swarm's access control,
    listening where ``hosts`` says, and the lab's routers per group); returns the endpoints
    the ground router listens on, as it reported them once bound (a port 0 filled in with the
    port the kernel gave it: a restart listens there again)."""
    router = [sys.executable, "-m", "groundstation.launch.router"]
    ready = config.log_dir / "router-ready.json"
    ready.unlink(missing_ok=True)
    child = sup.start("router", None, [*router, "--listen", hosts.endpoint,
                                       *sec.identity("router"), *sec.access_control(),
                                       "--ready-file", str(ready)])  # fmt: skip
    doc = sup.wait_ready(child, ready, 60.0)
    if doc is None:
        raise _ChildFailed(f"the router did not start listening (see {child.log_path})")
    bound = [str(e) for e in doc["listen"]]
    child.argv = [bound[0] if a == hosts.endpoint else a for a in child.argv]
    for group, name, flags in hosts.routers():  # the lab's router per group (--topology)
        sup.start("router", group, [*router, *flags, *sec.identity(name), *sec.access_control()])
    return bound


def _serve_mission(
    config: UpConfig, session: zenoh.Session, q: WakeQueue, keep: list[Any], log: Any
) -> MissionServer:
    """The authoritative mission: its queryable, the operator's requests (swarm gs ...), and
    the subscriptions the supervision loop reads (into ``q``; ``keep`` closes them)."""
    s = config.spec.swarm
    server = MissionServer(
        blocking_put(session), s, lambda text: log(f"up: {text}"), config.spec, wake=q,
        held=config.wait_start,
    )  # fmt: skip
    server.serve(session)
    keep += [
        server,
        session.declare_subscriber(topics.truth(s), sample_callback(q, "truth")),
        session.declare_subscriber(topics.telemetry_all(s), sample_callback(q, "telemetry")),
        session.declare_subscriber(topics.relay_stats(s), sample_callback(q, "stats")),
        session.declare_subscriber(topics.status_all(s), sample_callback(q, "status")),
        session.liveliness().declare_subscriber(
            topics.alive_any(s), sample_callback(q, "alive"), history=True
        ),
    ]
    return server


def _start_world(
    config: UpConfig, sup: Supervisor, sec: Security, placed: list[str]
) -> list[int]:
    """The simulated world: the vehicle emulator (at the deployment's positions) and, unless
    ``--direct``, the relay.  ``placed``: where the lab binds each vehicle.  Returns the
    vehicles' UDP ports, by robot index, as the emulator reported them once bound (ephemeral:
    the kernel chooses, so no other process can take one between a probe and the bind)."""
    spec = config.spec
    py = sys.executable
    s = spec.swarm
    positions_m = [list(to_ned_m(tuple(p), spec.scale_m)) for p in config.start_positions]
    positions_file = config.log_dir / "positions.json"
    positions_file.write_text(json.dumps(positions_m))
    ready = config.log_dir / "vehicles-ready.json"
    ready.unlink(missing_ok=True)
    checkpoint = config.log_dir / "vehicles-checkpoint.json"
    checkpoint.unlink(missing_ok=True)
    mode_flag = "--lockstep" if spec.time_mode is TimeMode.LOCKSTEP else "--realtime"
    vehicles = sup.start(
        "vehicles",
        None,
        [py, "-m", "netsim.vehicle.main", "--positions", str(positions_file),
         "--base-port", "0", "--ready-file", str(ready), "--checkpoint", str(checkpoint),
         mode_flag, "--period-s", repr(spec.period_s), "--swarm", s, *config.vehicle_args,
         *placed, *sec.signing("{i}"), *sec.zargs("vehicles")],
    )  # fmt: skip
    doc = sup.wait_ready(vehicles, ready, 60.0)
    if doc is None:
        raise _ChildFailed(f"the vehicles did not bind their ports (see {vehicles.log_path})")
    ports = [int(p) for p in doc["ports"]]
    # a restart binds the same ports (the agents are udpout: to them) and resumes the world
    # where the checkpoint has it (netsim.vehicle.checkpoint; docs/failures.md)
    at = vehicles.argv.index("--base-port")
    vehicles.argv[at : at + 2] = ["--ports", ",".join(map(str, ports)),
                                  "--resume-from", str(checkpoint)]  # fmt: skip
    if not config.direct:
        relay_stats_file(config).unlink(missing_ok=True)
        sup.start(
            "netsim",
            None,
            [py, "-m", "netsim.radio.relay", "--swarm", s, "--step-deadline-s",
             repr(config.step_timeout_s), "--stats-out", str(relay_stats_file(config)),
             *config.relay_args, *sec.zargs("relay")],
        )  # fmt: skip
    return ports


def relay_stats_file(config: UpConfig) -> Path:
    """Where the relay leaves its last counters as it ends (its ``--stats-out``)."""
    return config.log_dir / "relay-stats.json"


def _start_agents(
    config: UpConfig, sup: Supervisor, ports: list[int], sec: Security, hosts: Hosts
) -> dict[int, Child]:
    """The N robots, agent i on vehicle port ``ports[i]``, connected as ``hosts`` says;
    returns them by index."""
    py = sys.executable
    s = config.spec.swarm
    for i in range(config.spec.n):
        sup.start(
            "agent",
            i,
            [py, "-m", "agent.main", "--id", str(i), "--swarm", s,
             "--vehicle", f"udpout:127.0.0.1:{ports[i]}",
             "--step-timeout-s", repr(config.step_timeout_s), "--arm",
             *(["--direct"] if config.direct else []), *sec.signing(i),
             *hosts.robot_flags(i, sec.access_control()), *sec.identity(f"robot{i}")],
            nice=config.agent_nice,
        )  # fmt: skip
    return {c.index: c for c in sup.children if c.role == "agent" and c.index is not None}


class _Supervision:
    """The running swarm as ``swarm up`` watches it: the monitor, the agents' statuses, the
    relay's counters, the fault injected; :meth:`step` is one round of the loop."""

    def __init__(
        self,
        config: UpConfig,
        log: Any,
        sup: Supervisor,
        session: zenoh.Session,
        server: MissionServer,
        q: WakeQueue,
        agents: dict[int, Child],
        ack_pub: zenoh.Publisher,
        hosts: Hosts,
        recording: Recording | None = None,
    ) -> None:
        self.config = config
        self.recording = recording
        self.log = log
        self.sup = sup
        self.session = session
        self.server = server
        self.q = q
        self.agents = agents
        self.ack_pub = ack_pub
        self.hosts = hosts
        self.first_step_at: float | None = None  #: when step 0 came: partitions count from it
        self.monitor = Monitor(
            config.spec,
            config.sim,
            row_deadline_s=2 * config.step_timeout_s + 1.0,
            # on disk until the summary: the memory of swarm up stays flat however long the
            # mission (groundstation.record.run_record)
            record=FileRecord(config.log_dir / "monitor-rows.pickle"),
        )
        server.on_change = self.monitor.set_mission
        self.started = time.monotonic()
        self.last_progress = self.started
        self.statuses: dict[str, Any] = {}
        self.relay_stats: dict[str, Any] = {}
        self.result = Outcome(None)
        self.killed: list[int] = []
        self.removed_at: int | None = None
        self.realtime = config.spec.time_mode is TimeMode.REALTIME
        #: Params.silent_hold: the ground station's pause for a partition, and its id
        params = config.spec.mission.params
        self.silence = (
            SilenceWatch(config.spec.period_s, params.max_age)
            if self.realtime and params.silent_hold
            else None
        )
        self.silence_pause: int | None = None
        self.next_start_s = 0.0
        self.start_at: float | None = None
        self.lost_pub = session.declare_publisher(
            topics.ground_lost(config.spec.swarm), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.newly_lost: list[int] = []  #: for the next ack (paced: the relay stops waiting)
        self.rejoined_pub = session.declare_publisher(
            topics.ground_rejoined(config.spec.swarm),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self.returning: set[int] = set()  #: lost robots whose agent's token came back
        #: rejoined robots whose token went, since when: lost only if it stays gone
        #: (:data:`TOKEN_GRACE_S`), for every token goes with a router that is restarted
        self.token_gone: dict[int, float] = {}
        self.stopping = False  #: cmd/stop sent: agents leave, none of them is lost

    def take_events(self, now: float) -> None:
        """Everything the subscriptions queued: to the mission server, then to the monitor,
        the relay's counters or the agents' statuses."""
        for event in self.q.drain():
            self.server.on_event(event)
            if event.kind == "truth":
                self.monitor.on_truth(event.payload)
            elif event.kind == "telemetry":
                self.monitor.on_telemetry(event.key, event.payload, now)
                self.rejoin_if_back(topics.agent_of(event.key))
            elif event.kind == "alive":
                self.monitor.on_alive(event.key, event.deleted)
                self.on_agent_token(event.key, event.deleted)
            elif event.kind == "stats":
                with contextlib.suppress(ValueError):
                    self.relay_stats = json.loads(event.payload)
            elif event.kind == "status":
                robot = topics.agent_of(event.key)
                with contextlib.suppress(ValueError):
                    self.statuses[str(robot)] = json.loads(event.payload)

    def send_start(self) -> float:
        """Realtime: once every agent is ready (mission and position), cmd/start with a
        common step-0 time, repeated while some agent has not started; returns when to
        look again."""
        n = self.config.spec.n
        now = time.monotonic()
        phases = [self.statuses.get(str(i), {}).get("phase") for i in range(n)]
        if self.start_at is not None and "ready" not in phases:
            # started: step 0's time stands, and an agent restarted since waits for it in
            # phase "ready" (then takes the current period in phase: RealtimePacer.start)
            return now + 1.0
        ready = None not in phases and all(p != "waiting_mission" for p in phases)
        ready = ready and all(p not in ("waiting_vehicle", "arming") for p in phases)
        if not ready and now - self.started < self.config.start_timeout_s / 2:
            return now + 0.1
        if self.start_at is None:
            self.start_at = time.time() + 0.3
            self.log(f"up: all {n} agents ready; step 0 in 0.3 s")
        self.session.put(
            topics.cmd(self.config.spec.swarm, "start"),
            encode_command(Command("start", "all ready", at_unix_s=self.start_at)),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        return now + 1.0

    def step(self) -> bool:
        """One round of the supervision loop; False when the run must end now (a crash, the
        operator's abort, no start, a stall: the reason is in the outcome)."""
        config, outcome, monitor, server = self.config, self.result, self.monitor, self.server
        if self.recording is not None:  # a dead recorder: a gap in the recording, not the end
            self.recording.keep_going()
        for c in self.sup.crashed():
            if c.role in RESTARTED and c.restarts < MAX_RESTARTS:
                again = self.sup.restart(c)
                self.log(f"up: the {c.name} exited with code {c.popen.returncode}; restarted "
                         f"(restart {again.restarts})")  # fmt: skip
        crashed = [
            c for c in self.sup.crashed() if c.role != "agent" or c.index not in outcome.lost
        ]
        if config.strict and crashed:
            crashed = _settled(self.sup, crashed)  # name every robot killed with the first
        if crashed and (config.strict or any(c.role != "agent" for c in crashed)):
            crashed = [c for c in crashed if config.strict or c.role != "agent"]
            outcome.crashed = [f"{c.name} exited with code {c.popen.returncode}"
                               for c in crashed]  # fmt: skip
            outcome.failure = "crashed: " + "; ".join(outcome.crashed)
            return False
        self.take_events(time.monotonic())
        self.lose_gone_tokens(time.monotonic())
        self.pause_while_silent(time.monotonic())
        exited = {c.index for c in crashed if c.role == "agent" and c.index is not None}
        self.lose(_losses(crashed, self.statuses, outcome.lost, config.spec.n), exited)
        server.poll()
        if server.ended():
            outcome.failure = "aborted by the operator"
            return False
        if server.held:  # --wait-start: the start deadline runs from the operator's start
            self.started = self.last_progress = time.monotonic()
        if self.realtime and time.monotonic() >= self.next_start_s:
            self.next_start_s = self.send_start()
        rows = monitor.poll(time.monotonic())
        if rows:
            self.last_progress = time.monotonic()
            self.first_step_at = self.first_step_at or self.last_progress
        if self.first_step_at is not None:
            self.lab_events(time.monotonic() - self.first_step_at)
        for row in rows:
            gone = self.inject_fault(row.step, row.true_sigma, list(row.live))
            if not row.at_cvt:  # paced lockstep: the relay may forward this step now
                self.ack_pub.put(encode_ack(Ack(row.step, (*gone, *self.newly_lost))))
                self.newly_lost.clear()
            for i in gone:  # the lab: the whole host goes (namespace deleted), after the ack:
                self.hosts.remove(i)  # its subprocesses must not hold up the paced relay
        if not monitor.rows_computed:
            if time.monotonic() - self.started > config.start_timeout_s:
                outcome.failure = f"no step within {config.start_timeout_s} s of the start"
                return False
        elif time.monotonic() - self.last_progress > config.stall_s:
            outcome.failure = f"stalled: no step for {config.stall_s} s"
            return False
        self.q.wait(0.2)
        return True

    def pause_while_silent(self, now: float) -> None:
        """``Params.silent_hold``, realtime: the region paused while some live robot is
        silent, resumed when all are heard again (groundstation.launch.silence), unless the
        operator gave an order in between (theirs stands)."""
        watch = self.silence
        if watch is None or self.stopping or not self.monitor.rows_computed:
            return
        gone = set(self.killed) | self.result.out
        heard = {
            i: t.received_s for i, t in self.monitor.telemetry_latest.items() if i not in gone
        }
        change = watch.update(now, heard)
        if change is Change.PAUSE and self.server.state == "running":
            self.silence_pause = self.server.command("pause")["cmd_id"]
            self.log(f"up: robots {list(watch.silent)} silent for {watch.late_s:.2g} s: "
                     "the region paused until every robot is heard again")  # fmt: skip
        elif change is Change.RESUME and self.silence_pause is not None:
            if self.server.last_command == {"cmd": "pause", "id": self.silence_pause}:
                self.server.command("resume")
                self.log("up: every robot heard again: the region resumed")
            self.silence_pause = None

    def lab_events(self, elapsed_s: float) -> None:
        """The lab's partitions due ``elapsed_s`` after step 0: logged and published."""
        for event in self.hosts.poll(elapsed_s):
            self.log(f"up: {event['event']}")
            self.session.put(
                topics.lab_event(self.config.spec.swarm), topics.LAB_EVENT.encode(event)
            )

    def lose(self, lost: dict[int, str], exited: set[int]) -> None:
        """Robots lost (robot -> why): out of the monitor's and the relay's awaited sets,
        named on ``ground/lost`` (so the recording has them) and in the outcome.  Those whose
        agent is still up (``exited`` lists those that are not) are removed by the next ack;
        the relay dropped the others when their liveliness token went, and an ack naming one
        could reach it after the token of the robot restarted (:meth:`rejoin_if_back`)."""
        step = self.monitor.last_row_step
        for i, why in lost.items():
            self.result.lost[i] = why
            self.result.out.add(i)
            if i not in exited:
                self.newly_lost.append(i)
            self.monitor.mark_dead([i])
            self.lost_pub.put(json.dumps({"robot": i, "step": step, "reason": why}).encode())
            self.log(f"up: robot {i} lost: {why}; the swarm goes on without it")

    def on_agent_token(self, key: str, deleted: bool) -> None:
        """A lost robot's agent declared its token again: restarted (a companion computer
        that rebooted).  A robot that rejoined and whose token goes again is lost again."""
        parsed = topics.alive_of(key)
        if parsed is None or parsed[0] != "agent":
            return
        i = parsed[1]
        if not deleted:
            self.token_gone.pop(i, None)
            if i in self.result.out:
                self.returning.add(i)
        else:
            self.returning.discard(i)
            if i in self.result.rejoined and i not in self.result.out:
                self.token_gone.setdefault(i, time.monotonic())

    def lose_gone_tokens(self, now: float) -> None:
        """Rejoined robots (not our children: their process is not ours to watch) whose token
        went :data:`TOKEN_GRACE_S` ago and never came back are lost again."""
        for i, since in list(self.token_gone.items()):
            said = self.statuses.get(str(i), {})
            if self.stopping or i in self.result.out:
                del self.token_gone[i]
            elif said.get("phase") == "lost" or now - since >= TOKEN_GRACE_S:
                del self.token_gone[i]  # it said why it left (agent.runtime.loop), or is silent
                why = said.get("lost") if said.get("phase") == "lost" else None
                self.lose({i: f"{why or 'agent process ended'} after it rejoined (its token "
                              "went)"}, {i})  # fmt: skip

    def rejoin_if_back(self, robot: int | None) -> None:
        """The first telemetry of a restarted lost robot: it takes part again.  The monitor
        expects it from its next step (the first whose truth its vehicle has), the relay has
        taken it back on its token, and ``ground/rejoined`` records it."""
        if robot is None or robot not in self.returning:
            return
        t = self.monitor.telemetry_latest.get(robot)
        if t is None:
            return
        self.returning.discard(robot)
        self.result.out.discard(robot)
        # realtime: a robot's steps are its own process's count (0 for one just restarted);
        # the swarm's step is the monitor's row
        step = self.monitor.next_step if self.realtime else t.step
        self.result.rejoined[robot] = step
        self.monitor.revive(robot, step + 1)
        self.rejoined_pub.put(json.dumps({"robot": robot, "step": step}).encode())
        self.log(f"up: robot {robot} rejoined at step {step}; the swarm takes it back")

    def inject_fault(self, step: int, true_sigma: float, live: list[int]) -> list[int]:
        """The fault, once, when due at this row: SIGKILL the victims; returns them (or [])."""
        if self.removed_at is not None or not _fault_due(self.config, step, true_sigma):
            return []
        self.killed = _victims(self.config, live, self.config.spec.mission.leader)
        self.removed_at = step
        for i in self.killed:
            self.sup.kill(self.agents[i])
        self.monitor.mark_dead(self.killed)
        self.log(f"up: step {step}: SIGKILLed agents {self.killed}")
        return self.killed

    def stop_mission(self) -> None:
        """cmd/stop to every robot; their last counters come in while the agents and the relay
        stop; the recorder finishes its file."""
        self.lab_events(math.inf)  # the run is over: every cut healed, all hear the stop
        self.stopping = True
        self.session.put(
            topics.cmd(self.config.spec.swarm, "stop"),
            encode_command(Command("stop", "mission ended", mission=self.server.tag)),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        # the agents and the relay stop on the command; their last counters come in meanwhile
        sup = self.sup
        lost = self.result.lost
        stopping = [
            c
            for c in sup.children
            if c.role in ("agent", "netsim") and not c.killed and c.index not in lost
        ]
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(c.popen.poll() is None for c in stopping):
            self.q.wait(0.05)
            self.take_events(time.monotonic())
        time.sleep(0.05)
        self.take_events(time.monotonic())
        # a robot that left during the mission (said why: stuck, released...) and whose process
        # was still ending when the mission did: lost all the same (seen with a fast lockstep
        # run that ended while the stuck robot's agent closed its session)
        left = [
            c for c in sup.crashed()
            if c.role == "agent" and c.index is not None
            and self.statuses.get(str(c.index), {}).get("phase") == "lost"
        ]  # fmt: skip
        self.lose(
            _losses(left, self.statuses, lost, self.config.spec.n),
            {c.index for c in left if c.index is not None},
        )
        if self.recording is not None:
            self.recording.keep_going()  # one that died at the end: its gap is reported
            self.recording.finish()

    def last_relay_stats(self) -> dict[str, Any]:
        """The relay's counters as it ended (its file), else the last it published (a relay
        still running, or killed, when the mission ended)."""
        with contextlib.suppress(FileNotFoundError, ValueError):
            stats: dict[str, Any] = json.loads(relay_stats_file(self.config).read_text())
            return stats
        return self.relay_stats

    def outcome(self) -> Outcome:
        """The run's result (as ``swarm sim`` gives it) and its report."""
        outcome = self.result
        removed = [*self.killed, *sorted(outcome.out)]
        outcome.result = self.monitor.finish(removed, self.removed_at, outcome.failure)
        with contextlib.suppress(zenoh.ZError):
            self.lost_pub.undeclare()
            self.rejoined_pub.undeclare()
        outcome.report = {
            "agent_status": self.statuses,
            **self.monitor.report(),
            "events_dropped": self.q.dropped,
            "killed": self.killed,
            "removed_at": self.removed_at,
            "crashed": outcome.crashed,
            "lost": {str(i): why for i, why in sorted(outcome.lost.items())},
            "rejoined": {str(i): k for i, k in sorted(outcome.rejoined.items())},
            "relay": self.last_relay_stats(),
            "log_dir": str(self.config.log_dir),
            "wall_s": time.monotonic() - self.started,
            "exit_codes": {c.name: c.popen.poll() for c in self.sup.children},
            "restarted": {c.name: c.restarts for c in self.sup.children if c.restarts},
            "lab": self.hosts.report(),
            "recording": None if self.recording is None else self.recording.report(),
        }
        return outcome


#: infrastructure started again when it exits: the others reconnect to the router (Zenoh
#: sessions retry it), the relay resumes at the step the agents' repeated broadcasts name, the
#: vehicle emulator resumes its checkpoint on the same ports (docs/failures.md)
RESTARTED = ("router", "netsim", "vehicles")
MAX_RESTARTS = 5
#: how long the token of a rejoined robot may be gone before it is lost again: every token
#: goes with the router, and comes back once it is restarted and the sessions reconnected
TOKEN_GRACE_S = 30.0


def _settled(sup: Supervisor, crashed: list[Child], settle_s: float = 0.5) -> list[Child]:
    """``--strict``: the children dead ``settle_s`` after the first one was seen (robots
    killed together die a few milliseconds apart: name them all)."""
    time.sleep(settle_s)
    return sup.crashed() or crashed


def _losses(
    exited: list[Child], statuses: dict[str, Any], lost: dict[int, str], n: int
) -> dict[int, str]:
    """Robots lost since ``lost`` (robot -> why), the paper's failure whatever its cause: an
    agent process that exited (killed, crashed, or left: its vehicle released or silent,
    ``agent.runtime.loop.EXIT_LOST``), or one whose vehicle refused to arm."""
    new: dict[int, str] = {}
    for c in exited:
        if c.role == "agent" and c.index is not None and c.index not in lost:
            said = statuses.get(str(c.index), {}).get("lost")
            code = c.popen.returncode
            how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
            new[c.index] = f"{said} ({how})" if said else f"agent process ended ({how})"
    for i in range(n):
        status = statuses.get(str(i), {})
        refusal = (status.get("autopilot") or {}).get("refusal")
        if i not in lost and i not in new and status.get("phase") == "refused" and refusal:
            new[i] = f"vehicle refused: {refusal}"
    return new


def _start_recorder(
    config: UpConfig, sup: Supervisor, session: zenoh.Session, s: str, zargs: list[str], log: Any
) -> Recording | None:
    """``--record``: the recorder as a child, subscribed before anything else starts."""
    if config.record is None:
        return None
    argv = recorder_argv(s, _run_meta(config), config.live, zargs)  # meta: for swarm gs report
    return Recording.start(config.record, argv, sup, session, s, log)


def _run_meta(config: UpConfig) -> dict[str, str]:
    """The run's settings a recording needs beyond the mission
    (groundstation.record.derive.RunInfo)."""
    sim = config.sim
    meta = {
        "scenario": config.scenario_name,
        "seed": str(sim.seed),
        "max_steps": str(sim.max_steps),
        "cvt_tolerance": repr(sim.cvt_tolerance),
    }
    if config.use_scenario_fault and sim.fault is not None:
        meta["fault_fraction"] = repr(sim.fault.fraction)
        meta["fault_at_progress"] = repr(sim.fault.at_progress)
    return meta


def _ignore_signals() -> None:
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
    except ValueError:  # not the main thread
        pass


def _fault_due(config: UpConfig, step: int, true_sigma: float) -> bool:
    if config.kill_at is not None:
        return step >= config.kill_at
    fault = config.sim.fault
    if not config.use_scenario_fault or fault is None:
        return False
    return fault_due(fault.at_progress, true_sigma)


def _victims(config: UpConfig, live: list[int], leader: int) -> list[int]:
    """The robots to remove, drawn as ``netsim.sim.simulator.run`` draws them."""
    fraction = config.kill_fraction if config.kill_at is not None else config.sim.fault.fraction  # type: ignore[union-attr]
    return fault_victims(live, fraction, config.sim.seed, config.sim.method, leader)


# ----------------------------------------------------------------------------------------
# command line


def add_arguments(up: argparse.ArgumentParser) -> None:
    up.add_argument("scenario", help="scenario file, or a shipped scenario's name")
    up.add_argument("-n", type=robot_count, help="robots (default: the scenario's)")
    mode = up.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="clock-driven steps (default)")
    mode.add_argument("--realtime", action="store_true", help="wall-clock period T")
    up.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    up.add_argument("--method", type=Method, choices=list(Method), default=Method.PROPOSED)
    up.add_argument("--eta", type=eta, help="proposed: prudency; baselines: constant speed")
    up.add_argument("--max-steps", type=step_count)
    up.add_argument("--period-s", type=float, help="T [s] (lockstep 1.0, realtime 0.1)")
    up.add_argument(
        "--scale-m", type=float, help=f"metres per unit (default r = {DEFAULT_RANGE_M:g} m)"
    )
    up.add_argument("--kill-at", type=int, metavar="STEP", help="SIGKILL agents at this step")
    up.add_argument("--kill-fraction", type=float, default=0.1)
    up.add_argument(
        "--freeze",
        action="append",
        metavar="ROBOT@S",
        help="fault: ROBOT's vehicle stops moving at S s of its clock (lockstep: step S/T) but "
        "stays armed; its agent finds it stuck and leaves (repeatable; docs/failures.md)",
    )
    up.add_argument("--no-fault", action="store_true", help="ignore the scenario's [fault]")
    add_radio_arguments(up, realtime=True)
    up.add_argument("--direct", action="store_true", help="realtime: agents hear tx directly")
    up.add_argument(
        "--unpaced",
        action="store_true",
        help="lockstep: do not make the relay wait for this ground station (faster; kills "
        "then land a few steps late)",
    )
    up.add_argument(
        "--agent-nice",
        type=int,
        default=0,
        help="niceness of agent processes (e.g. 5: router, relay and vehicles go first)",
    )
    up.add_argument("--max-speed-mps", type=float)
    up.add_argument("--max-accel-mps2", type=float)
    up.add_argument("--step-timeout-s", type=float, default=5.0)
    up.add_argument("--stall-s", type=float, default=60.0)
    up.add_argument("--swarm", help="swarm id (default up<pid>)")
    up.add_argument(
        "--endpoint",
        help="router endpoint (default tls/127.0.0.1:0: a port the router chooses, in the log "
        "and in LOG_DIR/router-ready.json)",
    )
    up.add_argument(
        "--insecure-plain-tcp",
        action="store_true",
        help="INSECURE: plain TCP, no certificates, no access control, no MAVLink signing "
        "(anyone on the machine can command the swarm)",
    )
    up.add_argument(
        "--keystore",
        type=Path,
        metavar="DIR",
        help="identities from `swarm keys init` (default: a throwaway one in the log folder)",
    )
    up.add_argument("--log-dir", type=Path, help="children's logs (default a temp folder)")
    up.add_argument("--out", type=Path, help="folder for the per-step CSV")
    up.add_argument("--positions-out", type=Path, help="per-step true positions (.npy)")
    up.add_argument("--report", type=Path, help="counters and run details (JSON)")
    up.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    up.add_argument("--record", type=Path, metavar="FILE", help="record every topic (MCAP)")
    up.add_argument(
        "--live", type=int, metavar="PORT", help="with --record: Foxglove WebSocket live view"
    )
    lab = up.add_argument_group("network lab (docs/lab.md)")
    lab.add_argument(
        "--hosts",
        choices=("loopback", "netns"),
        default="loopback",
        help="netns: every robot on a network host of its own, the ground station on another "
        "(needs root)",
    )
    # the --link-* and --robot-link flags may also be in the scenario's [lab] table (a flag wins)
    lab.add_argument("--link-loss", type=float, help="per robot link, each way (default 0)")
    lab.add_argument("--link-delay-ms", type=float, help="one way, per robot link (default 0)")
    lab.add_argument("--link-jitter-ms", type=float, help="delay +- this, uniform (default 0)")
    lab.add_argument("--link-rate", help="rate limit per robot link and way, e.g. 1mbit")
    lab.add_argument(
        "--robot-link",
        action="append",
        metavar="ROBOTS:KEY=VALUE,...",
        help="these robots' own links, e.g. 0-2:loss=0.2,delay_ms=30 (keys loss, delay_ms, "
        "jitter_ms, rate; the rest from --link-*; repeatable)",
    )
    lab.add_argument(
        "--topology",
        choices=("client", "peer", "routers"),
        default="client",
        help="robots as clients of the ground router (default), as peers (a full mesh), or as "
        "clients of a router per group (--groups) (docs/lab.md)",
    )
    lab.add_argument("--groups", type=int, default=2, help="--topology routers: how many")
    lab.add_argument(
        "--partition",
        action="append",
        metavar="ROBOTS@START+DURATION",
        help="cut robots off for a while, seconds from step 0, e.g. 0-6@20+5 (repeatable)",
    )
    up.add_argument(
        "--wait-start",
        action="store_true",
        help="hold the mission until `swarm gs start` (edit it with swarm gs meanwhile)",
    )
    up.add_argument(
        "--strict",
        action="store_true",
        help="a robot that dies ends the run at once, naming every dead robot (default: it is "
        "lost, the swarm goes on; docs/failures.md)",
    )


def cmd_up(args: argparse.Namespace) -> int:

    config = build_config(args)

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        outcome = run(config, log)
    except _Interrupted:
        log("up: interrupted; every child stopped")
        return 130
    except LabError as exc:  # the machine refused a namespace, link or rule: nothing is left
        log(f"up: network lab: {exc}")
        return 2 if isinstance(exc, LabUnavailable) else 1
    except _ChildFailed as exc:
        log(f"up: {exc}")
        return 1
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    result = outcome.result
    assert result is not None
    summary = result.summary()
    if config.out is not None:
        config.out.mkdir(parents=True, exist_ok=True)
        csv_path = config.out / f"{config.scenario_name}-up-n{config.spec.n}.csv"
        summary["csv"] = str(write_metrics_csv(result.metrics, csv_path))
    if config.positions_out is not None:
        np.save(config.positions_out, np.array(result.positions))
    if config.report_out is not None:
        config.report_out.write_text(json.dumps(outcome.report, indent=1, default=str))
    if outcome.crashed:
        for line in outcome.crashed:
            log(f"up: {line}")
    if outcome.lost:
        summary["lost"] = {str(i): why for i, why in sorted(outcome.lost.items())}
    if outcome.rejoined:
        summary["rejoined"] = {str(i): k for i, k in sorted(outcome.rejoined.items())}
    print(json.dumps(summary) if config.json_output else format_summary(summary))
    return 0 if result.success else 1
