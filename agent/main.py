"""``swarm agent --id I``: one robot's process (see :mod:`agent.runtime.loop`).

``swarm agent --config FILE`` reads the same settings from a TOML file
(:mod:`agent.runtime.config_file`; example: ``deploy/agent.toml``); flags given as well win."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from agent.codec.mission import SWARM_ID
from agent.net.inbox import InboxMode
from agent.net.zenoh_config import ZenohSetupError, add_zenoh_args, open_session, options_from_args
from agent.runtime.config_file import ConfigFileError, apply_config_file
from agent.runtime.loop import AgentConfig, AgentRuntime, SessionPublishers
from agent.runtime.process import sigterm_as_interrupt, stderr_log, supervised

DEFAULT_VEHICLE_BASE_PORT = 14600  #: vehicle i listens on this + i (``swarm vehicles``)


class UsageError(ValueError):
    """Bad flags: one line on stderr, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="swarm agent", description=__doc__.splitlines()[0])
    p.add_argument("--config", metavar="FILE", help="read these settings from a TOML file")
    p.add_argument("--id", type=int, required=True, dest="robot", help="robot id, 0..n-1")
    p.add_argument("--swarm", default="default", help="swarm id <s> of the Zenoh keys")
    p.add_argument(
        "--vehicle",
        metavar="URL",
        help="MAVLink endpoint of its vehicle (default udpout:127.0.0.1:BASE+ID)",
    )
    p.add_argument("--vehicle-base-port", type=int, default=DEFAULT_VEHICLE_BASE_PORT)
    p.add_argument("--sysid", type=int, help="vehicle's MAVLink system id (default ID%%254+1)")
    p.add_argument(
        "--learn-sysid",
        action="store_true",
        help="join the system of the first autopilot heard on the link (--sysid until then)",
    )
    p.add_argument(
        "--direct",
        action="store_true",
        help="hear neighbours' tx directly (real radios) instead of the relay's rx",
    )
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="sign the MAVLink link with the key in FILE (64 hex digits or 32 raw bytes, "
        "mode 0600) and accept only frames signed with it",
    )
    p.add_argument(
        "--signing-state",
        metavar="FILE",
        help="where the signing timestamp is kept across restarts "
        "(default: beside the key, KEY.ID.timestamp)",
    )
    p.add_argument(
        "--arm",
        action="store_true",
        help="arm the vehicle and switch it to offboard (PX4) / GUIDED (ArduPilot) once the "
        "mission is in, after streaming setpoints at its position (agent.mavlink.autopilot)",
    )
    p.add_argument("--step-timeout-s", type=float, default=5.0)
    p.add_argument("--mission-timeout-s", type=float, default=0.0, help="0: wait for ever")
    safety = p.add_argument_group("safety (agent.core.safety)")
    safety.add_argument(
        "--geofence-margin-m",
        type=float,
        help="geofence: the region's bounding box over the mission grown by this [m] "
        "(default: the mission's r)",
    )
    safety.add_argument(
        "--max-step-m",
        type=float,
        help="never send a setpoint farther than this from the position [m] (default: 2 r)",
    )
    safety.add_argument(
        "--zenoh-timeout-s",
        type=float,
        default=5.0,
        help="realtime: hold position after this long without any Zenoh input (5)",
    )
    safety.add_argument(
        "--vehicle-timeout-s",
        type=float,
        default=3.0,
        help="realtime: hold position after this long without HEARTBEAT or position (3)",
    )
    safety.add_argument(
        "--stuck-s",
        type=float,
        default=5.0,
        help="the robot is lost as stuck when its vehicle, sent setpoints farther than 1%% of "
        "r, has not moved that far for this long of its clock (5; 0: never; agent.core.stuck)",
    )
    add_zenoh_args(p)
    return p


def config_from_args(args: argparse.Namespace) -> AgentConfig:
    if args.robot < 0:
        raise UsageError(f"--id must be >= 0, got {args.robot}")
    if not SWARM_ID.fullmatch(args.swarm):
        raise UsageError(f"--swarm {args.swarm!r}: letters, digits, '_', '.', '-' only")
    sysid = args.sysid if args.sysid is not None else (args.robot % 254) + 1
    if not 1 <= sysid <= 255:
        raise UsageError(f"--sysid must be in 1..255, got {sysid}")
    url = args.vehicle
    if url is None:
        url = f"udpout:127.0.0.1:{args.vehicle_base_port + args.robot}"
    if args.signing_state is not None and args.signing_key is None:
        raise UsageError("--signing-state needs --signing-key")
    signing_state = args.signing_state
    if args.signing_key is not None and signing_state is None:
        signing_state = f"{args.signing_key}.{args.robot}.timestamp"
    if not (args.stuck_s >= 0 and math.isfinite(args.stuck_s)):
        raise UsageError(f"--stuck-s must be a number >= 0, got {args.stuck_s}")
    for name in ("step_timeout_s", "mission_timeout_s"):
        if not getattr(args, name) >= 0:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 0")
    for name in ("geofence_margin_m", "max_step_m", "zenoh_timeout_s", "vehicle_timeout_s"):
        value = getattr(args, name)
        positive = value is None or (value > 0 and math.isfinite(value))
        if not positive and not (name == "geofence_margin_m" and value == 0):
            raise UsageError(f"--{name.replace('_', '-')} must be a positive number, got {value}")
    return AgentConfig(
        robot=args.robot,
        swarm=args.swarm,
        vehicle_url=url,
        system_id=sysid,
        learn_system_id=args.learn_sysid,
        inbox=InboxMode.DIRECT if args.direct else InboxMode.RELAYED,
        zenoh=options_from_args(args),
        step_timeout_s=args.step_timeout_s,
        mission_timeout_s=args.mission_timeout_s,
        signing_key=args.signing_key,
        signing_state=signing_state,
        geofence_margin_m=args.geofence_margin_m,
        max_step_m=args.max_step_m,
        zenoh_timeout_s=args.zenoh_timeout_s,
        vehicle_timeout_s=args.vehicle_timeout_s,
        arm=args.arm,
        stuck_s=args.stuck_s,
    )


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The flags, with those of ``--config FILE`` as defaults.  Raises UsageError."""
    parser = build_parser()
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config")
    known, _ = pre.parse_known_args(argv)
    if known.config is not None:
        try:
            apply_config_file(parser, known.config)
        except ConfigFileError as exc:
            raise UsageError(str(exc)) from None
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    supervised()  # first: die with swarm up, at its niceness
    try:
        config = config_from_args(parse_args(argv))
    except (UsageError, ZenohSetupError) as exc:
        print(f"swarm agent: {exc}", file=sys.stderr)
        return 2
    sigterm_as_interrupt()
    log = stderr_log(f"agent {config.robot}")

    from agent.mavlink.link import VehicleLink  # selects MAVLink 2 before pymavlink loads
    from agent.mavlink.signing import Signing, SigningError

    try:
        signing = None
        if config.signing_key is not None:
            signing = Signing.from_files(config.signing_key, config.signing_state, log)
        link = VehicleLink(
            config.vehicle_url,
            config.system_id,
            log=log,
            signing=signing,
            learn_system_id=config.learn_system_id,
        )
        if signing is not None:
            log(f"signing: key {config.signing_key}, timestamps in {config.signing_state}")
    except SigningError as exc:
        print(f"swarm agent: {exc}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"swarm agent: vehicle {config.vehicle_url}: {exc}", file=sys.stderr)
        return 2
    session = None
    try:
        session = open_session(config.zenoh, log)
        return AgentRuntime(config, link, log, SessionPublishers(session)).run(session)
    except KeyboardInterrupt:
        log("interrupted")
        return 130
    finally:
        link.close()
        if session is not None:
            session.close()


if __name__ == "__main__":
    sys.exit(main())
