"""``swarm gs COMMAND ...``: the ground station's commands, each in its own module.

``record`` and ``recover`` live in :mod:`groundstation.record.recorder`, the operator's commands
(mission, waypoint, start, pause, resume, abort, status, serve) in
:mod:`groundstation.operator.commands`;
further commands are added to :data:`COMMANDS`.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

#: command -> module whose ``main(argv)`` takes ``[command, *args]``
COMMANDS = {
    "record": "groundstation.record.recorder",
    "recover": "groundstation.record.recorder",
    "report": "groundstation.record.report",
    **dict.fromkeys(
        ("mission", "waypoint", "start", "pause", "resume", "abort", "status", "serve"),
        "groundstation.operator.commands",
    ),
}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: swarm gs {" + ",".join(COMMANDS) + "} ...", file=sys.stderr)
        return 0 if args else 2
    if args[0] not in COMMANDS:
        print(
            f"swarm gs: unknown command {args[0]!r} (one of {', '.join(COMMANDS)})", file=sys.stderr
        )
        return 2
    return int(importlib.import_module(COMMANDS[args[0]]).main(args))


if __name__ == "__main__":
    sys.exit(main())
