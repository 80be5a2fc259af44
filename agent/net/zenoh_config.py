"""The one place that maps command-line options onto a Zenoh configuration.

Topology (measured, eclipse-zenoh 1.10): one router, every other process a client.  A router
does not relay between peers that are not directly connected, and gossiping peers build an
N-squared mesh, so robots never run as peers here.  Multicast scouting is off by default:
on loopback it only adds noise, and across machines the router endpoints are given.  A swarm
that spans machines connects routers to routers (``--connect`` on a router); nothing of ours
is involved in that.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7448"  #: not Zenoh's 7447, so a stray zenohd cannot interfere


@dataclass(frozen=True, slots=True)
class ZenohOptions:
    mode: str = "client"  #: "client" for every process but the router
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False


def add_zenoh_args(parser: argparse.ArgumentParser, mode: str = "client") -> None:
    """The Zenoh flags every process takes."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--zenoh-mode", choices=("client", "peer", "router"), default=mode)
    group.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"router endpoint(s) to connect to (default {DEFAULT_ENDPOINT} for clients)",
    )
    group.add_argument("--listen", action="append", default=None, metavar="ENDPOINT")
    group.add_argument("--multicast-scouting", action="store_true")


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    mode = args.zenoh_mode
    connect = (
        tuple(args.connect) if args.connect else (() if mode == "router" else (DEFAULT_ENDPOINT,))
    )
    listen = (
        tuple(args.listen) if args.listen else ((DEFAULT_ENDPOINT,) if mode == "router" else ())
    )
    return ZenohOptions(mode, connect, listen, args.multicast_scouting)


def zenoh_config(options: ZenohOptions) -> zenoh.Config:
    """The zenoh.Config for these options."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(options.mode))
    if options.connect:
        config.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
    if options.listen:
        config.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
    config.insert_json5("scouting/multicast/enabled", json.dumps(options.multicast_scouting))
    return config


def open_session(
    options: ZenohOptions,
    log: Callable[[str], None],
    retry_s: Sequence[float] = (0.1, 0.2, 0.5, 1.0, 2.0),
    give_up_s: float | None = None,
) -> zenoh.Session:
    """Open a session, retrying with backoff while no router answers (a client's ``open``
    fails at once then).  Says so in one log line, not one per attempt."""
    start = time.monotonic()
    attempt = 0
    said = False
    while True:
        try:
            session = zenoh.open(zenoh_config(options))
            if said:
                log(f"zenoh: connected to {', '.join(options.connect)}")
            return session
        except zenoh.ZError as exc:
            if give_up_s is not None and time.monotonic() - start > give_up_s:
                raise ConnectionError(
                    f"no zenoh router at {', '.join(options.connect)}: {exc}"
                ) from exc
            if not said:
                log(f"zenoh: no router at {', '.join(options.connect)} yet; retrying with backoff")
                said = True
            time.sleep(retry_s[min(attempt, len(retry_s) - 1)])
            attempt += 1
