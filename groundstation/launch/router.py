"""``swarm router``: an embedded Zenoh router (a Python session in router mode).

Every other process of the swarm connects to it as a client.  No ``zenohd`` to install.
A swarm that spans machines runs one router per machine and connects the routers to each
other (``swarm router --listen tcp/0.0.0.0:7448 --connect tcp/OTHER_HOST:7448``); agents on a
machine connect to their local router.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from agent.net.zenoh_config import ZenohSetupError, add_zenoh_args, options_from_args
from agent.runtime.process import supervised


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise ValueError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="swarm router", description=__doc__.splitlines()[0])
    add_zenoh_args(parser, mode="router")
    return parser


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
    print(f"router: ready, listening on {', '.join(options.listen)}", file=sys.stderr, flush=True)
    try:
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
    print("router: stopped", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
