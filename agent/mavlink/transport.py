"""Where MAVLink bytes travel between the agent and its vehicle: UDP, TCP or a serial port.

Endpoint strings (:func:`parse_endpoint`), one syntax with mavutil's common forms accepted:

======================================  ==================================================
``udpout:HOST:PORT``                     we send to a vehicle that listens (our emulator)
``udpin:HOST:PORT`` (``udp:`` too)       we listen; we answer whoever last sent us valid
                                         MAVLink (PX4 SITL's and a router's UDP outputs)
``tcp:HOST:PORT``                        we connect to a TCP server (PX4 SITL's TCP port,
                                         mavlink-router, ArduPilot SITL's 5760)
``serial:DEVICE[:BAUD]``                 a serial port (``serial:/dev/ttyACM0:921600``);
``DEVICE``, ``DEVICE,BAUD``,             the same, written as mavutil / MAVProxy write it:
``DEVICE:BAUD``                          DEVICE is an absolute path (``/dev/...``)
======================================  ==================================================

BAUD defaults to 115200 (mavutil's default; a USB link ignores it).

Two kinds of transport, told apart by :attr:`Transport.stream`:

* datagram (UDP): every read is one datagram and parsed on its own
  (:class:`agent.mavlink.codec.DatagramCodec`), so a truncated frame cannot eat the next one;
* stream (TCP, serial): bytes are a stream, so the parser keeps its buffer across reads
  (:class:`agent.mavlink.codec.StreamCodec`).  Both reconnect by themselves, once a second,
  when the connection or the device goes away (an autopilot rebooting, a router restarting),
  logging one line when it goes and one when it is back.

Every transport is non-blocking and has a :meth:`~Transport.fileno` for the caller's
``select`` loop.  A stream transport that is not connected hands out a descriptor that never
becomes readable, so the caller's ``select`` just times out; the next :meth:`~Transport.receive`
or :meth:`~Transport.send` retries the connection.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

from agent.mavlink.codec import TRANSIENT_ERRNOS, pending_datagrams

__all__ = [
    "DEFAULT_BAUD",
    "Endpoint",
    "Transport",
    "open_transport",
    "parse_endpoint",
]

DEFAULT_BAUD = 115200  #: mavutil's default
RECONNECT_PERIOD_S = 1.0
#: bytes a stream transport keeps queued while the kernel buffer is full; beyond it whole
#: frames are dropped (counted), never parts of frames, which would corrupt the stream
MAX_QUEUED_BYTES = 64 * 1024
_READ_SIZE = 65536

Log = Callable[[str], None]
Address = Any  #: a UDP peer (host, port), or None on a stream

_BAUD_SUFFIX = re.compile(r"^(?P<device>.+?)[:,](?P<baud>\d+)$")


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed MAVLink endpoint string: ``scheme`` is udpout, udpin, tcp or serial; a serial
    endpoint has ``device`` and ``baud``, the others ``host`` and ``port``."""

    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.scheme}:{self.host}:{self.port}"


_SYNTAX = "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or serial:DEVICE[:BAUD]"


def parse_endpoint(url: str) -> Endpoint:
    """The :class:`Endpoint` of a string of the module docstring's table.  Raises ValueError,
    naming the string and what is wrong with it, for anything else."""
    text = url.strip()
    if text.startswith("serial:"):
        return _serial(url, text[len("serial:") :])
    if text.startswith("/"):
        return _serial(url, text)
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"MAVLink endpoint {url!r}: expected {_SYNTAX}")
    scheme, host, port_text = parts
    scheme = {"udp": "udpin"}.get(scheme, scheme)
    if scheme not in ("udpout", "udpin", "tcp"):
        raise ValueError(
            f"MAVLink endpoint {url!r}: unsupported scheme {parts[0]!r} "
            "(supported: udpout, udpin, udp, tcp, serial)"
        )
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"MAVLink endpoint {url!r}: port {port_text!r} is not a number") from None
    if not 0 < port <= 65535:
        raise ValueError(f"MAVLink endpoint {url!r}: port must be in 1..65535")
    if not host:
        raise ValueError(f"MAVLink endpoint {url!r}: empty host")
    return Endpoint(scheme, host=host, port=port)


def _serial(url: str, rest: str) -> Endpoint:
    device, baud = rest, DEFAULT_BAUD
    match = _BAUD_SUFFIX.match(rest)
    if match and not os.path.exists(rest):  # a device whose name ends in ":123" stays whole
        device, baud = match["device"], int(match["baud"])
    if not device.startswith("/"):
        raise ValueError(f"MAVLink endpoint {url!r}: the serial device must be an absolute path")
    if not 50 <= baud <= 20_000_000:
        raise ValueError(f"MAVLink endpoint {url!r}: baud rate {baud} is out of range")
    return Endpoint("serial", device=device, baud=baud)


class Transport(Protocol):
    """What :class:`agent.mavlink.link.VehicleLink` needs of a transport."""

    stream: bool  #: bytes continue across reads (TCP, serial) rather than one datagram each

    def fileno(self) -> int: ...
    def receive(self) -> Iterator[tuple[bytes, Address]]: ...
    def send(self, frame: bytes) -> bool: ...
    def heard_from(self, address: Address) -> None: ...
    def close(self) -> None: ...


def open_transport(endpoint: Endpoint, log: Log) -> Transport:
    """The transport of ``endpoint``.  UDP raises OSError at once when its socket cannot be
    opened (``udpin`` on a port in use); TCP and serial connect in the background."""
    if endpoint.scheme in ("udpin", "udpout"):
        return UdpTransport(endpoint)
    if endpoint.scheme == "tcp":
        return TcpTransport(endpoint, log)
    if endpoint.scheme == "serial":
        return SerialTransport(endpoint, log)
    raise ValueError(f"no transport for {endpoint}")


# --- UDP ---------------------------------------------------------------------------------


class UdpTransport:
    """One UDP socket, pinned to its vehicle (docs/security.md, MAVLink injection).
    ``udpout`` sends to HOST:PORT and is *connected* to it, so the kernel drops datagrams
    from any other address (and picks the interface of the route to the vehicle).
    ``udpin`` binds HOST:PORT (without SO_REUSEADDR, so a port in use fails instead of being
    shared) and answers the first address :meth:`heard_from` names (the link calls it for
    every valid message); it then connects to that address and never follows another
    sender: a forged HEARTBEAT from elsewhere cannot redirect the link."""

    stream = False

    def __init__(self, endpoint: Endpoint) -> None:
        self._listen = endpoint.scheme == "udpin"
        self._peer: tuple[str, int] | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # IPv4 (HOST:PORT form)
        try:
            if self._listen:
                self._sock.bind((endpoint.host, endpoint.port))
            else:
                info = socket.getaddrinfo(
                    endpoint.host, endpoint.port, socket.AF_INET, socket.SOCK_DGRAM
                )
                host, port = info[0][4][:2]  # AF_INET: (host, port)
                self._peer = (str(host), int(port))
                self._sock.connect(self._peer)
            self._sock.setblocking(False)
        except OSError:
            self._sock.close()
            raise

    def fileno(self) -> int:
        return self._sock.fileno()

    def receive(self) -> Iterator[tuple[bytes, Address]]:
        return pending_datagrams(self._sock)

    def heard_from(self, address: Address) -> None:
        if self._listen and self._peer is None:
            self._peer = address
            self._sock.connect(address)  # from now on the kernel drops everyone else's

    def send(self, frame: bytes) -> bool:
        if self._peer is None:
            return False
        try:
            self._sock.send(frame)
            return True
        except (BlockingIOError, InterruptedError):
            return False  # a full socket buffer drops the datagram, as the network would
        except OSError as exc:
            if exc.errno not in TRANSIENT_ERRNOS:
                raise
            return False

    def close(self) -> None:
        self._sock.close()


# --- streams -----------------------------------------------------------------------------


class _StreamTransport:
    """Reconnection and an outgoing queue of whole frames, shared by TCP and serial.
    Subclasses open the connection (:meth:`_open`, non-blocking) and move bytes."""

    stream = True

    def __init__(self, name: str, log: Log, clock: Callable[[], float] = time.monotonic) -> None:
        self.name = name
        self._log = log
        self._clock = clock
        self._connected = False
        self._next_attempt_s = clock()
        self._queue = bytearray()
        self._ever_connected = False
        self._failure_logged = False
        # a descriptor that never becomes readable, for select() while disconnected
        self._idle_r, self._idle_w = socket.socketpair()
        self._attempt()

    # --- what a subclass provides (OSError for every failure)

    def _open(self) -> None:
        """Start opening the connection, non-blocking."""
        raise NotImplementedError

    def _pending(self) -> bool:
        """Whether an opening is still in progress (a TCP connect)."""
        return False

    def _finish_open(self) -> bool:
        """Whether the pending opening has completed."""
        return True

    def _read(self) -> bytes | None:
        """What has arrived: None when nothing has, b"" when the other side closed."""
        raise NotImplementedError

    def _write(self, data: bytes | bytearray) -> int:
        """Write what the kernel takes of ``data`` now; returns how many bytes."""
        raise NotImplementedError

    def _fd(self) -> int:
        raise NotImplementedError

    def _shut(self) -> None:
        """Close the connection (idempotent)."""
        raise NotImplementedError

    # --- the transport

    def fileno(self) -> int:
        if self._connected or self._pending():
            return self._fd()
        return self._idle_r.fileno()

    def heard_from(self, address: Address) -> None:
        pass  # a stream has one peer

    def _attempt(self) -> None:
        """Open (or check an opening) connection if it is time to."""
        if self._connected:
            return
        try:
            if self._pending():
                if self._finish_open():
                    self._up()
                return
            if self._clock() < self._next_attempt_s:
                return
            self._next_attempt_s = self._clock() + RECONNECT_PERIOD_S
            self._open()
            if not self._pending():
                self._up()
        except OSError as exc:
            self._shut()
            if not self._failure_logged:
                what = "lost; reconnecting" if self._ever_connected else "not there yet; retrying"
                self._log(f"{self.name}: {what} every {RECONNECT_PERIOD_S:g} s ({_reason(exc)})")
                self._failure_logged = True

    def _up(self) -> None:
        self._connected = True
        self._ever_connected = True
        self._failure_logged = False
        self._log(f"{self.name}: connected")

    def _down(self, why: str) -> None:
        self._shut()
        self._connected = False
        self._queue.clear()  # a new connection starts on a frame boundary
        self._next_attempt_s = self._clock() + RECONNECT_PERIOD_S
        self._log(f"{self.name}: lost ({why}); reconnecting every {RECONNECT_PERIOD_S:g} s")
        self._failure_logged = True

    def receive(self) -> Iterator[tuple[bytes, Address]]:
        self._attempt()
        self._flush()
        while self._connected:
            try:
                data = self._read()
            except OSError as exc:
                self._down(_reason(exc))
                return
            if data is None:  # nothing more for now
                return
            if not data:
                self._down("closed by the other side")
                return
            yield data, None

    def send(self, frame: bytes) -> bool:
        self._attempt()
        if not self._connected:
            return False
        if len(self._queue) + len(frame) > MAX_QUEUED_BYTES:
            return False  # counted by the link (LinkStats.unsent)
        self._queue += frame
        self._flush()
        return True

    def _flush(self) -> None:
        while self._connected and self._queue:
            try:
                n = self._write(self._queue)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._down(_reason(exc))
                return
            if n <= 0:
                return
            del self._queue[:n]

    def close(self) -> None:
        self._shut()
        self._connected = False
        self._idle_r.close()
        self._idle_w.close()


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


class TcpTransport(_StreamTransport):
    """A TCP client of HOST:PORT (non-blocking connect; reconnects)."""

    def __init__(self, endpoint: Endpoint, log: Log) -> None:
        self._address = (endpoint.host, endpoint.port)
        self._sock: socket.socket | None = None
        self._connecting = False
        super().__init__(f"tcp {endpoint.host}:{endpoint.port}", log)

    def _open(self) -> None:
        info = socket.getaddrinfo(*self._address, socket.AF_INET, socket.SOCK_STREAM)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # setpoints are small
        self._sock = sock
        code = sock.connect_ex(info[0][4])
        if code in (errno.EINPROGRESS, errno.EALREADY, errno.EWOULDBLOCK):
            self._connecting = True
        elif code != 0:
            raise OSError(code, os.strerror(code))

    def _pending(self) -> bool:
        return self._connecting

    def _finish_open(self) -> bool:
        assert self._sock is not None
        import select

        _, writable, _ = select.select([], [self._sock], [], 0)
        if not writable:
            return False
        self._connecting = False
        code = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if code:
            raise OSError(code, os.strerror(code))
        return True

    def _read(self) -> bytes | None:
        assert self._sock is not None
        try:
            return self._sock.recv(_READ_SIZE)
        except (BlockingIOError, InterruptedError):
            return None

    def _write(self, data: bytes | bytearray) -> int:
        assert self._sock is not None
        return self._sock.send(data)

    def _fd(self) -> int:
        assert self._sock is not None
        return self._sock.fileno()

    def _shut(self) -> None:
        self._connecting = False
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class SerialTransport(_StreamTransport):
    """A serial port through pyserial (the library mavutil uses too), non-blocking; reopens the
    device when it goes away (a USB autopilot rebooting re-creates /dev/ttyACM0)."""

    def __init__(self, endpoint: Endpoint, log: Log) -> None:
        self._device = endpoint.device
        self._baud = endpoint.baud
        self._port: Any = None
        super().__init__(f"serial {endpoint.device} at {endpoint.baud} baud", log)

    def _open(self) -> None:
        import serial  # pyserial; imported here so that UDP-only use never loads it

        try:
            self._port = serial.Serial(
                self._device, self._baud, timeout=0, write_timeout=0,
                dsrdtr=False, rtscts=False, xonxoff=False, exclusive=True,
            )  # fmt: skip
        except serial.SerialException as exc:
            raise OSError(exc.errno or errno.EIO, exc.strerror or str(exc)) from None
        except ValueError as exc:  # pyserial's own checks (a baud rate the driver refuses)
            raise OSError(errno.EINVAL, str(exc)) from None

    def _read(self) -> bytes | None:
        import serial

        try:
            data = self._port.read(_READ_SIZE)
        except serial.SerialException as exc:
            raise OSError(errno.EIO, str(exc)) from None
        return data or None

    def _write(self, data: bytes | bytearray) -> int:
        import serial

        try:
            return int(self._port.write(data) or 0)
        except serial.SerialException as exc:
            raise OSError(errno.EIO, str(exc)) from None

    def _fd(self) -> int:
        return int(self._port.fileno())

    def _shut(self) -> None:
        if self._port is not None:
            with contextlib.suppress(OSError):
                self._port.close()
            self._port = None
