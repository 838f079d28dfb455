"""The neighbour table a vehicle keeps of its neighbours' coordination records (thesis ch. 6).

What a vehicle knows of its neighbours is the last record it accepted from each: the
neighbour's coordination value (its virtual target's path parameter), the sender's sim
time of the sample, its sequence number. This module is the onboard half of the
coordination protocol; the 16-byte wire layout is :mod:`comms.coordination`, which encodes
and decodes the records this table admits (any object with ``sender``, ``seq``, ``t_ms``,
``value`` and ``aux``).

:class:`NeighbourTable` keeps the last accepted record per neighbour, drops duplicate,
reordered (older seq) and stale (not newer in time, or older than ``max_age_s``)
records, counts every drop by cause, extrapolates neighbours' values at a common
reference rate (:meth:`NeighbourTable.predict`) and says how long the table has been
silent (:meth:`NeighbourTable.silent_for`).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

__all__ = [
    "SENDER_MIN",
    "SENDER_MAX",
    "seq_newer",
    "next_seq",
    "Admission",
    "NeighbourEntry",
    "NeighbourTable",
    "Plausibility",
    "RecordScreen",
]

SENDER_MIN = 1
SENDER_MAX = 250
"""Valid vehicle ids (MAVLink system ids; 0 is broadcast, 251..255 are reserved for GCSs)."""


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
    FUTURE = "future"
    """Sent (its sim time) later than the receiver's clock plus the link's bound."""
    SEQ_JUMP = "seq_jump"
    """Its seq is further ahead of the sender's last one than the sender can have sent in
    the time between them."""
    VALUE_JUMP = "value_jump"
    """Its value moved further from the sender's last one than the sender can move in the
    time between them."""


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


@dataclass(frozen=True, slots=True)
class Plausibility:
    """What a sender can physically have sent: the bounds of :class:`RecordScreen`.

    Attributes
    ----------
    max_ahead_s : float
        How far a record's sim time may be ahead of the receiver's clock (s): the fleet's
        clock tolerance plus the link's delay bound (inf: not checked).
    record_period_s : float or None
        The senders' record period (s): between two records ``dt`` apart a sender's seq
        advances by about ``dt / period``; more than ``1.5 dt / period + 32`` is a
        ``SEQ_JUMP`` (a restarted vehicle restarts its seq at ``t / period + 16``,
        :func:`autopilot.coordinated.start`, which stays inside). None: not checked.
    max_rate : callable or None
        ``max_rate(value)``: the fastest the coordination value can move at ``value``
        (per s); a record further than ``max_rate * (dt + slack_s)`` from the sender's
        last is a ``VALUE_JUMP``. None: not checked.
    slack_s : float
        Seconds of ``max_rate`` allowed on top of ``dt``.
    """

    max_ahead_s: float = math.inf
    record_period_s: float | None = None
    max_rate: Any = None
    slack_s: float = 0.0


class RecordScreen:
    """Per-sender plausibility of coordination records (issue of forged or corrupted
    records that pass the CRC): a record is checked against the last one that passed from
    the same sender.

    A record that fails becomes the sender's *candidate*; when the sender's next record is
    consistent with the candidate but not with the last accepted one, the sender is
    re-based on the candidate series (a restart or a clock step the bounds did not
    foresee costs one record; a lone forgery costs nothing, since the sender's next true
    record is consistent with its previous one and clears the candidate).
    """

    __slots__ = ("bounds", "_last", "_cand", "rebased")

    def __init__(self, bounds: Plausibility) -> None:
        self.bounds = bounds
        self._last: dict[int, tuple[int, float, float]] = {}     # sender -> (seq, t_s, value)
        self._cand: dict[int, tuple[int, float, float]] = {}
        self.rebased = 0

    def _verdict(self, ref: tuple[int, float, float], seq: int, t_s: float, value: float
                 ) -> Admission | None:
        b = self.bounds
        seq0, t0, v0 = ref
        dt = t_s - t0
        if dt <= 0.0:
            return None                 # ordering is the table's (STALE / REORDERED)
        if b.record_period_s:
            gap = (seq - seq0) & 0xFFFF
            if gap > 1.5 * dt / b.record_period_s + 32:
                return Admission.SEQ_JUMP
        if b.max_rate is not None:
            if not abs(value - v0) <= b.max_rate(v0) * (dt + b.slack_s):
                return Admission.VALUE_JUMP
        return None

    def check(self, sender: int, seq: int, t_s: float, value: float,
              t_now: float | None = None) -> Admission | None:
        """None when the record is plausible (and remembered as the sender's last);
        otherwise why not (FUTURE, STALE: not after the sender's last plausible one,
        SEQ_JUMP or VALUE_JUMP)."""
        if t_now is not None and t_s - t_now > self.bounds.max_ahead_s:
            return Admission.FUTURE
        if not math.isfinite(value):
            return Admission.VALUE_JUMP
        ref = self._last.get(sender)
        rec = (seq, t_s, value)
        if ref is None:
            self._last[sender] = rec
            return None
        if t_s <= ref[1]:
            return Admission.STALE      # not after the sender's last plausible record
        why = self._verdict(ref, seq, t_s, value)
        if why is None:
            self._cand.pop(sender, None)
            self._last[sender] = rec
            return None
        cand = self._cand.get(sender)
        if cand is not None and self._verdict(cand, seq, t_s, value) is None \
                and t_s > cand[1]:
            self._last[sender] = rec
            self._cand.pop(sender, None)
            self.rebased += 1
            return None
        self._cand[sender] = rec
        return why

    def forget(self, sender: int) -> None:
        self._last.pop(sender, None)
        self._cand.pop(sender, None)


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
    plausibility : Plausibility, optional
        Bounds on what a sender can have sent (:class:`RecordScreen`): records outside
        are dropped as ``FUTURE``, ``SEQ_JUMP`` or ``VALUE_JUMP``. Default: none.

    Notes
    -----
    Ordering per sender: a record is accepted only when its seq is newer
    (:func:`seq_newer`) **and** its sim time is newer than the last accepted one's.
    Older seq gives ``REORDERED``, equal seq ``DUPLICATE``, newer seq with a time that is
    not newer ``STALE``. One consequence: after more than 32767 consecutive lost records
    (9 h at 1 Hz) a sender's records look older; :meth:`forget` resets a neighbour.
    """

    __slots__ = ("own_id", "_neighbours", "max_age_s", "_entries", "_counts", "_last_heard",
                 "_screen")

    def __init__(self, own_id: int, neighbours: Iterable[int] | None = None,
                 max_age_s: float = math.inf, plausibility: Plausibility | None = None
                 ) -> None:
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
        self._screen = RecordScreen(plausibility) if plausibility is not None else None

    @property
    def neighbours(self) -> frozenset[int] | None:
        """The declared neighbour set, or None (anyone but own_id)."""
        return self._neighbours

    def update(self, rec: Any, t_recv: float | None = None) -> Admission:
        """Offer a decoded record; return what was done with it (and count it).

        Parameters
        ----------
        rec : comms.coordination.CoordRecord
            A decoded record (``sender``, ``seq``, ``t_ms``, ``value``, ``aux``).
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
        if self._screen is not None:
            why = self._screen.check(j, rec.seq, t_s, rec.value, t_recv)
            if why is not None:
                return self._count(why)
        if old is not None:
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
        if self._screen is not None:
            self._screen.forget(sender)
        self._last_heard = max((e.t_heard for e in self._entries.values()), default=-math.inf)


def _check_int_value(name: str, v: object, lo: int, hi: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{name}: {v!r}: expected an integer in {lo}..{hi}")
