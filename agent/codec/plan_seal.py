"""The mission server's seal on a waypoint revision: the server is the authority on revisions.

Only the ground station may publish missions (docs/security.md, access control), but a
teleoperated revision reaches most robots through their neighbours' broadcasts (the flood of
agent.core.plan), and every robot may broadcast: without a seal, robot 3 could flood a
revision numbered 2^32 - 1 that every robot adopts, after which the server's genuine ones
are "not newer" and refused.  So the server signs each revision it publishes with an Ed25519
key made for its mission, and puts the public key in the mission itself (which only the
ground station can publish, and which every robot takes first): a robot adopts a flooded
revision only if the mission's key verifies its seal.  A neighbour can then pass on only what
the server published; an old genuine revision, replayed, is not newer than what the robot
has.  (An HMAC would not do: every robot would hold the key it checks with.)

What is signed: ``b"cvt-swarm-plan\\0" + swarm + b"\\0" + revision (u32 LE) + the waypoints'
JSON`` (:func:`agent.codec.mission.waypoints_json`, lossless, so the robot re-encoding a plan
it received gets the same bytes), so a seal from another swarm's server, or for another
revision number, does not verify.
"""

from __future__ import annotations

import struct

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from agent.codec.mission import waypoints_json
from agent.core.plan import Plan

_DOMAIN = b"cvt-swarm-plan\0"


def signed_bytes(swarm: str, plan: Plan) -> bytes:
    """What a seal signs (module docstring)."""
    revision = struct.pack("<I", plan.revision)
    return _DOMAIN + swarm.encode() + b"\0" + revision + waypoints_json(plan.trajectory)


class PlanSigner:
    """The mission server's key: made once per server, never written anywhere."""

    def __init__(self) -> None:
        self._key = Ed25519PrivateKey.generate()
        self.public_key = self._key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw)

    def seal(self, swarm: str, plan: Plan) -> bytes:
        return self._key.sign(signed_bytes(swarm, plan))


def mission_tag(public_key: bytes) -> str:
    """What names a mission in its operator commands (``agent.net.topics.Command.mission``):
    the first 8 bytes of its server's key, hex; a new key, so a new tag, every run."""
    return public_key[:8].hex()


def sealed_by(public_key: bytes, swarm: str, plan: Plan) -> bool:
    """Whether ``plan.seal`` is the signature of ``plan`` by ``public_key``'s server."""
    if len(public_key) != 32 or len(plan.seal) != 64:
        return False
    try:
        Ed25519PublicKey.from_public_bytes(public_key).verify(plan.seal, signed_bytes(swarm, plan))
    except InvalidSignature:
        return False
    return True
