"""``[channel]``: the acoustic link model (loss, delay, jitter, range, rate budget), the
messaging schedule, what a receiver predicts between records, silence and outages."""
from __future__ import annotations

import math

from autopilot.coordination import CoordinationKind, PredictMode
from comms.channel import Bernoulli, GilbertElliott, LinkConfig, OverBudget

from .schema import ChannelSpec
from .table import _Table


def _read_period(ct: _Table, control_dt_s: float) -> float | None:
    """``message_period_s``: a whole number of control periods, or None (every period)."""
    if not ct.has("message_period_s"):
        return None
    period = ct.number("message_period_s", None, lo=0.0, lo_open=True, unit="s")
    n = round(period / control_dt_s)
    if n < 1 or abs(period - n * control_dt_s) > 1e-9 * max(period, control_dt_s):
        raise ct.error("message_period_s", f"not a whole number of control periods of "
                       f"{control_dt_s:g} s", value=period,
                       expected="n * (1/control_rate_hz), n >= 1")
    return period


def _read_loss(ct: _Table):
    """The loss model: None (lossless), Bernoulli or Gilbert-Elliott."""
    model = ct.string("loss_model", "bernoulli", choices=["bernoulli", "gilbert-elliott"])
    loss_p = ct.number("loss", 0.0, lo=0.0, hi=1.0, unit="probability")
    if model == "bernoulli":
        ct.has("mean_burst")
        return Bernoulli(loss_p) if loss_p > 0.0 else None
    burst = ct.number("mean_burst", lo=1.0, unit="messages")
    try:
        return GilbertElliott.from_mean(loss_p, burst)
    except ValueError as exc:
        raise ct.error("mean_burst", str(exc), value=burst) from None


def _read_link(ct: _Table) -> LinkConfig:
    """Every link's model; the keys are read before :class:`LinkConfig` checks them
    together, so that a key's own error is reported as it is."""
    kw = dict(
        loss=_read_loss(ct),
        delay_s=ct.number("delay_s", 0.0, lo=0.0, unit="s"),
        jitter_s=ct.number("jitter_s", 0.0, lo=0.0, unit="s"),
        range_m=ct.number("range_m", math.inf, lo=0.0, lo_open=True, unit="m"),
        rate_bps=ct.number("rate_bps", math.inf, lo=0.0, lo_open=True, unit="bit/s"),
        over_budget=OverBudget(ct.string("over_budget", "drop", choices=["drop", "queue"])),
        max_queue=ct.integer("max_queue", 4, lo=1),
    )
    try:
        return LinkConfig(**kw)
    except ValueError as exc:
        raise ct.error(None, str(exc)) from None


def _read_predict(ct: _Table, law: CoordinationKind) -> PredictMode:
    """What a receiver assumes between records; the formation-error laws send no rate."""
    predict = PredictMode(ct.string("predict", "reference",
                                    choices=[p.value for p in PredictMode]))
    if predict is PredictMode.SENDER and law in (CoordinationKind.FRP_PT,
                                                 CoordinationKind.INDIVIDUAL_PT):
        raise ct.error("predict", f"coordination law '{law.value}' sends a formation error, "
                       "not a rate, in the record's aux", value=predict.value,
                       expected='"reference" or "hold"')
    return predict


def _read_outages(ct: _Table) -> tuple[tuple[float, float], ...]:
    outages = ct.pairs("outage_s", (), min_length=1,
                       what="an array of [t_start_s, t_end_s] windows")
    for i, (a, b) in enumerate(outages):
        if not (0.0 <= a < b):
            raise ct.error(f"outage_s[{i}]", "not a time window", value=[a, b],
                           expected="[t_start_s, t_end_s] with 0 <= t_start_s < t_end_s")
    return tuple(outages)


def _read_channel(root: _Table, law: CoordinationKind, control_dt_s: float) -> ChannelSpec:
    ct = root.table("channel")
    period = _read_period(ct, control_dt_s)
    link = _read_link(ct)
    predict = _read_predict(ct, law)
    outages = _read_outages(ct)
    channel = ChannelSpec(link=link, message_period_s=period,
                          stagger=ct.boolean("stagger", True),
                          silence_s=ct.number("silence_s", 10.0, lo=0.0, lo_open=True, unit="s"),
                          predict=predict, outages=outages)
    ct.finish()
    return channel
