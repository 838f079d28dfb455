"""Limits on the work one input may cause at a vehicle's MAVLink endpoint.

:class:`comms.mavlink.VehicleEndpoint` handles input in the gaps of the vehicle's control
loop, so every datagram must cost a bounded amount of processor time and cause a
bounded number of bytes to be sent, whoever sent it. The figures are :class:`LinkLimits`;
the mechanism is a :class:`Bucket` (a token bucket on the wall clock) per sender and one
shared by every sender that is not a ground station; the de-duplication of commands is a
:class:`RecentCommands` (O(1) per command, bounded).

- **Frames per datagram**: at most ``frames_per_datagram`` frames of one datagram are
  parsed and handled; the rest of the datagram is dropped unparsed.
- **Frames per second**: each sender (source address) has a bucket of
  ``frames_per_s`` frames per second (burst ``frames_burst``); every sender that has not
  identified itself as a ground station (a valid HEARTBEAT with ``type = MAV_TYPE_GCS``)
  also draws from one bucket shared by all of them (``shared_frames_per_s``), so that
  many source ports cannot multiply the work, and a ground station keeps its own budget
  whatever the others send. A datagram arriving with an empty bucket is dropped unparsed.
- **Commands per second**: COMMAND_LONG, COMMAND_INT and SET_MODE draw from the
  sender's command bucket (``commands_per_s``); a command over budget is dropped without
  an answer (the ground station retransmits).
- **Reply bytes per second**: direct replies to a sender (acknowledgements, requested
  messages, parameter values, mission protocol) draw from its reply bucket of
  ``reply_bytes_per_s``; a reply over budget is not sent.
- **Reply credit** (anti-amplification, as QUIC's limit on an unvalidated address, RFC
  9000 section 8.1): the direct replies to a sender never exceed ``reply_credit_per_byte``
  times the bytes of the valid frames received from it. Each valid frame earns its bytes
  times that factor (banked up to ``reply_credit_max``); each reply spends its bytes. So
  a request from a forged source address cannot make the vehicle send the forged address
  more than 8 times what the attacker sent, whatever the request: the parameter list of a
  lone PARAM_REQUEST_LIST goes out as the requester's frames (its HEARTBEATs, its
  PARAM_REQUEST_READ of the missing indices) earn the credit. On a signed link (every
  accepted frame validly signed, replays refused) a source address cannot be forged and
  the credit is not applied.
- **Parameter lists**: one PARAM_REQUEST_LIST in progress per sender, paced at
  ``param_values_per_period`` values per control period; a repeated request while its
  list is in progress is a duplicate (ignored).

Everything refused by a limit is counted (``rate_limited`` for input, ``reply_limited``
for replies; both in SYS_STATUS ``errors_comm``; see docs/mavlink.md, "Limits and
counters").
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

__all__ = ["LinkLimits", "Bucket", "RecentCommands"]


@dataclass(frozen=True)
class LinkLimits:
    """The endpoint's budgets (see the module docstring). Rates are per second of wall
    time, bursts the bucket sizes.

    Attributes
    ----------
    frames_per_datagram : int
        Frames of one datagram handled at most.
    frames_per_s, frames_burst : float
        One sender's frames.
    shared_frames_per_s, shared_frames_burst : float
        All senders but the ground stations, together.
    commands_per_s, commands_burst : float
        One sender's commands (COMMAND_LONG, COMMAND_INT, SET_MODE).
    reply_bytes_per_s, reply_bytes_burst : float
        Bytes of direct replies to one sender.
    reply_credit_per_byte, reply_credit_max : float
        Reply bytes earned per byte of a valid frame received from a sender, and the most
        a sender may bank (unsigned links).
    param_values_per_period : int
        PARAM_VALUE messages of a PARAM_REQUEST_LIST sent per control period per sender.
    dedupe_entries : int
        Commands remembered for de-duplication at most.
    """

    frames_per_datagram: int = 16
    frames_per_s: float = 500.0
    frames_burst: float = 500.0
    shared_frames_per_s: float = 1000.0
    shared_frames_burst: float = 1000.0
    commands_per_s: float = 200.0
    commands_burst: float = 64.0
    reply_bytes_per_s: float = 32768.0
    reply_bytes_burst: float = 16384.0
    reply_credit_per_byte: float = 8.0
    reply_credit_max: float = 16384.0
    param_values_per_period: int = 8
    dedupe_entries: int = 256

    def __post_init__(self) -> None:
        for name in ("frames_per_datagram", "param_values_per_period", "dedupe_entries"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"LinkLimits.{name}: expected an integer >= 1, got {v!r}")
        for name in ("frames_per_s", "frames_burst", "shared_frames_per_s",
                     "shared_frames_burst", "commands_per_s", "commands_burst",
                     "reply_bytes_per_s", "reply_bytes_burst", "reply_credit_per_byte",
                     "reply_credit_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and not math.isnan(v)):
                raise ValueError(f"LinkLimits.{name}: expected a number > 0, got {v!r}")


class Bucket:
    """A token bucket: ``rate`` tokens per second up to ``burst``, full at ``now``."""

    __slots__ = ("rate", "burst", "tokens", "t")

    def __init__(self, rate: float, burst: float, now: float) -> None:
        self.rate = float(rate)
        self.burst = float(burst)
        self.tokens = float(burst)
        self.t = now

    def level(self, now: float) -> float:
        """Tokens available at ``now`` (refills the bucket)."""
        if now > self.t:
            self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
            self.t = now
        return self.tokens

    def take(self, n: float, now: float) -> bool:
        """Take ``n`` tokens if there are that many; whether they were taken."""
        if self.level(now) >= n:
            self.tokens -= n
            return True
        return False

    def spend(self, n: float) -> None:
        """Take ``n`` tokens known to be there (after :meth:`level`)."""
        self.tokens -= n


class RecentCommands:
    """Commands executed in the last ``window_s`` (wall), for de-duplication: at most
    ``max_entries``, oldest first, so that both a look-up and an insertion are O(1)
    (amortised: each entry is removed once)."""

    def __init__(self, window_s: float, max_entries: int) -> None:
        self.window_s = float(window_s)
        self.max_entries = int(max_entries)
        self._d: OrderedDict[bytes, tuple[float, int]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._d)

    def _expire(self, now: float) -> None:
        d = self._d
        while d:
            k, (t, _) = next(iter(d.items()))
            if now - t <= self.window_s and len(d) <= self.max_entries:
                break
            d.popitem(last=False)

    def get(self, key: bytes, now: float) -> int | None:
        """The result of ``key`` executed within the window, or None."""
        self._expire(now)
        hit = self._d.get(key)
        return None if hit is None else hit[1]

    def put(self, key: bytes, now: float, result: int) -> None:
        d = self._d
        d[key] = (now, result)
        d.move_to_end(key)
        self._expire(now)
