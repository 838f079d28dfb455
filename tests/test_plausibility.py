"""Plausible records only (issue 14, item 3): forged or corrupted coordination records that
pass the CRC are dropped and counted -- by the neighbour table (what a sender can have
sent since its last record) and by the SITL's fleet link (time ahead of the fleet clock;
FRP clock jumps).

The forgeries are the issue's: one FRP record with ``t_ms = 2**32 - 20001`` (it stopped
every vehicle publishing), one neighbour record with ``seq + 1000`` and ``value - 500``
(it cut vehicle 2's speed from 0.83 to 0.52 m/s).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from autopilot.coordinated import PLAUSIBLE_RATE_FACTOR, plausibility
from autopilot.neighbours import Admission, NeighbourTable, Plausibility
from comms.channel import LinkConfig
from comms.coordination import CoordRecord, encode
from comms.zenoh_transport import RecordKind
from fleet.sim import run_mission
from fleet.supervisor import RunOptions, Supervisor
from vehicle_sim.fleet_link import FLEET_MAX_LAG_S, FleetLink
from vehicle_sim.mission import load_mission
from vehicle_sim.rig import build_rig

P = 1.0                      # record period, s
RATE = 0.5                   # nominal rate of the value, per s
BOUNDS = Plausibility(record_period_s=P, max_rate=lambda v: 10 * RATE, slack_s=5.0)


def rec(seq, t, value, sender=1):
    return CoordRecord.at(sender, seq, t, value, 0.0)


def legit(table, n, t0=0.0, seq0=0, v0=10.0):
    for k in range(n):
        a = table.update(rec(seq0 + k, t0 + k * P, v0 + RATE * k * P), t_recv=t0 + k * P + 0.3)
        assert a is Admission.ACCEPTED


def test_the_issues_neighbour_forgery_is_dropped_and_the_sender_keeps_being_heard():
    tab = NeighbourTable(2, [1, 3], plausibility=BOUNDS)
    legit(tab, 10)
    last = tab.entry(1)
    # sender 1, seq + 1000, value - 500, at the right time
    forged = rec(last.seq + 1000, last.t_s + 0.5, last.value - 500.0)
    assert tab.update(forged, t_recv=last.t_s + 0.6) is Admission.SEQ_JUMP
    # the same with a plausible seq: the value cannot have moved 500 in 0.5 s
    forged = rec(last.seq + 1, last.t_s + 0.5, last.value - 500.0)
    assert tab.update(forged, t_recv=last.t_s + 0.6) is Admission.VALUE_JUMP
    assert tab.entry(1).value == last.value            # nothing of them was kept
    # the true next record is accepted as if nothing had happened
    assert tab.update(rec(last.seq + 1, last.t_s + P, last.value + RATE * P),
                      t_recv=last.t_s + P + 0.3) is Admission.ACCEPTED
    c = tab.counts
    assert (c[Admission.SEQ_JUMP], c[Admission.VALUE_JUMP], c[Admission.ACCEPTED]) == (1, 1, 11)


def test_bounds_allow_what_a_sender_can_do():
    tab = NeighbourTable(2, [1], plausibility=BOUNDS)
    legit(tab, 5)
    e = tab.entry(1)
    # 30 s of lost records, then the value moved at 10 times the nominal rate: accepted
    t = e.t_s + 30.0
    assert tab.update(rec(e.seq + 30, t, e.value + 10 * RATE * (30.0 + 5.0)),
                      t_recv=t) is Admission.ACCEPTED
    # a restarted sender numbers from t / period + 16 (autopilot.coordinated.start)
    e = tab.entry(1)
    t2 = e.t_s + 20.0
    assert tab.update(rec(int(t2 / P) + 16, t2, e.value + RATE * 20.0),
                      t_recv=t2) is Admission.ACCEPTED
    # just beyond the value bound
    e = tab.entry(1)
    assert tab.update(rec(e.seq + 1, e.t_s + 1.0, e.value + 10 * RATE * 6.0 + 0.01),
                      t_recv=e.t_s + 1.0) is Admission.VALUE_JUMP
    # a non-finite value (the wire format cannot carry one; a decoded object might) is
    # never plausible
    nan = SimpleNamespace(sender=1, seq=e.seq + 1, t_ms=int((e.t_s + 1.0) * 1000),
                          value=math.nan, aux=0.0)
    assert tab.update(nan, t_recv=e.t_s + 1.0) is Admission.VALUE_JUMP


def test_a_sender_whose_series_really_jumped_is_rebased_after_two_consistent_records():
    tab = NeighbourTable(2, [1], plausibility=BOUNDS)
    legit(tab, 5)
    e = tab.entry(1)
    # the sender's value jumps by 400 (e.g. a formation re-plan the bounds do not foresee)
    # and goes on from there: the first record is dropped, the second re-bases
    assert tab.update(rec(e.seq + 1, e.t_s + 1, e.value + 400), t_recv=e.t_s + 1) \
        is Admission.VALUE_JUMP
    assert tab.update(rec(e.seq + 2, e.t_s + 2, e.value + 400 + RATE), t_recv=e.t_s + 2) \
        is Admission.ACCEPTED
    assert tab.entry(1).value == pytest.approx(e.value + 400 + RATE, abs=1e-3)


def test_records_from_the_future_are_dropped():
    tab = NeighbourTable(2, [1], plausibility=Plausibility(max_ahead_s=2.0))
    assert tab.update(rec(0, 100.0, 1.0), t_recv=97.9) is Admission.FUTURE
    assert tab.update(rec(0, 100.0, 1.0), t_recv=98.1) is Admission.ACCEPTED


def test_the_fleets_bounds_come_from_the_law():
    mission = load_mission("examples/fleet_pipeline.toml")
    rig = build_rig(mission, mission.vehicles[0], coordinated=True)
    cfg = rig.vehicle.task.coordination
    b = plausibility(cfg, mission.sim.control_dt_s)
    assert b.record_period_s == pytest.approx(cfg.period_steps * mission.sim.control_dt_s)
    assert b.max_rate(10.0) == pytest.approx(PLAUSIBLE_RATE_FACTOR * cfg.law.reference_rate(10.0))


@pytest.mark.parametrize("name", ["fleet_pipeline", "ch6_circles_decentralized_pf",
                                  "ch6_pipeline_lossy_channel", "ch6_auv_pt_decentralized"])
def test_no_true_record_is_dropped_as_implausible(name):
    """The coordinated examples (60 s, the start-up transient included) in process: every
    drop has a channel cause, none is FUTURE, SEQ_JUMP or VALUE_JUMP."""
    mission = load_mission(f"examples/{name}.toml").with_overrides(duration_s=60.0)
    res = run_mission(mission)
    per = res.summary_extra["vehicles"]
    for v in per.values():
        dropped = v.get("received_dropped", {})
        for kind in ("future", "seq_jump", "value_jump"):
            assert dropped.get(kind, 0) == 0, (name, v)
    assert all(v["received_accepted"] > 0 for v in per.values())


def _item(kind, record, t_wall):
    return SimpleNamespace(kind=kind, record=record, key="k", payload=encode(record),
                           t_wall=t_wall, truth_xy=None)


def test_fleet_link_drops_the_issues_frp_forgery_and_keeps_its_clock():
    now = [1000.0]
    link = FleetLink(2, [1, 3], LinkConfig(), 0, speedup=10.0, clock=lambda: now[0],
                     duration_s=300.0)
    state = SimpleNamespace(t_mode_start=0.0)
    frp = CoordRecord.at(250, 7, 20.0, 3.0, 0.0)   # the supervisor's FRP
    link.on_record(_item(RecordKind.FRP, frp, now[0]))
    t_before = link.fleet_time(20.0, state)
    assert t_before == pytest.approx(20.0, abs=1e-6)
    forged = CoordRecord(250, 8, 2**32 - 20001, 3.0, 0.0)
    link.on_record(_item(RecordKind.FRP, forged, now[0]))
    assert link.dropped["frp_range"] == 1
    # an FRP inside the mission but far ahead of the fleet clock
    ahead = CoordRecord.at(250, 9, 20.0 + 10.0 * FLEET_MAX_LAG_S + 50.0, 3.0, 0.0)
    link.on_record(_item(RecordKind.FRP, ahead, now[0]))
    assert link.dropped["frp_future"] == 1
    assert link.fleet_time(20.0, state) == pytest.approx(t_before, abs=1e-6)


def test_fleet_link_drops_a_neighbour_record_far_ahead_of_the_fleet_clock():
    link = FleetLink(2, [1, 3], LinkConfig(), 0, speedup=1.0, duration_s=300.0)
    good = CoordRecord.at(1, 5, 10.0, 4.0, 0.0)
    bad = CoordRecord.at(1, 6, 10.0 + link.max_ahead_s + 1.0, 4.5, 0.0)
    for r in (good, bad):
        link.on_record(_item(RecordKind.COORD, r, 0.0))
    heard = link.receive(10.0, (0.0, 0.0), True)
    assert [h[0].seq for h in heard] == [5]
    assert link.dropped["future"] == 1
    # the sender's next true record is still delivered (the forgery held nothing back)
    link.on_record(_item(RecordKind.COORD, CoordRecord.at(1, 6, 11.0, 4.5, 0.0), 0.0))
    assert [h[0].seq for h in link.receive(11.0, (0.0, 0.0), True)] == [6]


def test_the_supervisor_does_not_count_a_forgery_as_the_vehicles_record():
    sup = Supervisor(load_mission("examples/fleet_pipeline.toml"), RunOptions(live=False))
    try:
        for k in range(5):
            sup._on_record(_item(RecordKind.COORD, CoordRecord.at(1, k, 2.0 * k, k, 0.0), 0.0))
        sup._on_record(_item(RecordKind.COORD, CoordRecord.at(1, 4 + 1000, 9.0, -500.0, 0.0),
                             0.0))
        sup._on_record(_item(RecordKind.COORD, CoordRecord.at(1, 5, 10.0, 5.0, 0.0), 0.0))
        assert sup.records[1] == [6, 96]
        assert sup.records_implausible == {1: {"seq_jump": 1}}
    finally:
        sup.cleanup()
