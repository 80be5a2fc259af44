"""The thin edge to the kernel: ``ip`` and ``tc`` commands, and sockets opened inside a namespace.

Every command runs with a timeout and raises :class:`LabError` with the command and the tool's
own one-line complaint; nothing here prints.  :func:`check_rights` says in one line why the lab
cannot run on this machine (not root, no ``ip``, no network namespaces).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import subprocess
from collections.abc import Iterator, Sequence

CLONE_NEWNET = 0x40000000
NETNS_DIR = "/run/netns"  #: where ``ip netns add`` mounts a named namespace


class LabError(OSError):
    """A lab command failed: one line naming the command and why (an OSError: the machine
    said no)."""


class LabUnavailable(LabError):
    """This machine cannot run the lab (rights, tools, kernel): one line, exit code 2."""


def run(argv: Sequence[str], timeout_s: float = 20.0, check: bool = True) -> str:
    """Run one ``ip``/``tc``/``iptables`` command; its stdout.  Raises :class:`LabError`."""
    try:
        proc = subprocess.run(
            list(argv), capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise LabError(f"{' '.join(argv)}: {exc}") from None
    if check and proc.returncode != 0:
        why = proc.stderr.strip() or proc.stdout.strip() or f"exit {proc.returncode}"
        raise LabError(f"{' '.join(argv)}: {why.splitlines()[0]}")
    return proc.stdout


def ip(*args: str, check: bool = True) -> str:
    return run(["ip", *args], check=check)


def tc(ns: str, *args: str) -> str:
    return run(["tc", "-n", ns, *args])


def in_ns(ns: str, argv: Sequence[str]) -> list[str]:
    """``argv`` run inside namespace ``ns`` (``ip netns exec`` execs it: same pid, no shell)."""
    return ["ip", "netns", "exec", ns, *argv]


def namespaces() -> list[str]:
    """Names of the named network namespaces (``ip netns list``)."""
    out = ip("netns", "list", check=False)
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def pids_in(ns: str) -> list[int]:
    """Processes whose network namespace is ``ns``."""
    out = ip("netns", "pids", ns, check=False)
    return [int(t) for t in out.split() if t.isdigit()]


def check_rights() -> None:
    """Raise :class:`LabUnavailable` (one line) unless this process can build namespaces."""
    if os.geteuid() != 0:
        raise LabUnavailable("the network lab needs root (ip netns, veth, tc): run as root")
    for tool in ("ip", "tc"):
        if shutil.which(tool) is None:
            raise LabUnavailable(f"the network lab needs the {tool!r} command (iproute2)")
    if not os.path.exists("/proc/self/ns/net"):
        raise LabUnavailable("this kernel has no network namespaces (/proc/self/ns/net)")


_libc = ctypes.CDLL(None, use_errno=True)


def _setns(fd: int) -> None:
    if _libc.setns(fd, CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise LabError(f"setns: {os.strerror(err)}")


@contextlib.contextmanager
def entered(ns: str) -> Iterator[None]:
    """This thread inside namespace ``ns`` for the block (sockets made there stay there).

    Only the calling thread moves; create no thread inside the block."""
    own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    try:
        try:
            target = os.open(os.path.join(NETNS_DIR, ns), os.O_RDONLY)
        except OSError as exc:
            raise LabError(f"no network namespace {ns!r}: {exc.strerror}") from None
        try:
            _setns(target)
        finally:
            os.close(target)
        try:
            yield
        finally:
            _setns(own)
    finally:
        os.close(own)
