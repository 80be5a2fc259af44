"""``swarm keys`` (groundstation.keys): the keystore's files, their permissions, what the
certificates say, and bad input refused in one line."""

from __future__ import annotations

import ipaddress
import json
import stat
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from harness import ROOT, swarm

from agent.net.zenoh_config import TlsFiles, ZenohOptions, ZenohSetupError, check
from groundstation.keys import (
    SERVICES,
    Keystore,
    KeystoreError,
    create_keystore,
    create_signing_keys,
    issue,
    revoke,
)


def _cert(store: Keystore, name: str) -> x509.Certificate:
    return x509.load_pem_x509_certificate(store.certificate(name).read_bytes())


def _common_name(cert: x509.Certificate) -> str:
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def test_a_keystore_has_an_authority_and_one_identity_per_process(tmp_path: Path) -> None:
    store = create_keystore(tmp_path / "ks", 3, hosts=["gs.lab"], ips=["10.0.0.5"])
    assert store.names() == sorted([f"robot{i}" for i in range(3)] + list(SERVICES))
    ca = x509.load_pem_x509_certificate(store.ca_certificate.read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for name in store.names():
        cert = _cert(store, name)
        assert _common_name(cert) == name  # the access-control subject
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)  # raises if the signature is not the CA's
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.CLIENT_AUTH in usages
        assert (ExtendedKeyUsageOID.SERVER_AUTH in usages) == (name == "router")
    router = _cert(store, "router")
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(names.get_values_for_type(x509.DNSName)) == {"router", "localhost", "gs.lab"}
    assert set(names.get_values_for_type(x509.IPAddress)) == {
        ipaddress.ip_address("127.0.0.1"), ipaddress.ip_address("10.0.0.5"),
    }  # fmt: skip


def test_private_keys_are_0600_and_certificates_are_public(tmp_path: Path) -> None:
    store = create_keystore(tmp_path / "ks", 2)
    create_signing_keys(store, range(2))
    keys = [*store.root.glob("*.key")]
    assert len(keys) == 1 + 2 + len(SERVICES) + 2  # the CA's, the identities', signing
    for path in keys:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    for path in store.root.glob("*.pem"):
        assert not stat.S_IMODE(path.stat().st_mode) & 0o022, path
    assert len(bytes.fromhex(store.signing_key(1).read_text().strip())) == 32
    assert store.signing_key(0).read_text() != store.signing_key(1).read_text()


def test_issue_replaces_an_identity_with_a_new_key(tmp_path: Path) -> None:
    store = create_keystore(tmp_path / "ks", 1)
    before = _cert(store, "robot0")
    issue(store, "robot0")
    after = _cert(store, "robot0")
    assert after.serial_number != before.serial_number
    assert isinstance(after.public_key(), ec.EllipticCurvePublicKey)
    assert after.public_key() != before.public_key()
    assert stat.S_IMODE(store.key("robot0").stat().st_mode) == 0o600
    issue(store, "robot7")
    assert "robot7" in store.names()
    with pytest.raises(KeystoreError, match="already has"):
        create_keystore(store.root, 1)
    with pytest.raises(KeystoreError, match="lower-case"):
        issue(store, "../etc")


def test_revoked_identities_get_no_access(tmp_path: Path) -> None:
    store = create_keystore(tmp_path / "ks", 3)
    revoke(store, "robot1")
    revoke(store, "robot1")  # idempotent
    assert store.revoked() == {"robot1"}
    out = tmp_path / "acl.json"
    done = subprocess.run(
        swarm("keys", "acl", str(store.root), "--swarm", "s", "--out", str(out)),
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    acl = json.loads(out.read_text())
    assert acl["default_permission"] == "deny"
    subjects = {s["id"] for s in acl["subjects"]}
    assert {"robot0", "robot2"} <= subjects and "robot1" not in subjects
    assert not any("agent/1/" in k for r in acl["rules"] for k in r["key_exprs"])
    listed = subprocess.run(
        swarm("keys", "list", str(store.root)), capture_output=True, text=True, cwd=ROOT
    )
    lines = dict(line.split("\t", 1) for line in listed.stdout.splitlines())
    assert lines["robot1"].endswith("(revoked)") and not lines["robot0"].endswith("(revoked)")


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["init", "{d}/x", "-n", "0"], "--robots must be >= 1"),
        (["issue", "{d}/none", "robot1"], "no certificate authority"),
        (["issue", "{d}/ks", "Robot 1"], "lower-case"),
        (["init", "{d}/fresh", "-n", "1", "--ip", "not-an-ip"], "not an IP address"),
        (["init", "{d}/ks", "-n", "1"], "already has a certificate authority"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], match: str) -> None:
    create_keystore(tmp_path / "ks", 1)
    argv = [a.replace("{d}", str(tmp_path)) for a in args]
    done = subprocess.run(swarm("keys", *argv), capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2, done
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], done.stderr


def test_a_tls_router_without_access_control_is_refused(tmp_path: Path) -> None:
    store = create_keystore(tmp_path / "ks", 1)
    done = subprocess.run(
        swarm("router", "--listen", "tls/127.0.0.1:1", "--tls-ca", str(store.ca_certificate),
              "--tls-certificate", str(store.certificate("router")),
              "--tls-key", str(store.key("router"))),
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "swarm router: a router needs --access-control FILE (swarm keys acl): without it every "
        "certificate of the swarm may publish anything; or say --insecure-plain-tcp"
    ]


def test_a_robot_that_listens_as_a_peer_serves_its_address(tmp_path: Path) -> None:
    """A robot issued with its address (robots as peers, --topology peer) may be dialled:
    its certificate names the address and allows serving TLS; one without stays a client."""
    store = create_keystore(tmp_path / "ks", 2)
    issue(store, "robot1", ips=["10.213.0.3"])
    peer, client = _cert(store, "robot1"), _cert(store, "robot0")
    assert ExtendedKeyUsageOID.SERVER_AUTH in peer.extensions.get_extension_for_class(
        x509.ExtendedKeyUsage
    ).value
    names = peer.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.213.0.3")]
    assert ExtendedKeyUsageOID.SERVER_AUTH not in client.extensions.get_extension_for_class(
        x509.ExtendedKeyUsage
    ).value


def test_a_peer_enforces_the_access_control_a_client_cannot(tmp_path: Path) -> None:
    """A TLS peer takes messages from other peers past any router: without the rules it is
    refused; a client given rules is refused (it has nothing to enforce them on)."""
    store = create_keystore(tmp_path / "ks", 1)
    acl = tmp_path / "acl.json"
    acl.write_text(json.dumps({"default_permission": "deny"}))
    tls = TlsFiles(store.ca_certificate, store.certificate("robot0"), store.key("robot0"))
    peer = ZenohOptions("peer", (), ("tls/10.213.0.2:7448",), tls=tls)
    with pytest.raises(ZenohSetupError, match="a peer needs --access-control FILE"):
        check(peer)
    check(replace(peer, access_control=acl))
    with pytest.raises(ZenohSetupError, match="a router's or a peer's, not a client's"):
        check(ZenohOptions("client", ("tls/10.213.0.1:7448",), tls=tls, access_control=acl))
