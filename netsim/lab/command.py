"""``swarm lab``: the network lab's own commands.

``swarm lab clean`` removes what crashed runs left: every namespace named ``swl...-*`` whose
run's process is gone, the processes inside, and the helpers its record names.  ``swarm lab
list`` shows the labs that exist.  Both need root; without it, one line and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from netsim.lab.hosts import PREFIX_STEM, clean, leftovers
from netsim.lab.netns import LabUnavailable, check_rights, namespaces


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]  # one line, exit 2
        raise ValueError(message)


def main(argv: Sequence[str] | None = None) -> int:
    parser = _Parser(prog="swarm lab", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True, parser_class=_Parser)
    sub.add_parser("clean", help="remove the namespaces and processes crashed runs left")
    sub.add_parser("list", help="the labs on this machine (namespaces named swl...)")
    try:
        args = parser.parse_args(argv)
    except ValueError as exc:
        print(f"swarm lab: {exc}", file=sys.stderr)
        return 2
    try:
        check_rights()
    except LabUnavailable as exc:
        print(f"swarm lab: {exc}", file=sys.stderr)
        return 2

    def say(text: str) -> None:
        print(text, file=sys.stderr)

    if args.what == "clean":
        count = clean(say)
        say(f"lab clean: {count} leftover lab(s) removed")
        return 0
    stale = leftovers()
    for ns in namespaces():
        if ns.startswith(PREFIX_STEM):
            prefix = ns.split("-", 1)[0]
            print(f"{ns}\t{'leftover' if prefix in stale else 'running'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
