"""MAVLink 2 message signing between the agent and its vehicle: the key file, the timestamps.

The signing itself (SHA-256 over key + frame, the 13-byte signature block, the per-stream
replay check) is pymavlink's own (``MAVLink.signing``, the fields ``mavutil.setup_signing``
sets); this module only supplies what pymavlink leaves to the application:

* **the key**, from a file, never from the command line (:func:`load_key`).  The file holds
  the 32-byte secret as 64 hexadecimal digits (whitespace ignored; ``openssl rand -hex 32``),
  or as exactly 32 raw bytes.  Like ssh with a private key, a key file that its group or
  other users can read or write is refused.
* **the timestamp** (10 us units since 2015-01-01 00:00 UTC, the signing epoch): it must
  keep increasing across restarts, or the vehicle rejects our frames as replays.  Before each
  frame it is raised to the wall clock; a small state file (:class:`TimestampStore`) keeps
  it across restarts: written atomically when signing starts, at most every
  :data:`PERSIST_PERIOD_S` while frames go out, and on close.  The periodic value is
  ahead of the current one by :data:`PERSIST_HEADROOM` (two periods' worth), so that after a
  crash too the first timestamp is above every one sent, even on a clock that went back
  (no RTC).  A restart starts at ``max(wall clock, stored + 1)``.

pymavlink's check moves a stream's last timestamp *before* it checks the signature, so one
forged frame with a future timestamp would make the real sender's frames look like replays;
:class:`SigningMAVLink` restores it when the signature is wrong.
"""

from __future__ import annotations

import contextlib
import logging
import os
import stat
import time
from collections.abc import Callable
from pathlib import Path

from agent.mavlink.setup import mavlink

__all__ = [
    "KEY_BYTES",
    "PERSIST_HEADROOM",
    "PERSIST_PERIOD_S",
    "Signing",
    "SigningError",
    "SigningMAVLink",
    "TimestampStore",
    "load_key",
    "wall_timestamp",
]

KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1420070400  #: 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  #: the timestamp counts 10 us
PERSIST_PERIOD_S = 5.0
PERSIST_HEADROOM = int(2 * PERSIST_PERIOD_S * TICKS_PER_S)
MAX_TIMESTAMP = 2**48 - 1  #: the timestamp is 48 bits on the wire

# pymavlink logs every signature check ("new stream", "sig mismatch") at INFO: one line per
# frame under attack.  We count rejections instead (agent.mavlink.codec.ParseResult).
logging.getLogger("pymavlink").setLevel(logging.WARNING)


class SigningError(ValueError):
    """A key or state file that cannot be used; the message names the file and why."""


def wall_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of a wall-clock time (now by default)."""
    now = time.time() if unix_s is None else unix_s
    return int(max(0.0, now - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S)


def load_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (module docstring).  Raises :class:`SigningError`."""
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes()
    except OSError as exc:
        raise SigningError(f"signing key {p}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningError(f"signing key {p}: not a regular file")
    if st.st_mode & 0o077:
        raise SigningError(
            f"signing key {p}: permissions {stat.S_IMODE(st.st_mode):04o} are too open; "
            f"it must not be accessible by group or others (chmod 600 {p})"
        )
    if len(data) == KEY_BYTES:
        return data
    text = b"".join(data.split())
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningError(
        f"signing key {p}: expected 64 hexadecimal digits or 32 raw bytes, got {len(data)} bytes"
    )


class TimestampStore:
    """The file that carries the last signing timestamp across restarts: one decimal number,
    replaced atomically (write a temporary file, fsync, rename)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def load(self) -> int | None:
        """The stored timestamp, or None when there is no file yet.  Raises SigningError for
        a file that exists but does not hold one."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as exc:
            raise SigningError(f"signing timestamp file {self.path}: {exc}") from None
        try:
            value = int(text.strip())
        except ValueError:
            raise SigningError(
                f"signing timestamp file {self.path}: not a number: {text[:40]!r}"
            ) from None
        if not 0 <= value <= MAX_TIMESTAMP:
            raise SigningError(f"signing timestamp file {self.path}: {value} out of range")
        return value

    def save(self, value: int) -> None:
        """Replace the file's content with ``value`` (atomically; mode 0600)."""
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, f"{value}\n".encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        with contextlib.suppress(OSError):  # the rename itself durable, where it can be
            dir_fd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)


class SigningMAVLink(mavlink.MAVLink):
    """pymavlink's protocol object, with a forged frame unable to move a stream's timestamp
    (module docstring)."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        # pymavlink records only this frame's stream, (link id, system, component), before
        # it checks the signature: put that one entry back when the signature is wrong
        stream = (msgbuf[-13], srcSystem, srcComponent)
        timestamps = self.signing.stream_timestamps
        had, before = stream in timestamps, timestamps.get(stream)
        ok = super().check_signature(msgbuf, srcSystem, srcComponent)
        if not ok:
            if had:
                timestamps[stream] = before
            else:
                timestamps.pop(stream, None)
        return ok


class Signing:
    """One link's signing: a key, a link id and, for the agent, a timestamp store.

    :meth:`attach` configures a pymavlink ``MAVLink`` object (sign every frame we send,
    accept only frames signed with the key); :meth:`before_send` runs before each frame.
    """

    def __init__(
        self,
        key: bytes,
        store: TimestampStore | None = None,
        link_id: int = 0,
        *,
        wall: Callable[[], float] = time.time,
        clock: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if len(key) != KEY_BYTES:
            raise SigningError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise SigningError(f"link id must be in 0..255, got {link_id}")
        self.key = key
        self.store = store
        self.link_id = link_id
        self._wall = wall
        self._clock = clock
        self._log = log or (lambda _text: None)
        self._failing = False  #: the last periodic write failed (logged once)
        self._mav: mavlink.MAVLink | None = None
        self._next_persist_s = 0.0
        self.persisted: int | None = None  #: the last value written to the store

    @classmethod
    def from_files(
        cls,
        key_path: str | Path,
        state_path: str | Path | None,
        log: Callable[[str], None] | None = None,
    ) -> Signing:
        """A signing of the key in ``key_path``, its timestamps kept in ``state_path``."""
        store = None if state_path is None else TimestampStore(state_path)
        return cls(load_key(key_path), store, log=log)

    def attach(self, mav: mavlink.MAVLink) -> None:
        """Sign ``mav``'s frames and reject unsigned or wrongly signed ones; start the
        timestamp at ``max(wall clock, stored + 1)`` and persist it at once.  Raises
        :class:`SigningError` when the state file cannot be read or written."""
        stored = self.store.load() if self.store is not None else None
        start = wall_timestamp(self._wall())
        if stored is not None:
            start = max(start, stored + 1)
        s = mav.signing
        s.secret_key = self.key
        s.sign_outgoing = True
        s.allow_unsigned_callback = None  # nothing unsigned is accepted
        s.link_id = self.link_id
        s.timestamp = start
        self._mav = mav
        if self.store is None:
            return
        try:
            self._persist(start + PERSIST_HEADROOM)
        except OSError as exc:
            raise SigningError(f"signing timestamp file {self.store.path}: {exc}") from None

    def before_send(self) -> None:
        """Raise the timestamp to the wall clock; persist it if a period has passed."""
        mav = self._mav
        if mav is None:
            return
        mav.signing.timestamp = max(mav.signing.timestamp, wall_timestamp(self._wall()))
        if self.store is not None and self._clock() >= self._next_persist_s:
            try:
                self._persist(mav.signing.timestamp + PERSIST_HEADROOM)
                self._failing = False
            except OSError as exc:  # keep flying; try again next period
                self._next_persist_s = self._clock() + PERSIST_PERIOD_S
                if not self._failing:
                    self._log(f"signing timestamp file {self.store.path}: {exc}")
                self._failing = True

    def close(self) -> None:
        """Persist the exact timestamp (the next one unused).  Idempotent; a failed write is
        logged (the last periodic value, ahead of it, stays)."""
        if self._mav is not None and self.store is not None:
            try:
                self._persist(self._mav.signing.timestamp)
            except OSError as exc:
                self._log(f"signing timestamp file {self.store.path}: {exc}")
        self._mav = None

    def _persist(self, value: int) -> None:
        if self.store is None:
            return
        self.store.save(value)
        self.persisted = value
        self._next_persist_s = self._clock() + PERSIST_PERIOD_S
