"""Acoustic channel model: seeded statistics, delay/jitter bounds, range, rate budget, counters."""
from __future__ import annotations

import math

import pytest

from comms.channel import (
    MICROMODEM_FSK_BPS,
    AcousticChannel,
    Bernoulli,
    ChannelConfig,
    DropCause,
    GilbertElliott,
    LinkConfig,
    LinkStats,
    OverBudget,
)

MSG = bytes(16)


def _run(link: LinkConfig, n: int, seed: int = 7, period: float = 1.0, distance: float = 10.0):
    """Offer n messages on link 1 -> 2 every ``period`` s; return (fates, deliveries, channel)."""
    ch = AcousticChannel(ChannelConfig(link), seed)
    fates = [ch.offer(k * period, 1, 2, MSG, distance) for k in range(n)]
    out = ch.deliver(math.inf)
    return fates, out, ch


def _z(k: int, n: int, p: float, inflation: float = 1.0) -> float:
    return abs(k - n * p) / math.sqrt(n * p * (1 - p) * inflation)


@pytest.mark.parametrize("p", [0.05, 0.3, 0.5])
def test_bernoulli_loss_rate_within_binomial_bound(p):
    n = 20000
    fates, out, ch = _run(LinkConfig(loss=Bernoulli(p)), n)
    lost = sum(f is DropCause.LOSS for f in fates)
    assert _z(lost, n, p) < 4.5, (lost, n * p)
    st = ch.stats()[(1, 2)]
    assert st.dropped[DropCause.LOSS] == lost and st.delivered == len(out) == n - lost


def _bursts(fates) -> list[int]:
    runs, k = [], 0
    for f in fates:
        if f is DropCause.LOSS:
            k += 1
        elif k:
            runs.append(k)
            k = 0
    return runs + ([k] if k else [])


def test_gilbert_elliott_rate_and_mean_burst():
    ge = GilbertElliott.from_mean(0.3, 5.0)
    assert ge.mean_loss == pytest.approx(0.3) and ge.mean_burst == pytest.approx(5.0)
    assert ge.p_bg == pytest.approx(0.2) and ge.p_gb == pytest.approx(0.2 * 0.3 / 0.7)
    n = 40000
    fates, _, _ = _run(LinkConfig(loss=ge), n, seed=3)
    lost = sum(f is DropCause.LOSS for f in fates)
    # the chain correlates losses: variance of the count inflates by (1+rho)/(1-rho)
    rho = 1.0 - ge.p_gb - ge.p_bg
    assert _z(lost, n, 0.3, (1 + rho) / (1 - rho)) < 4.5, lost / n
    runs = _bursts(fates)
    mean = sum(runs) / len(runs)
    # burst lengths are geometric(p_bg): sd = sqrt(1 - p) / p
    se = math.sqrt(1 - ge.p_bg) / ge.p_bg / math.sqrt(len(runs))
    assert abs(mean - 5.0) < 4.5 * se, (mean, len(runs))
    # and clearly burstier than Bernoulli at the same rate (mean run 1/(1-0.3) = 1.43)
    b_fates, _, _ = _run(LinkConfig(loss=Bernoulli(0.3)), n, seed=3)
    b_runs = _bursts(b_fates)
    assert sum(b_runs) / len(b_runs) == pytest.approx(1 / 0.7, rel=0.05)


def test_gilbert_elliott_general_states():
    ge = GilbertElliott(p_gb=0.1, p_bg=0.4, loss_good=0.05, loss_bad=0.8)
    assert ge.stationary_bad == pytest.approx(0.2)
    assert ge.mean_loss == pytest.approx(0.8 * 0.05 + 0.2 * 0.8)
    n = 40000
    fates, _, _ = _run(LinkConfig(loss=ge), n, seed=5)
    lost = sum(f is DropCause.LOSS for f in fates)
    assert abs(lost / n - ge.mean_loss) < 0.012


def test_delay_and_jitter_bounds_and_reordering():
    link = LinkConfig(delay_s=1.0, jitter_s=0.5)
    n = 3000
    fates, out, _ = _run(link, n, period=0.1)
    assert all(f is None for f in fates) and len(out) == n
    lat = [d.t_delivered - d.t_sent for d in out]
    assert min(lat) >= 1.0 and max(lat) < 1.5
    assert min(lat) < 1.0 + 0.005 and max(lat) > 1.5 - 0.005  # uniform fills the interval
    assert sum(lat) / n == pytest.approx(1.25, abs=0.01)
    # delivered in delivery-time order, which reorders sends when jitter > period
    t_del = [d.t_delivered for d in out]
    assert t_del == sorted(t_del)
    t_sent = [d.t_sent for d in out]
    inversions = sum(a > b for a, b in zip(t_sent, t_sent[1:]))
    assert inversions > n / 10


def test_deliver_holds_messages_until_due():
    ch = AcousticChannel(ChannelConfig(LinkConfig(delay_s=2.0)), 0)
    ch.offer(0.0, 1, 2, b"a", 1.0)
    ch.offer(1.0, 2, 1, b"b", 1.0)
    assert ch.deliver(1.999) == [] and ch.in_flight == 2 and ch.next_delivery_time() == 2.0
    (d,) = ch.deliver(2.0)
    assert (d.receiver, d.payload, d.t_sent, d.sender, d.t_delivered) == (2, b"a", 0.0, 1, 2.0)
    assert [x.payload for x in ch.deliver(10.0)] == [b"b"]
    assert ch.deliver(20.0) == [] and ch.next_delivery_time() == math.inf


def test_range_cutoff():
    ch = AcousticChannel(ChannelConfig(LinkConfig(range_m=1000.0)), 1)
    assert ch.offer(0.0, 1, 2, MSG, 999.9) is None
    assert ch.offer(1.0, 1, 2, MSG, 1000.0) is None
    assert ch.offer(2.0, 1, 2, MSG, 1000.1) is DropCause.RANGE
    assert len(ch.deliver(5.0)) == 2
    st = ch.stats()[(1, 2)]
    assert st.dropped[DropCause.RANGE] == 1 and st.dropped_bytes[DropCause.RANGE] == 16


def test_rate_budget_drop():
    # 16 bytes at 80 bit/s = 1.6 s on the link; offered every 1 s -> every other one fits
    link = LinkConfig(rate_bps=MICROMODEM_FSK_BPS)
    fates, out, ch = _run(link, 100, period=1.0)
    assert fates[:6] == [None, DropCause.RATE, None, DropCause.RATE, None, DropCause.RATE]
    st = ch.stats()[(1, 2)]
    assert st.delivered == 50 and st.dropped[DropCause.RATE] == 50
    # the budget holds: delivered bits never exceed rate * span (+ one message)
    span = out[-1].t_sent - out[0].t_sent
    assert st.delivered_bytes * 8 <= MICROMODEM_FSK_BPS * span + 128
    # every 2 s fits: nothing dropped, 8 bytes/s
    fates, out, _ = _run(link, 100, period=2.0)
    assert all(f is None for f in fates) and len(out) == 100


def test_rate_budget_queue():
    # 1.6 s per message, offered every 0.5 s, at most 2 waiting:
    # t=0 starts at 0; t=0.5 waits (starts 1.6); t=1.0 waits (3.2); t=1.5 finds 2
    # waiting -> dropped; t=2.0: the 1.6 one has started, 1 waiting -> starts 4.8;
    # t=2.5 and t=3.0 find 2 waiting -> dropped; t=3.5: the 3.2 one has started -> 6.4
    link = LinkConfig(rate_bps=80.0, over_budget=OverBudget.QUEUE, max_queue=2, delay_s=0.5)
    ch = AcousticChannel(ChannelConfig(link), 0)
    fates = [ch.offer(k * 0.5, 1, 2, MSG, 1.0) for k in range(8)]
    R = DropCause.RATE
    assert fates == [None, None, None, R, None, R, R, None]
    out = ch.deliver(math.inf)
    t_tx = [d.t_delivered - 0.5 for d in out]
    assert t_tx == pytest.approx([0.0, 1.6, 3.2, 4.8, 6.4])
    # queued messages keep their original send time
    assert [d.t_sent for d in out] == [0.0, 0.5, 1.0, 2.0, 3.5]
    st = ch.stats()[(1, 2)]
    assert (st.delivered, st.dropped[R]) == (5, 3)


def test_rate_budget_occupied_by_lost_messages():
    # a lost message was still transmitted: it blocks the link as a delivered one does
    link = LinkConfig(rate_bps=80.0, loss=Bernoulli(1.0))
    ch = AcousticChannel(ChannelConfig(link), 0)
    assert ch.offer(0.0, 1, 2, MSG, 1.0) is DropCause.LOSS
    assert ch.offer(1.0, 1, 2, MSG, 1.0) is DropCause.RATE


def test_determinism_and_link_independence():
    link = LinkConfig(loss=GilbertElliott.from_mean(0.25, 3.0), delay_s=0.4, jitter_s=2.0)

    def run(seed, extra_link):
        ch = AcousticChannel(ChannelConfig(link), seed)
        for k in range(500):
            if extra_link:
                ch.offer(k * 0.5, 3, 4, MSG, 1.0)
            ch.offer(k * 0.5, 1, 2, MSG, 1.0)
            ch.offer(k * 0.5, 2, 1, MSG, 1.0)
        return [(d.sender, d.receiver, d.t_sent, d.t_delivered)
                for d in ch.deliver(math.inf) if d.sender in (1, 2)]

    a = run(42, False)
    assert a == run(42, False)
    assert a == run(42, True)  # another link's traffic does not shift this one's draws
    assert a != run(43, False)
    # directions are independent streams
    fwd = [x[2] for x in a if x[0] == 1]
    bwd = [x[2] for x in a if x[0] == 2]
    assert fwd != bwd


def test_common_random_numbers_across_loss_settings():
    # same seed, more loss: the messages lost at 10% are also lost at 30% (Bernoulli)
    f10, _, _ = _run(LinkConfig(loss=Bernoulli(0.1)), 2000, seed=9)
    f30, _, _ = _run(LinkConfig(loss=Bernoulli(0.3)), 2000, seed=9)
    assert all(b is DropCause.LOSS for a, b in zip(f10, f30) if a is DropCause.LOSS)


def test_counters_balance_and_per_link_overrides():
    cfg = ChannelConfig(LinkConfig(loss=Bernoulli(0.2), delay_s=3.0),
                        links={(2, 1): LinkConfig()})
    ch = AcousticChannel(cfg, 11)
    for k in range(400):
        ch.offer(float(k), 1, 2, MSG, 5.0)
        ch.offer(float(k), 2, 1, b"x" * 10, 5.0)
    ch.deliver(200.0)
    for st in ch.stats().values():
        assert st.sent == st.delivered + st.dropped_total + st.in_flight
        assert st.sent_bytes == st.delivered_bytes + sum(st.dropped_bytes.values()) + \
            st.in_flight * (st.sent_bytes // st.sent)
    s21 = ch.stats()[(2, 1)]
    assert s21.dropped_total == 0 and s21.sent_bytes == 4000 and s21.in_flight == 199
    assert ch.stats()[(1, 2)].dropped[DropCause.LOSS] > 40
    tot = ch.totals()
    assert tot.sent == 800 and tot.in_flight == ch.in_flight
    assert ch.totals(sender=2) == s21 and ch.totals(receiver=1) == s21
    assert isinstance(tot, LinkStats)


@pytest.mark.parametrize("make,msg", [
    (lambda: Bernoulli(1.5), r"Bernoulli\.p = 1\.5: expected a probability in \[0, 1\]"),
    (lambda: GilbertElliott(0.0, 0.5), r"GilbertElliott\.p_gb = 0\.0: expected a transition probability in \(0, 1\]"),
    (lambda: GilbertElliott(0.1, 0.5, loss_bad=2.0), r"GilbertElliott\.loss_bad = 2\.0"),
    (lambda: GilbertElliott.from_mean(0.9, 1.0), r"needs p_gb = 9 > 1: expected a longer mean burst"),
    (lambda: GilbertElliott.from_mean(1.0, 3.0), r"loss_rate = 1\.0: expected a rate in \(0, 1\)"),
    (lambda: GilbertElliott.from_mean(0.3, 0.5), r"mean_burst = 0\.5: expected a mean burst length >= 1"),
    (lambda: LinkConfig(delay_s=-1.0), r"delay_s = -1\.0: expected a finite delay >= 0 s"),
    (lambda: LinkConfig(jitter_s=math.nan), r"jitter_s = nan"),
    (lambda: LinkConfig(range_m=0.0), r"range_m = 0\.0: expected a range > 0 m"),
    (lambda: LinkConfig(rate_bps=-80.0), r"rate_bps = -80\.0: expected a rate > 0 bit/s"),
    (lambda: LinkConfig(over_budget="drop"), r"over_budget = 'drop': expected an OverBudget"),
    (lambda: LinkConfig(max_queue=0), r"max_queue = 0: expected an integer >= 1"),
    (lambda: LinkConfig(loss=0.3), r"loss = 0\.3: expected Bernoulli, GilbertElliott or None"),
    (lambda: ChannelConfig(links={(1, 1): LinkConfig()}), r"links key \(1, 1\): expected \(sender, receiver\)"),
    (lambda: AcousticChannel(ChannelConfig(), -1), r"seed = -1: expected an integer >= 0"),
    (lambda: AcousticChannel(ChannelConfig(), 0).offer(0.0, 1, 1, MSG, 1.0), r"sender = receiver = 1"),
    (lambda: AcousticChannel(ChannelConfig(), 0).offer(0.0, 1, 2, MSG, math.nan), r"expected a finite time and a distance >= 0 m"),
    (lambda: AcousticChannel(ChannelConfig(), 0).offer(math.inf, 1, 2, MSG, 1.0), r"expected a finite time"),
])
def test_bad_configuration_errors(make, msg):
    with pytest.raises(ValueError, match=msg):
        make()
