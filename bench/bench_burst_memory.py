"""Resident memory of a Zenoh consumer and the router through a burst it cannot keep up with.

The soak (docs/failures.md "Soak") saw ``swarm up``, the router and the recorder jump by tens
of MB at once, at the load peaks, and never come back.  This drives the same parts with
synthetic traffic: our router (``groundstation.launch.router``, plain TCP on loopback), a
producer that publishes ``--rate`` samples/s of ``--size`` bytes for ``--seconds``, and a
consumer that takes them as ``swarm up`` and the recorder do (a Zenoh callback puts each on
an ``agent.net.events.WakeQueue``, a loop drains it) but spends ``--work-ms`` on each, so its
queue grows while the burst lasts.  It prints the RSS of the router and the consumer before,
at the peak and after the burst is drained, the consumer's queue peak, and the consumer's RSS
after ``malloc_trim(0)`` (what the allocator kept but no longer uses).

    python bench/bench_burst_memory.py                      # the queue unbounded
    python bench/bench_burst_memory.py --queue-limit 20000  # bounded, drops counted
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_realtime import _rss_mb  # beside this file

PY = sys.executable


def zargs(keys: Path | None, name: str) -> list[str]:
    """Plain TCP, or TLS with ``name``'s certificate from a ``swarm up`` keystore (``--tls-keys``:
    its ``logs/keys``)."""
    if keys is None:
        return ["--insecure-plain-tcp"]
    if name == "router":  # access control on (the router requires it), everything allowed
        acl = keys / "burst-acl.json"
        messages = ["put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
                    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]
        acl.write_text(json.dumps({
            "enabled": True, "default_permission": "deny",
            "rules": [{"id": "all", "permission": "allow", "flows": ["ingress", "egress"],
                       "messages": messages, "key_exprs": ["burst/**"]}],
            "subjects": [{"id": "all", "cert_common_names": ["recorder", "robot0"]}],
            "policies": [{"id": "all", "rules": ["all"], "subjects": ["all"]}],
        }))  # fmt: skip
        return [*zargs(keys, "router-tls"), "--access-control", str(acl)]
    name = "router" if name == "router-tls" else name
    return ["--tls-ca", str(keys / "ca.pem"), "--tls-certificate", str(keys / f"{name}.pem"),
            "--tls-key", str(keys / f"{name}.key")]  # fmt: skip


def consumer(args: argparse.Namespace) -> int:
    from agent.net.events import WakeQueue, sample_callback
    from agent.net.zenoh_config import add_zenoh_args, open_session, options_from_args

    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    argv = [*zargs(args.tls_keys, "recorder"), "--connect", args.connect]
    session = open_session(options_from_args(parser.parse_args(argv)), print)
    q = WakeQueue(args.queue_limit)
    sub = session.declare_subscriber("burst/**", sample_callback(q, "s"))
    token = session.liveliness().declare_token(f"burst/ready/{os.getpid()}")
    peak, taken, quiet_since = 0, 0, time.monotonic()
    while time.monotonic() - quiet_since < args.quiet_s:
        events = q.drain()
        peak = max(peak, len(events))  # what had queued since the last drain
        if events:
            quiet_since = time.monotonic()
        for _ in events:  # the loop's own work per event (decode, judge, write)
            time.sleep(args.work_ms / 1e3)
            taken += 1
        q.wait(0.1)
    before = _rss_mb(os.getpid()) or 0.0
    ctypes.CDLL("libc.so.6").malloc_trim(0)
    after = _rss_mb(os.getpid()) or 0.0
    print(json.dumps({"taken": taken, "dropped": q.dropped, "queue_peak": peak,
                      "rss_mb": before, "rss_after_trim_mb": after}), flush=True)  # fmt: skip
    token.undeclare()
    sub.undeclare()
    session.close()
    return 0


def producer(args: argparse.Namespace) -> int:
    from agent.net.zenoh_config import add_zenoh_args, open_session, options_from_args

    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    argv = [*zargs(args.tls_keys, "robot0"), "--connect", args.connect]
    session = open_session(options_from_args(parser.parse_args(argv)), print)
    while len(list(session.liveliness().get("burst/ready/*", timeout=1.0))) < args.consumers:
        pass
    payload = bytes(args.size)
    import zenoh

    cc = zenoh.CongestionControl.BLOCK if args.block else zenoh.CongestionControl.DROP
    pubs = [session.declare_publisher(f"burst/{k}", congestion_control=cc) for k in range(20)]
    start = time.monotonic()
    sent = 0
    while time.monotonic() - start < args.seconds:
        due = int((time.monotonic() - start) * args.rate)
        while sent < due:
            pubs[sent % len(pubs)].put(payload)
            sent += 1
        time.sleep(0.005)
    session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=3000.0, help="samples per second")
    parser.add_argument("--size", type=int, default=1000, help="bytes per sample")
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--work-ms", type=float, default=1.0, help="the consumer's per sample")
    parser.add_argument("--queue-limit", type=int, default=None)
    parser.add_argument("--consumers", type=int, default=1, help="as slow as each other: the "
                        "router's links to them all fill")  # fmt: skip
    parser.add_argument("--block", action="store_true", help="publish with congestion control "
                        "BLOCK (as swarm up's acks and commands), not DROP")  # fmt: skip
    parser.add_argument("--quiet-s", type=float, default=3.0, help="drained: this long empty")
    parser.add_argument("--tls-keys", type=Path, metavar="DIR", help="TLS with the keys of a "
                        "swarm up's log folder (logs/keys), not plain TCP")  # fmt: skip
    parser.add_argument("--role", choices=("consumer", "producer"), help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "consumer":
        return consumer(args)
    if args.role == "producer":
        return producer(args)
    ready = Path(tempfile.mkdtemp(prefix="burst-")) / "router.json"
    listen = "tcp/127.0.0.1:0" if args.tls_keys is None else "tls/127.0.0.1:0"
    router = subprocess.Popen([PY, "-m", "groundstation.launch.router",
                               *zargs(args.tls_keys, "router"), "--listen", listen,
                               "--ready-file", str(ready)])  # fmt: skip
    procs = [router]
    try:
        while not ready.exists():
            if router.poll() is not None:
                raise SystemExit(f"burst: the router exited with code {router.returncode}")
            time.sleep(0.1)
        endpoint = json.loads(ready.read_text())["listen"][0]
        own = list(sys.argv[1:] if argv is None else argv)
        child = [PY, __file__, *own, "--connect", endpoint, "--role"]
        more = [subprocess.Popen([*child, "consumer"], stdout=subprocess.DEVNULL)
                for _ in range(args.consumers - 1)]  # fmt: skip
        cons = subprocess.Popen([*child, "consumer"], stdout=subprocess.PIPE, text=True)
        procs += [*more, cons]
        time.sleep(2.0)
        first = {"router": _rss_mb(router.pid), "consumer": _rss_mb(cons.pid)}
        prod = subprocess.Popen([*child, "producer"])
        procs.append(prod)
        peak = dict(first)
        while cons.poll() is None:
            for name, p in (("router", router), ("consumer", cons)):
                mb = _rss_mb(p.pid)
                if mb is not None:
                    peak[name] = max(peak[name] or 0.0, mb)
            time.sleep(0.5)
        last_router = _rss_mb(router.pid)
        result = json.loads(cons.stdout.read().strip().splitlines()[-1]) if cons.stdout else {}
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                p.wait(10)
    print(f"burst: {args.rate:.0f}/s x {args.size} B for {args.seconds:.0f} s, consumer "
          f"{args.work_ms} ms each ({args.consumers} of them), queue limit {args.queue_limit}"
          f"{', BLOCK' if args.block else ''}{', TLS' if args.tls_keys else ''}")  # fmt: skip
    print(f"  router    RSS first {first['router']:.0f} MB, peak {peak['router']:.0f} MB, "
          f"last {last_router:.0f} MB")
    print(f"  consumer  RSS first {first['consumer']:.0f} MB, peak {peak['consumer']:.0f} MB, "
          f"last {result['rss_mb']:.0f} MB, after malloc_trim {result['rss_after_trim_mb']:.0f} MB"
          f"; queue peak {result['queue_peak']}, taken {result['taken']}, "
          f"dropped {result['dropped']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
