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
import enum
import math
import struct
from dataclasses import dataclass
from typing import Iterable, Mapping

__all__ = [
    "VERSION",
    "RECORD_SIZE",
    "SENDER_MIN",
    "SENDER_MAX",
    "SEQ_MODULUS",
    "T_MS_MAX",
    "AUX_MAX",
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
SENDER_MIN = 1
SENDER_MAX = 250
"""Valid sender ids (MAVLink system ids; 0 is broadcast, 251..255 are reserved for GCSs)."""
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


def seq_newer(a: int, b: int) -> bool:
    """True when sequence number ``a`` is newer than ``b`` (RFC 1982, 16 bits).

    ``a`` is newer when ``0 < (a - b) mod 65536 < 32768``; equal numbers are not newer,
    and a difference of exactly 32768 is treated as older (ambiguous).
    """
    d = (a - b) & 0xFFFF
    return 0 < d < 0x8000


def next_seq(seq: int) -> int:
    """The sequence number after ``seq`` (wraps 65535 -> 0)."""
    return (seq + 1) & 0xFFFF


class Admission(enum.Enum):
    """What :meth:`NeighbourTable.update` did with a record."""

    ACCEPTED = "accepted"
    DUPLICATE = "duplicate"
    """Same seq as the last accepted record of that sender."""
    REORDERED = "reordered"
    """Older seq than the last accepted record: overtaken in the channel."""
    STALE = "stale"
    """Newer seq but not newer sim time (inconsistent sender clock), or older than max_age_s."""
    OWN = "own"
    """The receiver's own id (an echo or an id clash)."""
    UNKNOWN_SENDER = "unknown_sender"
    """Not one of the declared neighbours."""


@dataclass(frozen=True, slots=True)
class NeighbourEntry:
    """The last accepted record of one neighbour.

    Attributes
    ----------
    sender : int
        Neighbour id.
    value, aux : float
        As received (float32 / float16 precision).
    t_s : float
        Sender's sim time of the sample, s.
    seq : int
        Its sequence number.
    t_heard : float
        Receiver's time at which it was accepted, s (equal to ``t_s`` when the caller
        gave no receive time).
    accepted : int
        Records accepted from this neighbour so far.
    missed : int
        Sequence numbers skipped between accepted records (lost, or still in flight and
        then dropped as reordered when they arrive).
    """

    sender: int
    value: float
    aux: float
    t_s: float
    seq: int
    t_heard: float
    accepted: int
    missed: int


class NeighbourTable:
    """Last accepted value per neighbour, with drop counting, prediction and silence.

    Parameters
    ----------
    own_id : int
        The receiving vehicle's id; records carrying it are dropped as ``OWN``.
    neighbours : iterable of int, optional
        The neighbour set N_i of the communication graph. When given, records from
        anyone else are dropped as ``UNKNOWN_SENDER``; when omitted, any sender other
        than ``own_id`` is a neighbour.
    max_age_s : float
        A record whose age at reception (``t_recv - rec.t_s``) exceeds this is dropped as
        ``STALE``. Default: no age limit.

    Notes
    -----
    Ordering per sender: a record is accepted only when its seq is newer
    (:func:`seq_newer`) **and** its sim time is newer than the last accepted one's.
    Older seq gives ``REORDERED``, equal seq ``DUPLICATE``, newer seq with a time that is
    not newer ``STALE``. One consequence: after more than 32767 consecutive lost records
    (9 h at 1 Hz) a sender's records look older; :meth:`forget` resets a neighbour.
    """

    __slots__ = ("own_id", "_neighbours", "max_age_s", "_entries", "_counts", "_last_heard")

    def __init__(self, own_id: int, neighbours: Iterable[int] | None = None,
                 max_age_s: float = math.inf) -> None:
        _check_int_value("own_id", own_id, SENDER_MIN, SENDER_MAX)
        if not (isinstance(max_age_s, (int, float)) and max_age_s > 0 and not math.isnan(max_age_s)):
            raise ValueError(f"max_age_s = {max_age_s!r}: expected a positive time in s (inf for none)")
        self.own_id = own_id
        if neighbours is None:
            self._neighbours: frozenset[int] | None = None
        else:
            nb = frozenset(neighbours)
            for j in nb:
                _check_int_value("neighbours", j, SENDER_MIN, SENDER_MAX)
            if own_id in nb:
                raise ValueError(f"neighbours = {sorted(nb)}: must not contain own_id {own_id}")
            self._neighbours = nb
        self.max_age_s = float(max_age_s)
        self._entries: dict[int, NeighbourEntry] = {}
        self._counts: dict[Admission, int] = {a: 0 for a in Admission}
        self._last_heard = -math.inf

    @property
    def neighbours(self) -> frozenset[int] | None:
        """The declared neighbour set, or None (anyone but own_id)."""
        return self._neighbours

    def update(self, rec: CoordRecord, t_recv: float | None = None) -> Admission:
        """Offer a decoded record; return what was done with it (and count it).

        Parameters
        ----------
        rec : CoordRecord
            A decoded record.
        t_recv : float, optional
            Receiver's time now, s. Used for the age check and for
            :meth:`silent_for`; defaults to the record's own time.
        """
        j = rec.sender
        if j == self.own_id:
            return self._count(Admission.OWN)
        if self._neighbours is not None and j not in self._neighbours:
            return self._count(Admission.UNKNOWN_SENDER)
        t_s = rec.t_ms * 1e-3
        if t_recv is None:
            t_recv = t_s
        elif t_recv - t_s > self.max_age_s:
            return self._count(Admission.STALE)
        old = self._entries.get(j)
        missed = 0
        accepted = 1
        if old is not None:
            if rec.seq == old.seq:
                return self._count(Admission.DUPLICATE)
            if not seq_newer(rec.seq, old.seq):
                return self._count(Admission.REORDERED)
            if t_s <= old.t_s:
                return self._count(Admission.STALE)
            missed = old.missed + ((rec.seq - old.seq) & 0xFFFF) - 1
            accepted = old.accepted + 1
        self._entries[j] = NeighbourEntry(j, rec.value, rec.aux, t_s, rec.seq, t_recv,
                                          accepted, missed)
        if t_recv > self._last_heard:
            self._last_heard = t_recv
        return self._count(Admission.ACCEPTED)

    def _count(self, a: Admission) -> Admission:
        self._counts[a] += 1
        return a

    @property
    def counts(self) -> dict[Admission, int]:
        """Records seen per outcome (a copy)."""
        return dict(self._counts)

    @property
    def dropped(self) -> int:
        """Records dropped, all causes."""
        return sum(n for a, n in self._counts.items() if a is not Admission.ACCEPTED)

    def entry(self, sender: int) -> NeighbourEntry | None:
        """Last accepted record of ``sender``, or None if never heard."""
        return self._entries.get(sender)

    def ids(self) -> list[int]:
        """Neighbours heard at least once, sorted."""
        return sorted(self._entries)

    def __contains__(self, sender: object) -> bool:
        return sender in self._entries

    def __len__(self) -> int:
        return len(self._entries)

    def values(self) -> dict[int, float]:
        """Last received value per heard neighbour (no extrapolation)."""
        return {j: e.value for j, e in self._entries.items()}

    def predict(self, t: float, rate: float | Mapping[int, float],
                max_age_s: float = math.inf) -> dict[int, float]:
        """Neighbours' values extrapolated to time ``t`` at a common reference rate.

        ``value_j + rate_j * (t - t_s_j)``, with ``t_s_j`` the sender's sim time of the
        sample (so transport delay is compensated too).

        Parameters
        ----------
        t : float
            Time to predict at, s (the receiver's sim time).
        rate : float or mapping id -> float
            Reference rate of the coordination value, path units per s: one number for
            the whole fleet, or per neighbour (e.g. when values are normalized per path).
        max_age_s : float
            Leave out neighbours whose last sample is older than this at ``t``.

        Returns
        -------
        dict
            id -> predicted value, for every heard neighbour within ``max_age_s``.
        """
        out: dict[int, float] = {}
        per = isinstance(rate, Mapping)
        for j, e in self._entries.items():
            dt = t - e.t_s
            if dt > max_age_s:
                continue
            out[j] = e.value + (rate[j] if per else rate) * dt
        return out

    def predict_one(self, sender: int, t: float, rate: float) -> float:
        """One neighbour's value extrapolated to ``t`` (KeyError naming it if never heard)."""
        e = self._entries.get(sender)
        if e is None:
            raise KeyError(f"neighbour {sender} has not been heard")
        return e.value + rate * (t - e.t_s)

    def silent_for(self, t: float, sender: int | None = None) -> float:
        """Seconds since any neighbour (or ``sender``) was last heard; inf if never.

        Uses the receive time given to :meth:`update`.
        """
        if sender is None:
            return t - self._last_heard
        e = self._entries.get(sender)
        return math.inf if e is None else t - e.t_heard

    def forget(self, sender: int) -> None:
        """Drop what is known of ``sender`` (e.g. after it restarted its sequence)."""
        self._entries.pop(sender, None)
        self._last_heard = max((e.t_heard for e in self._entries.values()), default=-math.inf)


def _check_int_value(name: str, v: object, lo: int, hi: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{name}: {v!r}: expected an integer in {lo}..{hi}")
