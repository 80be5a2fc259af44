"""``swarm vehicles``: kinematic vehicles that speak MAVLink 2 over UDP, and publish the truth.

The process around :class:`netsim.vehicle.emulator.VehicleEmulator`: its flags, its Zenoh
outputs (truth, stats, liveliness), its signals.  With ``--signing-key FILE`` every vehicle signs
what it sends and rejects unsigned and wrongly signed frames.  The counters are logged on exit
and published as JSON on ``.../vehicles/stats`` every second.  Liveliness tokens
``.../alive/vehicle/<i>`` say which vehicles are up.  SIGINT/SIGTERM stop it cleanly.
``--checkpoint FILE`` keeps the simulated world in FILE; ``--resume-from FILE`` starts from it
(:mod:`netsim.vehicle.checkpoint`: how ``swarm up`` restarts a dead emulator).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType

from agent.mavlink.codec import finite
from agent.mavlink.signing import SigningError, load_key
from agent.net import topics
from agent.net.zenoh_config import add_zenoh_args, open_session, options_from_args
from agent.runtime.process import report_to_supervisor, supervised
from netsim.vehicle.autopilot import add_autopilot_arguments, autopilot_options_from_args
from netsim.vehicle.checkpoint import CheckpointError, load_checkpoint
from netsim.vehicle.config import TimeMode, VehiclesConfig
from netsim.vehicle.emulator import Log, Publish, VehicleEmulator

__all__ = ["UsageError", "add_arguments", "config_from_args", "main", "parse_freeze", "run"]

_log = logging.getLogger(__name__)


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit code 2."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``swarm vehicles`` (also Zenoh's, from :func:`add_zenoh_args`)."""
    g = parser.add_argument_group("vehicles")
    g.add_argument(
        "--positions",
        metavar="FILE|JSON",
        help="initial [north_m, east_m] of every vehicle of the swarm, as a JSON list indexed "
        "by vehicle index (a file, or the JSON itself)",
    )
    g.add_argument("--count", type=int, help="vehicles in this process (default: the rest)")
    g.add_argument("--first-index", type=int, default=0, help="index of the first vehicle here")
    g.add_argument("--host", default="127.0.0.1", help="address the vehicles listen on")
    g.add_argument(
        "--base-port",
        type=int,
        default=14600,
        help="vehicle i listens on BASE+i (default 14600; 0: ephemeral ports, logged)",
    )
    g.add_argument("--ports", help="explicit comma-separated ports, one per vehicle here")
    mode = g.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        dest="time_mode",
        action="store_const",
        const=TimeMode.LOCKSTEP,
        help="setpoint for step k -> at target at k+1",
    )
    mode.add_argument("--realtime", dest="time_mode", action="store_const",
                      const=TimeMode.REALTIME, help="integrate on the wall clock")  # fmt: skip
    parser.set_defaults(time_mode=TimeMode.LOCKSTEP)
    g.add_argument("--period-s", type=float, default=1.0, help="lockstep step T [s] (1.0)")
    g.add_argument(
        "--rate-hz", type=float, default=20.0, help="LOCAL_POSITION_NED and truth rate (20)"
    )
    g.add_argument("--max-speed-mps", type=float, default=10.0, help="realtime speed limit")
    g.add_argument("--max-accel-mps2", type=float, default=5.0, help="realtime accel limit")
    g.add_argument("--down-m", type=float, default=0.0, help="initial down coordinate [m]")
    g.add_argument("--swarm", default="default", help="swarm id <s> in the Zenoh keys")
    g.add_argument("--stats-period-s", type=float, default=1.0)
    g.add_argument("--no-zenoh", action="store_true", help="MAVLink only: no truth, no stats")
    g.add_argument(
        "--signing-key",
        metavar="FILE",
        help="require MAVLink 2 signing with the key in FILE (64 hex digits or 32 raw bytes, "
        "mode 0600); a {i} in FILE is each vehicle's index: a key per vehicle. Unsigned and "
        "wrongly signed frames are rejected and counted",
    )
    g.add_argument(
        "--netns",
        metavar="NS,NS,...",
        help="network lab: bind vehicle i's socket inside namespace NS_i (one per vehicle here)",
    )
    g.add_argument(
        "--ready-file",
        type=Path,
        metavar="FILE",
        help='once the sockets are bound, write {"ports": [...]} here (with --base-port 0: '
        "the ports the kernel chose)",
    )
    g.add_argument(
        "--freeze",
        action="append",
        metavar="I@S",
        help="fault: vehicle I stops moving at S seconds of its clock (lockstep k*T, realtime "
        "since this process started) but stays armed, in offboard and reporting (repeatable)",
    )
    g.add_argument(
        "--checkpoint",
        type=Path,
        metavar="FILE",
        help="write the simulated world (positions, setpoints, autopilot states, clocks) here "
        "as it changes, so that a restarted process resumes it (netsim.vehicle.checkpoint)",
    )
    g.add_argument(
        "--resume-from",
        type=Path,
        metavar="FILE",
        help="start from this checkpoint: every vehicle where it was, armed or not, in its "
        "mode, with its setpoint; the clocks go on (the same flags as the process that wrote it)",
    )
    add_autopilot_arguments(parser)
    add_zenoh_args(parser)


def _load_positions(text: str) -> list[tuple[float, float]]:
    source = text.strip()
    if not source.startswith("["):
        try:
            source = Path(text).read_text()
        except OSError as exc:
            raise UsageError(f"--positions {text}: {exc.strerror or exc}") from None
    try:
        raw = json.loads(source)
    except json.JSONDecodeError as exc:
        raise UsageError(f"--positions: not JSON: {exc}") from None
    if not isinstance(raw, list):
        raise UsageError("--positions: expected a JSON list of [north_m, east_m]")
    out = []
    for i, p in enumerate(raw):
        ok = isinstance(p, list) and len(p) == 2
        ok = ok and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
        if not ok or not finite(*p):
            raise UsageError(f"--positions: entry {i} is not [north_m, east_m]: {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


def config_from_args(args: argparse.Namespace) -> VehiclesConfig:
    """The :class:`VehiclesConfig` of parsed flags.  Raises UsageError on bad input."""
    first = args.first_index
    if first < 0:
        raise UsageError(f"--first-index must be >= 0, got {first}")
    if args.positions is not None:
        everyone = _load_positions(args.positions)
        count = args.count if args.count is not None else len(everyone) - first
        if count < 1 or first + count > len(everyone):
            raise UsageError(
                f"--positions has {len(everyone)} vehicles; cannot run {count} from index {first}"
            )
        initial = tuple(everyone[first : first + count])
    elif args.count is not None and args.count >= 1:
        initial = ((0.0, 0.0),) * args.count
    else:
        raise UsageError("give --positions, or --count >= 1 (all vehicles at the origin)")
    ports = None
    if args.ports:
        try:
            ports = tuple(int(p) for p in args.ports.split(",") if p.strip())
        except ValueError:
            raise UsageError(f"--ports: not a list of integers: {args.ports!r}") from None
    signing_keys = None
    if args.signing_key is not None:
        template: str = args.signing_key
        files = (
            [template.replace("{i}", str(first + k)) for k in range(len(initial))]
            if "{i}" in template
            else [template]
        )
        try:
            signing_keys = tuple(load_key(f) for f in files)
        except SigningError as exc:
            raise UsageError(str(exc)) from None
    freeze = tuple(parse_freeze(text) for text in args.freeze or ())
    period_ms = args.period_s * 1000.0
    if (
        not (math.isfinite(period_ms) and period_ms >= 1)
        or abs(period_ms - round(period_ms)) > 1e-6
    ):
        raise UsageError(f"--period-s must be a whole number of milliseconds, got {args.period_s}")
    try:
        return VehiclesConfig(
            initial_m=initial,
            first_index=first,
            host=args.host,
            base_port=args.base_port,
            ports=ports,
            time_mode=args.time_mode,
            period_ms=round(period_ms),
            rate_hz=args.rate_hz,
            max_speed_mps=args.max_speed_mps,
            max_accel_mps2=args.max_accel_mps2,
            down_m=args.down_m,
            swarm=args.swarm,
            stats_period_s=args.stats_period_s,
            zenoh=None if args.no_zenoh else options_from_args(args),
            signing_keys=signing_keys,
            autopilot=autopilot_options_from_args(args),
            netns=tuple(args.netns.split(",")) if args.netns else None,
            freeze=freeze,
            checkpoint=args.checkpoint,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def parse_freeze(text: str) -> tuple[int, int]:
    """``--freeze I@S`` as (vehicle index, ms)."""
    index, _, at = text.partition("@")
    try:
        i, at_s = int(index), float(at)
    except ValueError:
        raise UsageError(f"--freeze {text!r}: expected VEHICLE@SECONDS, e.g. 3@20") from None
    if i < 0 or not (at_s >= 0 and math.isfinite(at_s)):
        raise UsageError(f"--freeze {text!r}: a vehicle index >= 0 and seconds >= 0")
    return i, round(at_s * 1000.0)


class _Shutdown(Exception):
    """SIGINT/SIGTERM arrived before the loop was running."""


def _zenoh_put(put: Callable[[bytes], object], what: str, say: Log) -> Publish:
    """A publish callable that logs (once) instead of raising when Zenoh refuses a put."""
    import zenoh

    failed = False

    def publish(payload: bytes) -> None:
        nonlocal failed
        try:
            put(payload)
        except zenoh.ZError as exc:
            if not failed:
                say(f"zenoh: cannot publish {what}: {exc}")
                failed = True

    return publish


def run(
    config: VehiclesConfig,
    log: Log | None = None,
    ready_file: Path | None = None,
    resume_from: Path | None = None,
) -> int:
    """Run the vehicles until SIGINT/SIGTERM (must be called from the main thread).

    Returns the exit code: 0 after a clean stop, 2 when a socket cannot be bound (a port is
    taken) or the checkpoint ``resume_from`` cannot be used.  Logs one ``ready`` line, with
    the ports, once the sockets are bound and Zenoh is connected, and the counters on exit.
    ``ready_file``: the bound ports are written there as soon as the sockets are bound
    (agent.runtime.process.report_to_supervisor)."""
    say = log or _log.info
    try:
        resume = None if resume_from is None else load_checkpoint(resume_from)
        emulator = VehicleEmulator(config, log=say, resume=resume)
    except CheckpointError as exc:
        say(f"error: {exc}")
        return 2
    except OSError as exc:  # a taken port, an address this host does not have
        say(f"error: {exc.strerror or exc}")
        return 2
    if resume_from is not None:
        say(f"resumed from {resume_from}: {emulator.resumed_at()}")
    phase = "starting"  # -> "running" -> "done"

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if phase == "running":
            emulator.stop()
        elif phase == "starting":
            raise _Shutdown

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    tokens = []
    try:
        if ready_file is not None:
            report_to_supervisor(ready_file, {"ports": emulator.ports})
        if config.zenoh is not None:
            import zenoh  # here, so that --no-zenoh never needs a router

            session = open_session(config.zenoh, say)
            truth_pub = session.declare_publisher(
                topics.truth(config.swarm),
                congestion_control=zenoh.CongestionControl.BLOCK
                if config.time_mode is TimeMode.LOCKSTEP  # the relay gates on every sample
                else zenoh.CongestionControl.DROP,  # realtime: the next sample supersedes it
            )
            stats_pub = session.declare_publisher(
                topics.vehicle_stats(config.swarm),
                congestion_control=zenoh.CongestionControl.DROP,
            )
            emulator.set_outputs(
                publish_truth=_zenoh_put(truth_pub.put, "truth", say),
                publish_stats=_zenoh_put(stats_pub.put, "stats", say),
            )
            tokens = [
                session.liveliness().declare_token(topics.alive(config.swarm, "vehicle", v.index))
                for v in emulator.vehicles
            ]
        mode = (
            f"lockstep T={config.period_ms} ms"
            if config.time_mode is TimeMode.LOCKSTEP
            else f"realtime v_max={config.max_speed_mps} m/s a_max={config.max_accel_mps2} m/s^2"
        )
        phase = "running"
        say(
            f"ready: {config.count} vehicle(s) {config.first_index}.."
            f"{config.first_index + config.count - 1}, {mode}, {config.rate_hz:g} Hz, "
            f"udp {config.host} ports={json.dumps(emulator.ports)}"
            + (", signing required" if config.signing_keys is not None else "")
        )
        emulator.run()
    except _Shutdown:
        pass
    finally:
        phase = "done"
        for s, handler in previous.items():
            signal.signal(s, handler)
        counts = {**emulator.totals().as_dict(), "autopilot": emulator.autopilot_totals().as_dict()}
        say(f"stopped: {json.dumps(counts, separators=(',', ':'))}")
        for token in tokens:
            token.undeclare()
        if session is not None:
            session.close()
        emulator.close()
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]  # one line, exit 2
        raise UsageError(message)


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm vehicles``: parse flags, run, return the exit code (2 on bad input)."""
    supervised()  # first: die with swarm up, at its niceness
    parser = _Parser(prog="swarm vehicles", description=__doc__.splitlines()[0])
    add_arguments(parser)
    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr, format="%(asctime)s vehicles: %(message)s"
    )
    try:
        args = parser.parse_args(argv)
        config = config_from_args(args)
    except UsageError as exc:
        sys.stderr.write(f"swarm vehicles: {exc}\n")
        return 2
    return run(config, ready_file=args.ready_file, resume_from=args.resume_from)


if __name__ == "__main__":
    sys.exit(main())
