"""``swarm keys``: the swarm's keystore: one certificate authority, one identity per process.

A keystore is a folder: ``ca.pem`` (the authority's certificate, installed everywhere),
``ca.key`` (its private key: it stays on the ground station), and for every identity NAME
``NAME.pem`` (its certificate, signed by the authority) and ``NAME.key`` (its private key).
Private keys are written 0600 and never leave the machine they are made on except to the one
computer that is that identity (docs/security.md says how to install one).  The anchor is
ROS 2's SROS2 keystore: one identity per node, named by its certificate.

Identities and their certificates' common names (the subjects of the router's access
control, :mod:`agent.net.access`): ``robot<i>`` for robot i, ``ground`` (mission server and
operator), ``relay`` (radio relay and lockstep clock), ``vehicles`` (the emulator: the only
publisher of the simulated truth), ``recorder``, and ``router``.  The router's certificate
names the host names and addresses clients connect to (``localhost`` and ``127.0.0.1``
always; ``--host``/``--ip`` add the lab's): a TLS client refuses a router whose certificate
does not name the address it dialled.

Keys are ECDSA P-256 (small, fast to verify on a companion computer); certificates are X.509
v3 with the extended key usages TLS checks.  The cryptography is the ``cryptography``
library's; nothing here shells out to openssl.

Revocation: Zenoh 1.10 checks no revocation list, so a lost robot is revoked in the access
control (``swarm keys revoke``: its name is listed in ``revoked.txt`` and gets no permission
at all, default deny), and for good by a new authority (docs/security.md).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

#: the identities every swarm has besides its robots (module docstring)
SERVICES = ("ground", "relay", "vehicles", "recorder", "router")
ROUTER = "router"
DEFAULT_DAYS = 365
_NAME = re.compile(r"[a-z][a-z0-9-]{0,62}")
REVOKED = "revoked.txt"


class KeystoreError(ValueError):
    """A keystore that cannot be made or used; the message names the file and why."""


def robot_name(robot: int) -> str:
    """The identity (and certificate common name) of robot ``robot``."""
    return f"robot{robot}"


@dataclass(frozen=True, slots=True)
class Keystore:
    """The files of a keystore folder (module docstring)."""

    root: Path

    @property
    def ca_certificate(self) -> Path:
        return self.root / "ca.pem"

    @property
    def ca_key(self) -> Path:
        return self.root / "ca.key"

    def certificate(self, name: str) -> Path:
        return self.root / f"{name}.pem"

    def key(self, name: str) -> Path:
        return self.root / f"{name}.key"

    def signing_key(self, vehicle: int | str) -> Path:
        """The MAVLink 2 signing key shared by vehicle ``vehicle`` and its agent (``"{i}"``:
        the emulator's template, one key per vehicle)."""
        return self.root / f"signing-{vehicle}.key"

    def names(self) -> list[str]:
        """The identities that have a certificate here (the authority's excluded)."""
        return sorted(p.stem for p in self.root.glob("*.pem") if p.stem != "ca")

    def revoked(self) -> frozenset[str]:
        path = self.root / REVOKED
        if not path.exists():
            return frozenset()
        return frozenset(line.strip() for line in path.read_text().splitlines() if line.strip())


def _write_private(path: Path, data: bytes) -> None:
    """Create ``path`` 0600 from the start (never readable by others, not even briefly)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _key_usage(authority: bool) -> x509.KeyUsage:
    """An authority signs certificates; an identity signs its TLS handshakes (ECDHE)."""
    return x509.KeyUsage(
        digital_signature=not authority,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=not authority,
        key_cert_sign=authority,
        crl_sign=authority,
        encipher_only=False,
        decipher_only=False,
    )


def _check_name(name: str) -> None:
    if not _NAME.fullmatch(name) or name == "ca":
        raise KeystoreError(
            f"identity {name!r}: lower-case letters, digits and '-', starting with a letter"
        )


def _names_for(name: str, hosts: Iterable[str], ips: Iterable[str]) -> list[x509.GeneralName]:
    """The subject alternative names of a certificate: for the router, the addresses clients
    dial; for every other identity, its own name (clients are checked by the authority)."""
    out: list[x509.GeneralName] = [x509.DNSName(name)]
    if name.startswith(ROUTER):
        out.append(x509.DNSName("localhost"))
        out.append(x509.IPAddress(ipaddress.ip_address("127.0.0.1")))
    for host in hosts:
        out.append(x509.DNSName(host))
    for ip in ips:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(ip)))
        except ValueError:
            raise KeystoreError(f"--ip {ip!r}: not an IP address") from None
    seen: list[x509.GeneralName] = []
    for n in out:
        if n not in seen:
            seen.append(n)
    return seen


def create_authority(store: Keystore, days: int = DEFAULT_DAYS) -> None:
    """A new certificate authority in ``store`` (refused if one is there already)."""
    if store.ca_certificate.exists() or store.ca_key.exists():
        raise KeystoreError(f"{store.root}: already has a certificate authority")
    store.root.mkdir(parents=True, exist_ok=True)
    key = _new_key()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "cvt-swarm CA")])
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))  # clocks a little apart
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(authority=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    _write_private(store.ca_key, _key_pem(key))
    store.ca_certificate.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _load_authority(
    store: Keystore,
) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    try:
        cert = x509.load_pem_x509_certificate(store.ca_certificate.read_bytes())
        key = serialization.load_pem_private_key(store.ca_key.read_bytes(), password=None)
    except OSError as exc:
        raise KeystoreError(
            f"{store.root}: no certificate authority ({exc.strerror or exc}); "
            "make one with swarm keys init"
        ) from None
    except ValueError as exc:
        raise KeystoreError(f"{store.root}: unreadable authority: {exc}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise KeystoreError(f"{store.ca_key}: not an EC private key")
    return cert, key


def issue(
    store: Keystore,
    name: str,
    hosts: Sequence[str] = (),
    ips: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
) -> None:
    """A new key and certificate for identity ``name``, signed by ``store``'s authority.
    An existing one is replaced (its private key first removed, so the new one is made 0600)."""
    _check_name(name)
    ca_cert, ca_key = _load_authority(store)
    key = _new_key()
    now = datetime.datetime.now(datetime.UTC)
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if name.startswith(ROUTER) or hosts or ips:  # it listens: a router, or a robot as a peer
        usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(min(now + datetime.timedelta(days=days), ca_cert.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_key_usage(authority=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.SubjectAlternativeName(_names_for(name, hosts, ips)), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    store.key(name).unlink(missing_ok=True)
    _write_private(store.key(name), _key_pem(key))
    store.certificate(name).write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def create_keystore(
    root: Path,
    robots: int,
    hosts: Sequence[str] = (),
    ips: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
) -> Keystore:
    """A new keystore: an authority, robots ``0..robots-1`` and the services
    (:data:`SERVICES`); the router's certificate also names ``hosts`` and ``ips``."""
    store = Keystore(root)
    _names_for(ROUTER, hosts, ips)  # a bad --ip refused before anything is written
    create_authority(store, days)
    for i in range(robots):
        issue(store, robot_name(i), days=days)
    for name in SERVICES:
        issue(store, name, *((hosts, ips) if name == ROUTER else ((), ())), days=days)
    return store


def create_signing_keys(store: Keystore, vehicles: Iterable[int]) -> None:
    """A fresh MAVLink 2 signing key (32 random bytes, as 64 hex digits, 0600) per vehicle:
    a vehicle accepts only frames signed by its own agent (agent.mavlink.signing)."""
    for i in vehicles:
        path = store.signing_key(i)
        path.unlink(missing_ok=True)
        _write_private(path, os.urandom(32).hex().encode() + b"\n")


def revoke(store: Keystore, name: str) -> None:
    """List ``name`` as revoked: the access control generated from this keystore gives it no
    permission (its certificate still verifies until the authority is replaced)."""
    _check_name(name)
    if name in store.revoked():
        return
    with (store.root / REVOKED).open("a") as f:
        f.write(name + "\n")


# ----------------------------------------------------------------------------------------
# command line


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]  # one line, exit 2
        raise KeystoreError(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="swarm keys", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="action", required=True, parser_class=_Parser)
    init = sub.add_parser("init", help="a new authority, the robots' and the services' identities")
    init.add_argument("dir", type=Path, help="keystore folder (created)")
    init.add_argument("-n", "--robots", type=int, required=True, help="robots 0..N-1")
    issue_ = sub.add_parser("issue", help="a new identity (or a new key for one) from DIR's CA")
    issue_.add_argument("dir", type=Path)
    issue_.add_argument("name", help="robot<i>, a service, or router-<host> for another router")
    for q in (init, issue_):
        q.add_argument("--host", action="append", default=[], help="a DNS name it serves")
        q.add_argument("--ip", action="append", default=[], help="an address it serves")
        q.add_argument("--days", type=int, default=DEFAULT_DAYS, help="validity")
    rev = sub.add_parser("revoke", help="deny an identity everything (a lost robot)")
    rev.add_argument("dir", type=Path)
    rev.add_argument("name")
    acl = sub.add_parser("acl", help="the router's access control for this keystore (JSON)")
    acl.add_argument("dir", type=Path)
    acl.add_argument("--swarm", required=True, help="swarm id")
    acl.add_argument("--out", type=Path, help="write here instead of standard output")
    acl.add_argument("--direct", action="store_true", help="robots hear every tx (real radios)")
    sub.add_parser("list", help="identities and when they expire").add_argument("dir", type=Path)
    return p


def robots_of(store: Keystore) -> list[int]:
    """The robot ids that have an identity in ``store``."""
    return sorted(int(n[5:]) for n in store.names() if re.fullmatch(r"robot\d{1,9}", n))


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        store = Keystore(args.dir)
        if args.action == "init":
            if args.robots < 1:
                raise KeystoreError("--robots must be >= 1")
            if args.days < 1:
                raise KeystoreError("--days must be >= 1")
            create_keystore(args.dir, args.robots, args.host, args.ip, args.days)
            print(f"keys: {args.dir}: authority, {args.robots} robots, {', '.join(SERVICES)}")
        elif args.action == "issue":
            issue(store, args.name, args.host, args.ip, args.days)
            print(f"keys: {store.certificate(args.name)}, {store.key(args.name)} (0600)")
        elif args.action == "revoke":
            revoke(store, args.name)
            print(f"keys: {args.name} revoked in {store.root / REVOKED}; regenerate the router's "
                  "access control (swarm keys acl) and restart it")  # fmt: skip
        elif args.action == "acl":
            import json

            from agent.net.access import access_control, roles

            others = [n for n in store.names() if n.startswith(f"{ROUTER}-")]
            table = roles(args.swarm, robots_of(store), args.direct, store.revoked(), others)
            text = json.dumps(access_control(table), indent=1)
            if args.out is None:
                print(text)
            else:
                args.out.write_text(text + "\n")
        else:
            for name in store.names():
                cert = x509.load_pem_x509_certificate(store.certificate(name).read_bytes())
                gone = " (revoked)" if name in store.revoked() else ""
                print(f"{name}\tuntil {cert.not_valid_after_utc:%Y-%m-%d}{gone}")
    except KeystoreError as exc:
        print(f"swarm keys: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"swarm keys: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
