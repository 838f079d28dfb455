"""The coordination record (16 bytes on the wire) and the receiver's neighbour table.

Each vehicle broadcasts one small number to its neighbours: its virtual target's path
parameter (the coordination state of chapter 6), with a sequence number and the sim time
at which it was sampled. This module is the one place that converts that record to and
from bytes, and the place where a receiver decides whether a record is still worth using.

Wire layout (version 1)
-----------------------
Fixed, little-endian, no padding, 16 bytes (``struct`` format ``<BBHIfeH``)::

    offset size type     field    meaning
    0      1    uint8    version  record layout version, 1
    1      1    uint8    sender   MAVLink system id of the sender, 1..250
    2      2    uint16   seq      per-sender sequence number, wraps 65535 -> 0
    4      4    uint32   t_ms     sender's sim time when the value was sampled, ms
                                  (0 .. 2**32-1 ms = 49.7 days)
    8      4    float32  value    coordination value: the virtual target's path
                                  parameter (IEEE 754 binary32)
    12     2    float16  aux      auxiliary value, e.g. the parameter's rate
                                  (IEEE 754 binary16)
    14     2    uint16   crc      CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not
                                  reflected, no final xor) over bytes 0..13

16 bytes is 128 bits: 1.6 s of air time at the WHOI Micromodem FSK rate (80 bit/s) and
half of its 32-byte frame. One record every 2 s is 8 bytes/s per vehicle.

Precision and what it costs
---------------------------
- ``value`` is float32 because a path parameter has no fixed unit or scale (metres of
  arc length on a pipeline, a dimensionless parameter on a circle): a float keeps the
  same *relative* precision everywhere, 2**-24 = 6e-8. The absolute rounding error is
  at most half an ulp: 3.1e-5 below 1024, 4.9e-4 (about 0.5 mm of arc length) below
  1.6e4, 3.9e-3 below 1.3e5 and 0.031 below 1.0e6. So a fleet 10 km along a pipeline
  parameterized by arc length agrees to about 1 mm through the link, well below the
  0.01 (normalized) and 0.1 m figures the coordination tests ask for; a 1000 km
  mission would see about 3 cm. A coordination law that needs more should exchange a
  wrapped or relative parameter (e.g. the offset from a common reference).
- ``aux`` is float16 (11 significant bits, relative error <= 4.9e-4, |aux| <= 65504,
  normal below 6.1e-5): enough for a rate (a 1 m/s rate is carried to 0.5 mm/s), not for
  a cumulative quantity. Put cumulative quantities in ``value``. :func:`encode` refuses
  an ``aux`` that float16 cannot hold instead of sending infinity.
- ``t_ms``: 1 ms resolution (acoustic latencies are of the order of 1 s). :meth:`CoordRecord.at`
  rounds seconds to the nearest ms.
- ``seq`` wraps; ordering uses serial-number arithmetic (RFC 1982) over a half range of
  32768 records (9 h at one record per second), see :func:`seq_newer`.

Why a CRC
---------
The acoustic modem checks its own frames, but the record also crosses gateways and
zenoh, and a receiver hearing a shared medium sees other fleets' and other protocols'
payloads. The 2-byte CRC makes a garbled or foreign 16-byte payload decode as an error
instead of as a plausible number (a random 16 bytes passes with probability 2**-16
after also passing the version and sender checks). CRC-16/CCITT-FALSE detects every
error burst up to 16 bits and every pattern of up to 3 flipped bits in 128 bits. The
price is the 2 bytes that would have made ``aux`` float32.

Receiver side
-------------
:class:`NeighbourTable` keeps the last accepted record per neighbour, drops duplicate,
reordered (older seq) and stale (not newer in time, or older than ``max_age_s``)
records, counts every drop by cause, extrapolates neighbours' values at a common
reference rate (:meth:`NeighbourTable.predict`) and says how long the table has been
silent (:meth:`NeighbourTable.silent_for`).
"""
from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass


# The onboard half of the protocol (what a receiver keeps of its neighbours) lives with the
# vehicle's software; it is part of this module's public interface too.
from autopilot.neighbours import (SENDER_MAX, SENDER_MIN, Admission, NeighbourEntry,
                                  NeighbourTable, next_seq, seq_newer)

__all__ = [
    "VERSION",
    "RECORD_SIZE",
    "SENDER_MIN",
    "SENDER_MAX",
    "SEQ_MODULUS",
    "T_MS_MAX",
    "AUX_MAX",
    "clip_aux",
    "RecordError",
    "CoordRecord",
    "encode",
    "decode",
    "quantize",
    "crc16",
    "seq_newer",
    "next_seq",
    "Admission",
    "NeighbourEntry",
    "NeighbourTable",
]

VERSION = 1
"""Layout version written in byte 0."""
RECORD_SIZE = 16
"""Encoded size in bytes."""
SEQ_MODULUS = 1 << 16
T_MS_MAX = (1 << 32) - 1
AUX_MAX = 65504.0
"""Largest finite float16."""

_BODY = struct.Struct("<BBHIfe")  # bytes 0..13
_CRC = struct.Struct("<H")  # bytes 14..15
_FULL = struct.Struct("<BBHIfeH")
assert _FULL.size == RECORD_SIZE and _BODY.size == RECORD_SIZE - 2


class RecordError(ValueError):
    """A coordination record that cannot be encoded or that decodes as invalid."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF; check("123456789") = 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True, slots=True)
class CoordRecord:
    """One coordination message, as the application sees it.

    Attributes
    ----------
    sender : int
        MAVLink system id of the sending vehicle, 1..250.
    seq : int
        Sequence number, 0..65535 (the sender increments it per record, wrapping; see
        :func:`next_seq`).
    t_ms : int
        Sender's sim time at which ``value`` was sampled, integer ms, 0..2**32-1.
    value : float
        Coordination value: the virtual target's path parameter (path units). Carried
        as float32.
    aux : float
        Auxiliary value, e.g. the parameter's rate (path units per s). Carried as
        float16: |aux| <= 65504.

    Raises
    ------
    RecordError
        From construction, naming the field, when a field is out of range or not
        finite.
    """

    sender: int
    seq: int
    t_ms: int
    value: float
    aux: float = 0.0

    def __post_init__(self) -> None:
        _check_int("sender", self.sender, SENDER_MIN, SENDER_MAX)
        _check_int("seq", self.seq, 0, SEQ_MODULUS - 1)
        _check_int("t_ms", self.t_ms, 0, T_MS_MAX)
        _check_finite("value", self.value)
        _check_finite("aux", self.aux)
        if abs(self.aux) > AUX_MAX:
            raise RecordError(
                f"aux = {self.aux!r}: expected |aux| <= {AUX_MAX} (float16 on the wire); "
                "put large or cumulative quantities in value")

    @classmethod
    def at(cls, sender: int, seq: int, t_s: float, value: float, aux: float = 0.0) -> "CoordRecord":
        """Build a record from a sim time in seconds (rounded to the nearest ms)."""
        if not (isinstance(t_s, (int, float)) and math.isfinite(t_s)):
            raise RecordError(f"t_s = {t_s!r}: expected a finite time in s")
        return cls(sender, seq % SEQ_MODULUS if isinstance(seq, int) else seq,
                   int(round(t_s * 1000.0)), float(value), float(aux))

    @property
    def t_s(self) -> float:
        """Sim time of the sample in s."""
        return self.t_ms * 1e-3


def _check_int(name: str, v: object, lo: int, hi: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise RecordError(f"{name} = {v!r}: expected an integer in {lo}..{hi}")


def _check_finite(name: str, v: object) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RecordError(f"{name} = {v!r}: expected a finite number")


def encode(rec: CoordRecord) -> bytes:
    """Encode ``rec`` into its 16-byte wire form (layout in the module docstring).

    Raises
    ------
    RecordError
        When ``value`` exceeds the float32 range (|value| > 3.4e38).
    """
    try:
        body = _BODY.pack(VERSION, rec.sender, rec.seq, rec.t_ms, rec.value, rec.aux)
    except (OverflowError, struct.error) as exc:
        raise RecordError(f"cannot encode {rec!r}: {exc}") from None
    return body + _CRC.pack(binascii.crc_hqx(body, 0xFFFF))


def decode(data: bytes | bytearray | memoryview) -> CoordRecord:
    """Decode a 16-byte wire record.

    Checks, in this order: length, version, CRC, sender id, finiteness of value and aux.

    Raises
    ------
    RecordError
        With a message naming what is wrong: wrong length, unknown version, bad CRC
        (expected vs found), sender outside 1..250, non-finite value or aux.
    """
    n = len(data)
    if n != RECORD_SIZE:
        raise RecordError(f"record is {n} bytes: expected exactly {RECORD_SIZE}")
    data = bytes(data)
    if data[0] != VERSION:
        raise RecordError(f"unknown record version {data[0]}: this decoder reads version {VERSION}")
    body = data[:14]
    want = binascii.crc_hqx(body, 0xFFFF)
    (got,) = _CRC.unpack_from(data, 14)
    if got != want:
        raise RecordError(f"bad CRC: record carries 0x{got:04x}, bytes 0..13 give 0x{want:04x}")
    _, sender, seq, t_ms, value, aux = _BODY.unpack(body)
    if not SENDER_MIN <= sender <= SENDER_MAX:
        raise RecordError(f"bad sender id {sender}: expected {SENDER_MIN}..{SENDER_MAX}")
    if not math.isfinite(value):
        raise RecordError(f"non-finite value {value!r} from sender {sender}")
    if not math.isfinite(aux):
        raise RecordError(f"non-finite aux {aux!r} from sender {sender}")
    return CoordRecord(sender, seq, t_ms, value, aux)


def quantize(rec: CoordRecord) -> CoordRecord:
    """What the receiver will see: ``decode(encode(rec))`` (value to float32, aux to float16)."""
    return decode(encode(rec))


def clip_aux(a: float) -> float:
    """An auxiliary value brought into the record's float16 range (non-finite -> 0)."""
    if not math.isfinite(a):
        return 0.0
    return max(-AUX_MAX, min(AUX_MAX, a))
