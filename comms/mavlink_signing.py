"""MAVLink 2 message signing for the vehicle endpoint: key files, verification, replay refusal.

Signing (https://mavlink.io/en/guide/message_signing.html) appends 13 bytes to a MAVLink 2
frame: ``link_id`` (1), a 48-bit ``timestamp`` in units of 10 us since 2015-01-01 00:00
UTC (6) and the first 6 bytes of ``SHA-256(secret_key + frame_without_the_6_signature_bytes)``.

Verification here (:meth:`SigningState.check`) is our own, not pymavlink's, for two
reasons that are tested:

* replay within a stream: a *stream* is ``(link_id, system id, component id)``; a frame
  whose timestamp is not strictly greater than the last accepted one of its stream is a
  replay. pymavlink releases before the fix of ArduPilot/pymavlink#961 (PR #1087, 2025)
  recorded a stream's timestamp only on its first packet, so every later packet was
  compared with the first one and a captured frame could be replayed at will;
* poisoning: pymavlink 2.4.50 records the timestamp *before* checking the signature, so
  one forged frame with a far-future timestamp makes every genuine frame of that stream
  look like a replay. Here the signature is checked first and the stream table only
  changes on a valid signature.

The stream table is shared by every peer of the endpoint (a frame captured from one
address and replayed from another is still a replay). A new stream is accepted only when
its timestamp is at most one minute behind the vehicle's signing clock (the spec's rule);
the vehicle's clock is the wall clock, never earlier than the newest accepted timestamp.

Key files (:func:`load_key`): 32 raw bytes; or text holding 64 hexadecimal digits; or any
other text, taken as a passphrase whose SHA-256 is the key (what MAVProxy's
``signing setup PASSPHRASE`` does). Surrounding whitespace of text files is ignored.
"""
from __future__ import annotations

import hashlib
import os
import struct
import time
from enum import Enum
from typing import Callable

__all__ = [
    "SIGNING_EPOCH_UNIX_S",
    "NEW_STREAM_WINDOW",
    "SignatureCheck",
    "SigningState",
    "load_key",
    "key_from_passphrase",
    "signing_timestamp",
]

#: 2015-01-01 00:00:00 UTC as a UNIX time, s.
SIGNING_EPOCH_UNIX_S = 1420070400
#: How far (in 10 us units) a new stream's first timestamp may lag the vehicle's clock.
NEW_STREAM_WINDOW = 60 * 100_000

_IFLAG_SIGNED = 0x01
_SIG_LEN = 13


class SignatureCheck(Enum):
    """Outcome of checking one incoming frame."""

    OK = "ok"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    REPLAY = "replay"
    STALE = "stale timestamp"
    MALFORMED = "malformed"


def signing_timestamp(unix_time_s: float) -> int:
    """A UNIX time (s) as a signing timestamp (10 us units since 2015-01-01)."""
    return max(0, int((unix_time_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase (SHA-256 of its UTF-8 bytes, as MAVProxy does)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: str | os.PathLike) -> bytes:
    """Read a signing key file (see the module docstring for the accepted forms).

    Raises
    ------
    ValueError
        Naming the file, when it is empty or cannot be read.
    """
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise ValueError(f"signing key file {os.fspath(path)!r}: cannot read it ({exc})") from None
    try:
        text = raw.decode("utf-8").strip()
        printable = text.isprintable()
    except UnicodeDecodeError:
        text, printable = "", False
    if len(raw) == 32 and not printable:
        return raw
    if not printable or not text:
        raise ValueError(f"signing key file {os.fspath(path)!r}: expected 32 raw bytes, 64 hex "
                         f"digits or a one-line passphrase, got {len(raw)} bytes")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return key_from_passphrase(text)


class SigningState:
    """Signing for one endpoint: verification of incoming frames, the outgoing clock.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.
    link_id : int
        Link id written into our outgoing signatures (0..255).
    clock : callable
        Wall clock returning UNIX seconds (``time.time``).
    """

    def __init__(self, key: bytes, link_id: int = 0,
                 clock: Callable[[], float] = time.time) -> None:
        if not isinstance(key, (bytes, bytearray)) or len(key) != 32:
            raise ValueError(f"key: expected 32 bytes, got {type(key).__name__} of length "
                             f"{len(key) if hasattr(key, '__len__') else '?'}")
        if not (isinstance(link_id, int) and 0 <= link_id <= 255):
            raise ValueError(f"link_id: expected an integer in 0..255, got {link_id!r}")
        self.key = bytes(key)
        self.link_id = link_id
        self._clock = clock
        self.timestamp = signing_timestamp(clock())
        self.streams: dict[tuple[int, int, int], int] = {}
        self.counts: dict[SignatureCheck, int] = {c: 0 for c in SignatureCheck}

    def now(self) -> int:
        """The vehicle's signing clock (wall clock, never behind the newest accepted)."""
        self.timestamp = max(self.timestamp, signing_timestamp(self._clock()))
        return self.timestamp

    def check(self, frame: bytes | bytearray) -> SignatureCheck:
        """Verify one complete MAVLink 2 frame (header to signature)."""
        result = self._check(frame)
        self.counts[result] += 1
        return result

    def _check(self, frame: bytes | bytearray) -> SignatureCheck:
        if len(frame) < 12 or frame[0] != 0xFD:
            return SignatureCheck.MALFORMED
        if not frame[2] & _IFLAG_SIGNED:
            return SignatureCheck.UNSIGNED
        if len(frame) != 10 + frame[1] + 2 + _SIG_LEN:
            return SignatureCheck.MALFORMED
        digest = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if digest != bytes(frame[-6:]):
            return SignatureCheck.BAD_SIGNATURE
        link_id = frame[-13]
        lo, hi = struct.unpack_from("<IH", frame, len(frame) - 12)
        ts = lo | (hi << 32)
        key = (link_id, frame[5], frame[6])
        last = self.streams.get(key)
        if last is not None:
            if ts <= last:
                return SignatureCheck.REPLAY
        elif ts + NEW_STREAM_WINDOW < self.now():
            return SignatureCheck.STALE
        self.streams[key] = ts
        self.timestamp = max(self.timestamp, ts)
        return SignatureCheck.OK

    def configure_outgoing(self, mav) -> None:
        """Make a pymavlink ``MAVLink`` object sign what it packs with our key and link id."""
        mav.signing.secret_key = self.key
        mav.signing.link_id = self.link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = self.now()

    def refresh_outgoing(self, mav) -> None:
        """Bring the outgoing timestamp up to the wall clock (call before packing)."""
        now = self.now()
        if mav.signing.timestamp < now:
            mav.signing.timestamp = now
        self.timestamp = max(self.timestamp, mav.signing.timestamp)
