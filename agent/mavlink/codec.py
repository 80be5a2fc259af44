"""MAVLink 2 frames <-> messages, one UDP datagram at a time, never raising on bad input.

Shared by the agent's vehicle link and the vehicle emulator.  It owns no socket (the callers
do) so it can be fed bytes in tests.

pymavlink's parser is a byte-stream parser: a truncated frame left in its buffer would swallow
the start of the next datagram, and one bad datagram would then cost a good message.  UDP
keeps datagram boundaries, so :meth:`DatagramCodec.parse` parses one datagram and discards
whatever incomplete frame is left, counting it.  A stream transport, serial or TCP, keeps the
buffer across reads instead (:class:`StreamCodec`); that is the only difference.

With a :class:`agent.mavlink.signing.Signing`, every frame we encode is signed and only frames
signed with the same key are accepted; the others are counted apart from malformed bytes
(``unsigned``, ``bad_signature``).
"""

from __future__ import annotations

import errno
import math
import socket
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field

from agent.mavlink.setup import mavlink
from agent.mavlink.signing import Signing, SigningMAVLink

#: MAVLink component ids used by the swarm (MAV_COMPONENT): the vehicle's autopilot, the agent
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
ONBOARD_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

#: SET_POSITION_TARGET_LOCAL_NED type_mask that uses x, y, z only (0b110111111000 = 3576)
POSITION_ONLY_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)
#: the type_mask bits that, when set, say the position fields are not to be used
POSITION_IGNORE_BITS = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
)

UINT32_MAX = 0xFFFFFFFF

#: what the parser itself may raise on hostile bytes (robust parsing makes these rare)
_PARSE_ERRORS = (
    mavlink.MAVError,
    struct.error,
    ValueError,
    IndexError,
    TypeError,
    OverflowError,
    UnicodeDecodeError,
)


@dataclass(slots=True)
class ParseResult:
    """The messages decoded from one datagram, and how many pieces of it were bad."""

    messages: list[mavlink.MAVLink_message] = field(default_factory=list)
    errors: int = 0  #: bad prefixes, bad CRCs, unknown message ids, a trailing partial frame
    unsigned: int = 0  #: signing required: well-formed frames without a signature
    bad_signature: int = 0  #: signing required: a wrong signature, or a replayed timestamp


class DatagramCodec:
    """Encodes our messages (with our system/component id and sequence numbers) and decodes
    datagrams from the other side.  One per link: the sequence number and, later, the
    signing state belong to a link."""

    def __init__(
        self, system_id: int, component_id: int, signing: Signing | None = None
    ) -> None:
        if not 1 <= system_id <= 255:
            raise ValueError(f"MAVLink system id must be in 1..255, got {system_id}")
        if not 0 <= component_id <= 255:
            raise ValueError(f"MAVLink component id must be in 0..255, got {component_id}")
        self._mav = SigningMAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True  # bad bytes become BAD_DATA messages, not exceptions
        self.system_id = system_id
        self.component_id = component_id
        self.signing = signing
        if signing is not None:
            signing.attach(self._mav)

    @property
    def mav(self) -> mavlink.MAVLink:
        """The pymavlink protocol object, for its ``*_encode`` message constructors."""
        return self._mav

    def adopt_system_id(self, system_id: int) -> None:
        """Send as ``system_id`` from now on (an agent joining the autopilot's system)."""
        if not 1 <= system_id <= 255:
            raise ValueError(f"MAVLink system id must be in 1..255, got {system_id}")
        self._mav.srcSystem = system_id
        self.system_id = system_id

    def encode(self, message: mavlink.MAVLink_message) -> bytes:
        """The frame bytes of ``message``; advances this link's sequence number."""
        if self.signing is not None:
            self.signing.before_send()
        buf = message.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        self._mav.total_packets_sent += 1
        self._mav.total_bytes_sent += len(buf)
        return bytes(buf)

    def parse(self, datagram: bytes) -> ParseResult:
        """Every well-formed message in ``datagram``, and the count of bad pieces (an empty
        datagram counts as one)."""
        result = self._parse(datagram)
        if self._mav.buf_len() > 0:  # an incomplete frame: a datagram never continues
            result.errors += 1
            self._reset_parser()
        if not datagram:
            result.errors += 1
        return result

    def _parse(self, data: bytes) -> ParseResult:
        result = ParseResult()
        bad_before = self._mav.signing.badsig_count
        try:
            decoded = self._mav.parse_buffer(data) or []
        except _PARSE_ERRORS:
            decoded = []
            result.errors += 1
        rejected = 0
        for m in decoded:
            if m.get_msgId() >= 0:
                result.messages.append(m)
            elif getattr(m, "reason", None) == _SIGNATURE_REJECTED:
                rejected += 1
            else:  # BAD_DATA (-1) or UNKNOWN (-2)
                result.errors += 1
        result.bad_signature = min(rejected, self._mav.signing.badsig_count - bad_before)
        result.unsigned = rejected - result.bad_signature
        return result

    def _reset_parser(self) -> None:
        # pymavlink has no public reset; these are the fields its __init__ sets.
        mav = self._mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False


class StreamCodec(DatagramCodec):
    """:class:`DatagramCodec` for a byte stream (TCP, serial): a frame may span reads, so the
    parser keeps an incomplete frame for the next :meth:`parse`."""

    def parse(self, chunk: bytes) -> ParseResult:
        """Every message completed by ``chunk``, and the count of bad pieces."""
        return self._parse(chunk)


#: the BAD_DATA reason pymavlink gives a frame whose signature it refused
_SIGNATURE_REJECTED = "Invalid signature"


def finite(*values: float) -> bool:
    """True when every value is a finite number (no NaN, no infinity)."""
    return all(math.isfinite(v) for v in values)


#: the largest UDP datagram
MAX_DATAGRAM = 65535
#: what a UDP socket reports, on a later call, for an earlier send to a peer that is not
#: there (ICMP): not an error of this socket
TRANSIENT_ERRNOS = (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH)


def pending_datagrams(
    sock: socket.socket, limit: int | None = None
) -> Iterator[tuple[bytes, tuple[str, int]]]:
    """The datagrams waiting on a non-blocking UDP socket, oldest first, at most ``limit``;
    stops without blocking when there are no more."""
    received = 0
    while limit is None or received < limit:
        try:
            data, addr = sock.recvfrom(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            if exc.errno in TRANSIENT_ERRNOS:
                continue
            raise
        received += 1
        yield data, addr
