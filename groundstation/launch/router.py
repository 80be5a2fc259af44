"""``swarm router``: an embedded Zenoh router (a Python session in router mode).

Every other process of the swarm connects to it as a client.  No ``zenohd`` to install.
A swarm that spans machines runs one router per machine and connects the routers to each
other (``swarm router --listen tcp/0.0.0.0:7448 --connect tcp/OTHER_HOST:7448``); agents on a
machine connect to their local router.

A ``--listen`` endpoint on port 0 (``tcp/127.0.0.1:0``) takes a port the kernel chooses when
the router binds it; the router then says which (``router: ready, listening on ...``, and
``--ready-file FILE``: ``{"listen": [...]}`` with the port filled in), so nobody has to guess a
free port and hope it is still free when the router starts.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from agent.net.zenoh_config import ZenohSetupError, add_zenoh_args, options_from_args
from agent.runtime.process import report_to_supervisor, supervised

_PORT_ZERO = re.compile(r"^(tcp|tls)/(.+):0$")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise ValueError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="swarm router", description=__doc__.splitlines()[0])
    add_zenoh_args(parser, mode="router")
    parser.add_argument(
        "--ready-file",
        type=Path,
        metavar="FILE",
        help='once listening, write {"listen": [the endpoints, ports filled in]} here',
    )
    return parser


def listening_tcp_ports() -> set[int]:
    """The TCP ports this process listens on (its sockets' inodes in /proc/net/tcp{,6})."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:  # closed meanwhile
            continue
        if link.startswith("socket:["):
            inodes.add(link[len("socket:[") : -1])
    ports = set()
    for table in ("/proc/self/net/tcp", "/proc/self/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:  # no IPv6 here
            continue
        for row in rows:
            fields = row.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def bound_endpoints(listen: Sequence[str], ports: set[int]) -> list[str]:
    """``listen`` with the port of its one port-0 endpoint filled in: the listening port that
    no other endpoint names."""
    named = {int(e.rsplit(":", 1)[1]) for e in listen if e.rsplit(":", 1)[-1].isdigit()}
    chosen = sorted(ports - named)
    out = []
    for e in listen:
        m = _PORT_ZERO.match(e)
        if m is not None:
            if len(chosen) != 1:
                raise RuntimeError(f"cannot tell the port the router bound for {e}: {chosen}")
            e = f"{m[1]}/{m[2]}:{chosen[0]}"
        out.append(e)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    supervised()  # first: die with swarm up, at its niceness
    try:
        args = build_parser().parse_args(argv)
    except ValueError as exc:
        print(f"swarm router: {exc}", file=sys.stderr)
        return 2
    try:
        options = options_from_args(args)
    except ZenohSetupError as exc:
        print(f"swarm router: {exc}", file=sys.stderr)
        return 2
    if options.mode != "router":
        print("swarm router: --zenoh-mode must be router", file=sys.stderr)
        return 2
    if sum(_PORT_ZERO.match(e) is not None for e in options.listen) > 1:
        print("swarm router: at most one --listen endpoint may take port 0", file=sys.stderr)
        return 2
    import zenoh

    from agent.net.zenoh_config import zenoh_config

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    zenoh.try_init_log_from_env()  # RUST_LOG=zenoh=debug shows, e.g., what the ACL denies
    try:
        session = zenoh.open(zenoh_config(options))
    except zenoh.ZError as exc:
        print(f"swarm router: cannot listen on {', '.join(options.listen)}: {exc}",
              file=sys.stderr)  # fmt: skip
        return 1
    try:
        try:
            listen = bound_endpoints(options.listen, listening_tcp_ports())
        except RuntimeError as exc:
            print(f"swarm router: {exc}", file=sys.stderr)
            return 1
        if args.ready_file is not None:
            report_to_supervisor(args.ready_file, {"listen": listen})
        print(f"router: ready, listening on {', '.join(listen)}", file=sys.stderr, flush=True)
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
    print("router: stopped", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
