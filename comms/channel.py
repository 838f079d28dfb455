"""Acoustic channel model, applied at the receiving side.

Coordination messages between AUVs travel over an underwater acoustic modem: slow
(80 bit/s for the WHOI Micromodem FSK rate), lossy in bursts (multipath fades,
shadowing, collisions), late (sound travels at 1500 m/s; modems add processing time)
and short-ranged. This model decides, for each message offered on a directed link
(sender -> receiver), whether and when it is delivered. It runs on the receiving side of
whatever carries the bytes (a function call in the in-process fleet simulation, zenoh
across processes), so both see the same channel.

Per link, in this order, for a message of N bytes offered at ``t_send``:

1. **Rate budget** (``rate_bps``, bit/s): the message occupies the link for
   ``N * 8 / rate_bps`` s. If the link is still busy with an earlier message:

   - :attr:`OverBudget.DROP` (the default): the message is dropped, cause
     :attr:`DropCause.RATE`. Chosen as default because a coordination value that waits
     in a queue arrives late and is superseded by the next one anyway; dropping keeps
     the delivered values fresh and the budget honest.
   - :attr:`OverBudget.QUEUE`: the message waits (FIFO) and starts when the link
     frees; at most ``max_queue`` messages wait, a further one is dropped (cause
     ``RATE``). Its transmission start time replaces ``t_send`` below.

   A message dropped here does not occupy the link. A message that passes does, even if
   it is then lost or out of range (it was transmitted).
2. **Range** (``range_m``): if the true sender-receiver distance supplied by the caller
   exceeds it, the message is dropped, cause :attr:`DropCause.RANGE`.
3. **Loss**: :class:`Bernoulli` (independent, probability ``p``) or
   :class:`GilbertElliott` (two-state Markov chain, advanced once per message that
   reaches this stage on the link, starting in the good state; parameters and the
   mean loss rate and burst length they give are in the class docstring). A lost
   message is dropped, cause :attr:`DropCause.LOSS`.
4. **Delay and jitter**: delivered at ``t_tx + delay_s + U * jitter_s``, ``U`` uniform
   in [0, 1), ``t_tx`` the transmission start (``t_send`` unless queued). Delay is the
   whole latency (air time, propagation, modem processing): fold the 1.6 s air time of
   a 16-byte message at 80 bit/s into it if wanted. Jitter larger than the interval
   between messages reorders them; the consumer (``comms.coordination.NeighbourTable``)
   drops the overtaken ones.

Directed links: a broadcast is one ``offer`` per receiver with the same payload and send
time. Because each link has its own budget, this models one transmitter per vehicle
heard by every neighbour in range (the budget gates each copy identically when all
links of a sender have the same rate). Collisions between different senders are not
modelled beyond the loss process.

Random numbers: each link draws from its own stream
``numpy.random.SeedSequence(seed, spawn_key=(sender, receiver))``, three uniforms per
message offered (Gilbert-Elliott transition, loss, jitter), whatever happens to the
message. A link's fate sequence therefore depends only on the seed, the link and the
sequence of offers on it, not on other links or on the order in which links first
appear; and two configurations differing only in loss or delay see the same random
numbers (common random numbers for sweeps).

Counters per link: messages and bytes sent (offered), delivered (returned by
:meth:`AcousticChannel.deliver`), dropped by cause; the rest is in flight.
"""
from __future__ import annotations

import enum
import heapq
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Mapping, NamedTuple

import numpy as np

__all__ = [
    "DropCause",
    "OverBudget",
    "Bernoulli",
    "GilbertElliott",
    "LinkConfig",
    "ChannelConfig",
    "LinkStats",
    "Delivery",
    "AcousticChannel",
    "MICROMODEM_FSK_BPS",
]

MICROMODEM_FSK_BPS = 80.0
"""WHOI Micromodem FSK data rate, bit/s (32-byte frames)."""

_BLOCK = 3 * 128  # uniforms drawn per refill of a link's buffer (a multiple of 3)


class DropCause(enum.Enum):
    """Why the channel dropped a message."""

    RATE = "rate"
    """Over the link's rate budget (link busy; queue full in QUEUE mode)."""
    RANGE = "range"
    """Sender farther than the link's range."""
    LOSS = "loss"
    """Lost by the loss process."""


class OverBudget(enum.Enum):
    """What the link does with a message offered while it is still busy."""

    DROP = "drop"
    QUEUE = "queue"


def _num(name: str, v: object, *, lo: float = -math.inf, hi: float = math.inf,
         lo_open: bool = False, allow_inf: bool = False, expected: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
        raise ValueError(f"{name} = {v!r}: expected {expected}")
    v = float(v)
    if math.isinf(v) and not allow_inf:
        raise ValueError(f"{name} = {v!r}: expected {expected}")
    if v < lo or v > hi or (lo_open and v == lo):
        raise ValueError(f"{name} = {v!r}: expected {expected}")
    return v


@dataclass(frozen=True, slots=True)
class Bernoulli:
    """Independent losses: each message is lost with probability ``p`` (0..1)."""

    p: float

    def __post_init__(self) -> None:
        _num("Bernoulli.p", self.p, lo=0.0, hi=1.0, expected="a probability in [0, 1]")

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of messages lost."""
        return float(self.p)


@dataclass(frozen=True, slots=True)
class GilbertElliott:
    """Bursty losses: a two-state (Good/Bad) Markov chain stepped once per message.

    Parameters
    ----------
    p_gb : float
        Probability of moving Good -> Bad at a message, in (0, 1].
    p_bg : float
        Probability of moving Bad -> Good at a message, in (0, 1].
    loss_good : float
        Loss probability in the Good state (``1 - k`` in Elliott's notation), default 0.
    loss_bad : float
        Loss probability in the Bad state (``1 - h``), default 1 (Gilbert's model).

    Notes
    -----
    The chain moves first, then the message is lost with the new state's probability.
    Stationary probability of Bad: ``pi_B = p_gb / (p_gb + p_bg)``; mean loss rate
    ``(1 - pi_B) loss_good + pi_B loss_bad``; mean stay in Bad ``1 / p_bg`` messages,
    which is the mean burst of consecutive losses when ``loss_good = 0`` and
    ``loss_bad = 1``. :meth:`from_mean` builds that case from a loss rate and a mean
    burst length.
    """

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self) -> None:
        _num("GilbertElliott.p_gb", self.p_gb, lo=0.0, hi=1.0, lo_open=True,
             expected="a transition probability in (0, 1]")
        _num("GilbertElliott.p_bg", self.p_bg, lo=0.0, hi=1.0, lo_open=True,
             expected="a transition probability in (0, 1]")
        _num("GilbertElliott.loss_good", self.loss_good, lo=0.0, hi=1.0,
             expected="a probability in [0, 1]")
        _num("GilbertElliott.loss_bad", self.loss_bad, lo=0.0, hi=1.0,
             expected="a probability in [0, 1]")

    @classmethod
    def from_mean(cls, loss_rate: float, mean_burst: float) -> "GilbertElliott":
        """Gilbert model (no loss in Good, all lost in Bad) with the given long-run loss
        rate (0 < rate < 1) and mean burst length in messages (>= 1, and small enough that
        ``p_gb = loss_rate / ((1 - loss_rate) mean_burst) <= 1``)."""
        _num("loss_rate", loss_rate, lo=0.0, hi=1.0, lo_open=True, expected="a rate in (0, 1)")
        if loss_rate >= 1.0:
            raise ValueError(f"loss_rate = {loss_rate!r}: expected a rate in (0, 1)")
        _num("mean_burst", mean_burst, lo=1.0, expected="a mean burst length >= 1 message")
        p_bg = 1.0 / mean_burst
        p_gb = p_bg * loss_rate / (1.0 - loss_rate)
        if p_gb > 1.0:
            raise ValueError(
                f"loss_rate = {loss_rate!r} with mean_burst = {mean_burst!r} needs "
                f"p_gb = {p_gb:.3g} > 1: expected a longer mean burst for that loss rate")
        return cls(p_gb, p_bg, 0.0, 1.0)

    @property
    def stationary_bad(self) -> float:
        """Long-run probability of the Bad state."""
        return self.p_gb / (self.p_gb + self.p_bg)

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of messages lost."""
        pb = self.stationary_bad
        return (1.0 - pb) * self.loss_good + pb * self.loss_bad

    @property
    def mean_burst(self) -> float:
        """Mean number of consecutive messages spent in Bad (1 / p_bg)."""
        return 1.0 / self.p_bg


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """Channel parameters of one directed link (or the default for all links).

    Attributes
    ----------
    loss : Bernoulli, GilbertElliott or None
        Loss process; None is lossless.
    delay_s : float
        Fixed latency added to every delivered message, s (>= 0).
    jitter_s : float
        Width of the uniform extra delay, s (>= 0): delay in [delay_s, delay_s + jitter_s).
    range_m : float
        Maximum sender-receiver distance, m (> 0, inf for no limit).
    rate_bps : float
        Link rate budget, bit/s (> 0, inf for no limit). ``MICROMODEM_FSK_BPS`` is 80.
    over_budget : OverBudget
        What to do with a message offered while the link is busy (default DROP).
    max_queue : int
        In QUEUE mode, most messages waiting for the link (>= 1).
    """

    loss: Bernoulli | GilbertElliott | None = None
    delay_s: float = 0.0
    jitter_s: float = 0.0
    range_m: float = math.inf
    rate_bps: float = math.inf
    over_budget: OverBudget = OverBudget.DROP
    max_queue: int = 4

    def __post_init__(self) -> None:
        if self.loss is not None and not isinstance(self.loss, (Bernoulli, GilbertElliott)):
            raise ValueError(f"loss = {self.loss!r}: expected Bernoulli, GilbertElliott or None")
        _num("delay_s", self.delay_s, lo=0.0, expected="a finite delay >= 0 s")
        _num("jitter_s", self.jitter_s, lo=0.0, expected="a finite jitter >= 0 s")
        _num("range_m", self.range_m, lo=0.0, lo_open=True, allow_inf=True,
             expected="a range > 0 m (inf for none)")
        _num("rate_bps", self.rate_bps, lo=0.0, lo_open=True, allow_inf=True,
             expected="a rate > 0 bit/s (inf for none)")
        if not isinstance(self.over_budget, OverBudget):
            raise ValueError(f"over_budget = {self.over_budget!r}: expected an OverBudget")
        if isinstance(self.max_queue, bool) or not isinstance(self.max_queue, int) or self.max_queue < 1:
            raise ValueError(f"max_queue = {self.max_queue!r}: expected an integer >= 1")

    @property
    def mean_loss(self) -> float:
        """Long-run loss fraction of the loss process (range and rate drops excluded)."""
        return 0.0 if self.loss is None else self.loss.mean_loss


@dataclass(frozen=True)
class ChannelConfig:
    """Channel parameters: a default link and per-link overrides.

    Attributes
    ----------
    default : LinkConfig
        Used for every link without an override.
    links : mapping (sender, receiver) -> LinkConfig
        Overrides for directed links.
    """

    default: LinkConfig = field(default_factory=LinkConfig)
    links: Mapping[tuple[int, int], LinkConfig] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.default, LinkConfig):
            raise ValueError(f"default = {self.default!r}: expected a LinkConfig")
        for k, v in self.links.items():
            if (not isinstance(k, tuple) or len(k) != 2
                    or not all(isinstance(i, int) and not isinstance(i, bool) for i in k)
                    or k[0] == k[1]):
                raise ValueError(f"links key {k!r}: expected (sender, receiver), two different integer ids")
            if not isinstance(v, LinkConfig):
                raise ValueError(f"links[{k!r}] = {v!r}: expected a LinkConfig")

    def link(self, sender: int, receiver: int) -> LinkConfig:
        """The configuration of link sender -> receiver."""
        return self.links.get((sender, receiver), self.default)


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of one link (or a sum of links).

    ``sent`` counts every message offered; ``sent = delivered + sum(dropped) + in_flight``.
    """

    sent: int = 0
    sent_bytes: int = 0
    delivered: int = 0
    delivered_bytes: int = 0
    dropped: Mapping[DropCause, int] = field(default_factory=lambda: {c: 0 for c in DropCause})
    dropped_bytes: Mapping[DropCause, int] = field(default_factory=lambda: {c: 0 for c in DropCause})
    in_flight: int = 0

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def __add__(self, other: "LinkStats") -> "LinkStats":
        return LinkStats(
            self.sent + other.sent, self.sent_bytes + other.sent_bytes,
            self.delivered + other.delivered, self.delivered_bytes + other.delivered_bytes,
            {c: self.dropped[c] + other.dropped[c] for c in DropCause},
            {c: self.dropped_bytes[c] + other.dropped_bytes[c] for c in DropCause},
            self.in_flight + other.in_flight)


class Delivery(NamedTuple):
    """A message handed to its receiver by :meth:`AcousticChannel.deliver`."""

    receiver: int
    payload: bytes
    t_sent: float
    """Time it was offered, s."""
    sender: int
    t_delivered: float
    """Time the channel delivers it, s (<= the t_now of the deliver() that returned it)."""


class _Link:
    __slots__ = ("cfg", "rng", "buf", "i", "busy_until", "bad", "waiting", "airtime_per_byte",
                 "loss_kind", "p", "p_gb", "p_bg", "lg", "lb",
                 "sent", "sent_bytes", "delivered", "delivered_bytes", "drop", "drop_bytes",
                 "in_flight")

    def __init__(self, cfg: LinkConfig, seed_seq: np.random.SeedSequence) -> None:
        self.cfg = cfg
        self.rng = np.random.Generator(np.random.PCG64(seed_seq))
        self.buf: list[float] = []
        self.i = 0
        self.busy_until = -math.inf
        self.bad = False
        self.waiting: deque[float] = deque()
        self.airtime_per_byte = 0.0 if math.isinf(cfg.rate_bps) else 8.0 / cfg.rate_bps
        loss = cfg.loss
        self.loss_kind = 0 if loss is None else (1 if isinstance(loss, Bernoulli) else 2)
        self.p = loss.p if isinstance(loss, Bernoulli) else 0.0
        ge = loss if isinstance(loss, GilbertElliott) else None
        self.p_gb = ge.p_gb if ge else 0.0
        self.p_bg = ge.p_bg if ge else 0.0
        self.lg = ge.loss_good if ge else 0.0
        self.lb = ge.loss_bad if ge else 0.0
        self.sent = self.sent_bytes = self.delivered = self.delivered_bytes = 0
        self.drop = {c: 0 for c in DropCause}
        self.drop_bytes = {c: 0 for c in DropCause}
        self.in_flight = 0

    def stats(self) -> LinkStats:
        return LinkStats(self.sent, self.sent_bytes, self.delivered, self.delivered_bytes,
                         dict(self.drop), dict(self.drop_bytes), self.in_flight)


class AcousticChannel:
    """Seeded acoustic channel over directed links (the model is in the module docstring).

    Parameters
    ----------
    config : ChannelConfig
        Default link parameters and per-link overrides.
    seed : int
        Seed (>= 0) of every link's random stream.

    Examples
    --------
    >>> ch = AcousticChannel(ChannelConfig(LinkConfig(delay_s=1.0)), seed=1)
    >>> ch.offer(0.0, 1, 2, b"x" * 16, distance_m=100.0)
    >>> ch.deliver(0.5)
    []
    >>> [(d.receiver, d.t_sent) for d in ch.deliver(1.0)]
    [(2, 0.0)]
    """

    __slots__ = ("config", "seed", "_links", "_heap", "_n")

    def __init__(self, config: ChannelConfig, seed: int) -> None:
        if not isinstance(config, ChannelConfig):
            raise ValueError(f"config = {config!r}: expected a ChannelConfig")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed = {seed!r}: expected an integer >= 0")
        self.config = config
        self.seed = seed
        self._links: dict[tuple[int, int], _Link] = {}
        self._heap: list[tuple[float, int, int, bytes, float, int, _Link]] = []
        self._n = 0

    def _link(self, sender: int, receiver: int) -> _Link:
        key = (sender, receiver)
        link = self._links.get(key)
        if link is None:
            if sender == receiver:
                raise ValueError(f"sender = receiver = {sender!r}: a link joins two different vehicles")
            if not (isinstance(sender, int) and isinstance(receiver, int)) or sender < 0 or receiver < 0:
                raise ValueError(f"link ({sender!r}, {receiver!r}): expected integer vehicle ids >= 0")
            link = _Link(self.config.link(sender, receiver),
                         np.random.SeedSequence(self.seed, spawn_key=(sender, receiver)))
            self._links[key] = link
        return link

    def offer(self, t_send: float, sender: int, receiver: int, payload: bytes,
              distance_m: float) -> DropCause | None:
        """Offer one message on link sender -> receiver at time ``t_send``.

        Parameters
        ----------
        t_send : float
            Send time, s. Offers on one link must come in non-decreasing time.
        sender, receiver : int
            Vehicle ids (different).
        payload : bytes
            The message (its length is what the rate budget and byte counters use).
        distance_m : float
            True sender-receiver distance at ``t_send``, m (>= 0), from the simulation.

        Returns
        -------
        DropCause or None
            The cause if the message was dropped at once (all drops are decided here),
            None if it is in flight and will come out of :meth:`deliver`.
        """
        link = self._links.get((sender, receiver)) or self._link(sender, receiver)
        if not (distance_m >= 0.0) or not (t_send == t_send) or math.isinf(t_send):
            raise ValueError(
                f"offer({t_send!r}, {sender}, {receiver}, ..., distance_m={distance_m!r}): "
                "expected a finite time and a distance >= 0 m")
        n = len(payload)
        link.sent += 1
        link.sent_bytes += n
        # three uniforms per offer, whatever happens (common random numbers)
        i = link.i
        buf = link.buf
        if i >= len(buf):
            buf = link.buf = link.rng.random(_BLOCK).tolist()
            i = 0
        u_ge, u_loss, u_jit = buf[i], buf[i + 1], buf[i + 2]
        link.i = i + 3
        cfg = link.cfg
        # 1. rate budget
        t_tx = t_send
        if link.airtime_per_byte:
            if t_send < link.busy_until:
                if cfg.over_budget is OverBudget.DROP:
                    return _drop(link, DropCause.RATE, n)
                w = link.waiting
                while w and w[0] <= t_send:
                    w.popleft()
                if len(w) >= cfg.max_queue:
                    return _drop(link, DropCause.RATE, n)
                t_tx = link.busy_until
                w.append(t_tx)
            link.busy_until = t_tx + n * link.airtime_per_byte
        # 2. range
        if distance_m > cfg.range_m:
            return _drop(link, DropCause.RANGE, n)
        # 3. loss
        kind = link.loss_kind
        if kind == 1:
            if u_loss < link.p:
                return _drop(link, DropCause.LOSS, n)
        elif kind == 2:
            if link.bad:
                if u_ge < link.p_bg:
                    link.bad = False
            elif u_ge < link.p_gb:
                link.bad = True
            if u_loss < (link.lb if link.bad else link.lg):
                return _drop(link, DropCause.LOSS, n)
        # 4. delay and jitter
        t_del = t_tx + cfg.delay_s + u_jit * cfg.jitter_s
        self._n += 1
        heapq.heappush(self._heap, (t_del, self._n, receiver, payload, t_send, sender, link))
        link.in_flight += 1
        return None

    def deliver(self, t_now: float) -> list[Delivery]:
        """Messages whose delivery time is <= ``t_now``, in delivery-time order.

        Each is returned once; ties keep offer order.
        """
        heap = self._heap
        out: list[Delivery] = []
        while heap and heap[0][0] <= t_now:
            t_del, _, receiver, payload, t_send, sender, link = heapq.heappop(heap)
            link.in_flight -= 1
            link.delivered += 1
            link.delivered_bytes += len(payload)
            out.append(Delivery(receiver, payload, t_send, sender, t_del))
        return out

    def next_delivery_time(self) -> float:
        """Earliest pending delivery time, s (inf when nothing is in flight)."""
        return self._heap[0][0] if self._heap else math.inf

    @property
    def in_flight(self) -> int:
        """Messages offered and not yet delivered or dropped."""
        return len(self._heap)

    def stats(self) -> dict[tuple[int, int], LinkStats]:
        """Counters per directed link (sender, receiver) that has carried an offer."""
        return {k: link.stats() for k, link in self._links.items()}

    def totals(self, sender: int | None = None, receiver: int | None = None) -> LinkStats:
        """Counters summed over all links, or over those of one sender and/or receiver."""
        total = LinkStats()
        for (s, r), link in self._links.items():
            if (sender is None or s == sender) and (receiver is None or r == receiver):
                total = total + link.stats()
        return total


def _drop(link: _Link, cause: DropCause, n: int) -> DropCause:
    link.drop[cause] += 1
    link.drop_bytes[cause] += n
    return cause
