"""MAVLink 2 message signing: key files, persisted timestamps and a parser that checks signatures.

Why each piece exists (issue 14):

* **Key file** (:func:`keygen`, :func:`load_key`): 32 random bytes, mode 0600, never overwritten;
  a key that group or others can read is refused in one line (anyone who reads it can command
  the vehicle).
* **Timestamps** (:class:`TimestampStore`): MAVLink's replay defence is a 48-bit timestamp
  (10 us units since 2015-01-01) that must grow on every stream.  A process that restarted with
  an older timestamp would have its own frames refused as replays, and a receiver that forgot
  what it had seen would accept a recording again.  The store keeps the largest timestamp used
  or seen in a small file next to the key (atomic write, at most every
  :data:`SAVE_EVERY_S` wall seconds and at close); a new session starts at least
  :data:`RESTART_MARGIN` (60 s, like ArduPilot's ``load_signing_key``) past it.
* **Parser** (:class:`SigningParser`): pymavlink's ``check_signature`` records a stream's
  timestamp *before* comparing the signature, so one forged frame with a huge timestamp locks
  the genuine sender out of its own stream.  The subclass checks the signature first (as
  MAVLink's C ``mavlink_signature_check`` does) and, after a restart, accepts a new stream only
  with a timestamp past what the store had recorded (:attr:`SigningState.floor`): a frame
  recorded before the restart is never accepted again.

Unsigned frames are refused except the ids given in ``allow_unsigned`` (ArduPilot accepts
``RADIO_STATUS`` and ``RADIO`` unsigned from SiK radios, ``GCS_Signing.cpp``); refused and
wrongly signed frames come out of the parser as ``BAD_DATA`` ("Invalid signature") and are
counted by :func:`signature_failure`.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import stat
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = [
    "KEY_BYTES",
    "RESTART_MARGIN",
    "SigningConfig",
    "SigningError",
    "SigningParser",
    "TimestampStore",
    "keygen",
    "link_security",
    "load_key",
    "frame_kind",
    "signature_failure",
    "signing_timestamp",
]

#: Length of a MAVLink 2 signing key.
KEY_BYTES = 32
#: 2015-01-01T00:00:00Z, the epoch of MAVLink signing timestamps (UNIX seconds).
EPOCH_2015_UNIX_S = 1420070400
#: Signing timestamp units per second (10 us).
UNITS_PER_S = 100_000
#: A new session starts this many units (60 s) past the last persisted timestamp.
RESTART_MARGIN = 60 * UNITS_PER_S
#: The timestamp file is rewritten at most this often (wall seconds), and at close.
SAVE_EVERY_S = 5.0
#: Messages a vehicle accepts unsigned (SiK radios do not sign; ArduPilot's accept list).
RADIO_IDS = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, mavlink2.MAVLINK_MSG_ID_RADIO})
_MAX_TIMESTAMP = (1 << 48) - 1


class SigningError(ValueError):
    """A key file or its timestamp file is unusable (the message names the file and why)."""


def signing_timestamp(unix_s: float) -> int:
    """The MAVLink signing timestamp of a UNIX time (10 us units since 2015-01-01).

    Examples
    --------
    >>> signing_timestamp(1420070401.5)
    150000
    """
    return max(0, int(round((unix_s - EPOCH_2015_UNIX_S) * UNITS_PER_S)))


def keygen(path: str | os.PathLike[str]) -> Path:
    """Write a new 32-byte random key to ``path`` with mode 0600; refuse to overwrite.

    Raises
    ------
    SigningError
        If the file exists or cannot be created.
    """
    target = Path(path)
    try:
        fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningError(f"{target}: exists; refusing to overwrite a signing key (remove it first)") from None
    except OSError as exc:
        raise SigningError(f"{target}: cannot create the key file: {exc.strerror}") from None
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        os.write(fd, secrets.token_bytes(KEY_BYTES))
    finally:
        os.close(fd)
    return target


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in ``path``, refused if group or others may read or write it.

    Raises
    ------
    SigningError
        Naming the file: missing, not a regular file, readable by group/other, not 32 bytes.
    """
    source = Path(path)
    try:
        info = source.stat()
    except FileNotFoundError:
        raise SigningError(f"{source}: no such key file (create one with `mts-gcs keygen {source}`)") from None
    except OSError as exc:
        raise SigningError(f"{source}: cannot read the key file: {exc.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise SigningError(f"{source}: expected a regular key file")
    if info.st_mode & 0o077:
        raise SigningError(
            f"{source}: permissions {stat.S_IMODE(info.st_mode):04o} let group/others read the key; "
            f"expected 0600 (chmod 600 {source})"
        )
    data = source.read_bytes()
    if len(data) != KEY_BYTES:
        raise SigningError(f"{source}: expected a {KEY_BYTES}-byte key, got {len(data)} bytes")
    return data


@dataclass
class TimestampStore:
    """The largest signing timestamp used or seen with one key, kept in ``KEY.timestamp``.

    Shared by every link of a process that uses the key; :meth:`note` is cheap and writes at
    most every :data:`SAVE_EVERY_S` wall seconds (atomically: a crash leaves the old or the
    new number, never half a file).
    """

    path: Path
    _value: int = 0
    _saved: int = -1
    _saved_at_s: float = -1e18

    @classmethod
    def next_to(cls, key_path: str | os.PathLike[str]) -> TimestampStore:
        """The store of the key at ``key_path`` (``KEY.timestamp``), loaded."""
        store = cls(Path(str(key_path) + ".timestamp"))
        store._value = store._saved = store.read()
        return store

    def read(self) -> int:
        """The timestamp on disk (0 when there is none yet).

        Raises
        ------
        SigningError
            If the file exists but does not hold ``{"timestamp": int}``.
        """
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return 0
        except (OSError, ValueError) as exc:
            raise SigningError(f"{self.path}: expected {{\"timestamp\": N}}, cannot read it: {exc}") from None
        value = data.get("timestamp") if isinstance(data, dict) else None
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= _MAX_TIMESTAMP:
            raise SigningError(f"{self.path}: timestamp: expected an int in [0, 2^48), got {value!r}")
        return value

    @property
    def value(self) -> int:
        """Largest timestamp noted so far."""
        return self._value

    def note(self, timestamp: int, *, force: bool = False) -> None:
        """Remember ``timestamp``; write the file when due (or ``force``) and it grew."""
        self._value = max(self._value, int(timestamp))
        now = time.monotonic()
        if self._value > self._saved and (force or now - self._saved_at_s >= SAVE_EVERY_S):
            self._write(max(self._value, self.read()))
            self._saved_at_s = now

    def _write(self, value: int) -> None:
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, (json.dumps({"timestamp": value}) + "\n").encode())
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, self.path)
        self._saved = value


class SigningState(mavlink2.MAVLinkSigning):  # type: ignore[misc]
    """pymavlink's signing state plus the restart floor (see :class:`SigningParser`)."""

    def __init__(self, floor: int = 0) -> None:
        super().__init__()
        self.floor = floor


@dataclass
class SigningConfig:
    """One key and its timestamp store; hands each link its own signing state and link id.

    Parameters
    ----------
    key : bytes
        The 32-byte secret.
    store : TimestampStore or None
        Where timestamps persist (``None``: not persisted, tests only).
    allow_unsigned : frozenset of int
        Message ids accepted unsigned (none for a GCS; :data:`RADIO_IDS` for a vehicle).
    """

    key: bytes
    store: TimestampStore | None = None
    allow_unsigned: frozenset[int] = frozenset()
    _next_link_id: int = 0
    _floor: int | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes | bytearray) or len(self.key) != KEY_BYTES:
            raise SigningError(f"signing key: expected {KEY_BYTES} bytes")

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], allow_unsigned: frozenset[int] = frozenset()) -> SigningConfig:
        """Load ``path`` (:func:`load_key`) and its timestamp file."""
        return cls(load_key(path), TimestampStore.next_to(path), allow_unsigned)

    def new_state(self, link_id: int | None = None, unix_s: float | None = None) -> SigningState:
        """A fresh signing state for one link: signs outgoing, starts past any persisted timestamp."""
        if link_id is None:
            link_id = self._next_link_id
            self._next_link_id = (self._next_link_id + 1) % 256
        if self._floor is None:
            self._floor = self.store.value if self.store is not None else 0
        state = SigningState(floor=self._floor)
        state.secret_key = bytes(self.key)
        state.link_id = int(link_id)
        state.sign_outgoing = True
        state.timestamp = max(signing_timestamp(time.time() if unix_s is None else unix_s),
                              self._floor + RESTART_MARGIN if self._floor else 0)  # fmt: skip
        allowed = self.allow_unsigned
        state.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed
        return state

    def note(self, state: mavlink2.MAVLinkSigning, *, force: bool = False) -> None:
        """Persist ``state``'s timestamp (when due, or ``force``)."""
        if self.store is not None:
            self.store.note(state.timestamp, force=force)


class SigningParser(mavlink2.MAVLink):  # type: ignore[misc]
    """A robust pymavlink parser whose signature check cannot be poisoned (module docstring)."""

    def __init__(self, signing: mavlink2.MAVLinkSigning | None = None) -> None:
        super().__init__(None)
        self.robust_parsing = True
        if signing is not None:
            self.signing = signing

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        """MAVLink's C order: signature first, then the stream's timestamp (never poisoned)."""
        signing = self.signing
        digest = hashlib.sha256(bytes(signing.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        link_id = msgbuf[-13]
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        key = (link_id, srcSystem, srcComponent)
        last = signing.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:
                return False  # replay or reorder on a known stream
        elif timestamp + 6000 * 1000 < signing.timestamp or timestamp <= getattr(signing, "floor", 0):
            return False  # a new stream more than a minute old, or older than what was seen before a restart
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


def signature_failure(msg: Any) -> str | None:
    """``"unsigned"`` or ``"bad_signature"`` for a ``BAD_DATA`` a signing parser produced, else ``None``."""
    if msg.get_type() != "BAD_DATA" or "signature" not in str(getattr(msg, "reason", "")):
        return None
    data = bytes(getattr(msg, "data", b""))
    signed = len(data) > 2 and data[0] == mavlink2.PROTOCOL_MARKER_V2 and bool(data[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
    return "bad_signature" if signed else "unsigned"


def frame_kind(msg: Any) -> str:
    """What a parsed frame is to a receiver: ``"ok"``, ``"unsigned"``, ``"bad_signature"``, or ``"broken"``.

    ``"broken"``: a ``BAD_DATA`` that is not about a signature (bad CRC, garbage) or a
    ``MAVLink_unknown`` (an unknown message id, returned by pymavlink before its CRC is checked).
    Neither side (GCS links, the stub) lets anything but ``"ok"`` count as traffic.
    """
    if msg.get_type() == "BAD_DATA":
        return signature_failure(msg) or "broken"
    if isinstance(msg, mavlink2.MAVLink_unknown):
        return "broken"
    return "ok"


def link_security(links: Sequence[Any]) -> dict[str, dict[str, Any]]:
    """Per link: signed or not and the frames dropped (wrong address/system, unsigned, bad signature, broken)."""
    out: dict[str, dict[str, Any]] = {}
    for link in links:
        s = link.stats
        out[link.name] = {"signed": bool(link.signed), "foreign": s.foreign, "unsigned": s.unsigned,
                          "bad_signature": s.bad_signature, "bad_packets": s.bad_packets}  # fmt: skip
    return out
