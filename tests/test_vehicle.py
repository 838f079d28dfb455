"""The one onboard vehicle (autopilot.vehicle.Vehicle): its modes, COORDINATED among them,
and the same object under every driver (fleet sim, the SITL, a hand-written loop)."""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autopilot.coordinated import Outgoing
from autopilot.loop import LoopState, Mode, loop_step
from autopilot.types import VehicleState
from autopilot.vehicle import Vehicle
from comms.coordination import CoordRecord, clip_aux, quantize
from fleet.sim import run_mission
from vehicle_sim.__main__ import build_setup
from vehicle_sim.mission import load_mission, parse_mission
from vehicle_sim.rig import build_rig
from vehicle_sim.sitl import Sitl, SitlSettings

ROOT = Path(__file__).resolve().parent.parent
TRIANGLE = ROOT / "examples" / "ch6_triangle_3_unicycles.toml"


def _ideal_triangle(duration_s: float = 6.0):
    """The chapter-6 triangle with the ideal link (a record every period, no loss)."""
    text = TRIANGLE.read_text().replace("message_period_s = 2.0", "")
    text = text.replace("duration_s = 60.0", f"duration_s = {duration_s}")
    return parse_mission(tomllib.loads(text), file="<triangle>")


def test_every_driver_gets_the_same_vehicle_class():
    m = load_mission(ROOT / "examples" / "fleet_pipeline.toml")
    spec = m.vehicles[0]
    assert type(build_rig(m, spec).vehicle) is Vehicle
    setup = build_setup(m, spec, coordinated=True)
    s = Sitl(setup, SitlSettings(sysid=spec.id, listen="udpin:127.0.0.1:0", speedup=0.0))
    try:
        assert s.vehicle is setup.rig.vehicle and type(s.vehicle) is Vehicle
        # the selected mode is the mission's law; the loop is IDLE until armed
        assert s.mode is Mode.PATH_FOLLOWING and s.vehicle.mode is Mode.IDLE
        assert s.vehicle.task.coordination is not None
        assert Mode.COORDINATED in s.vehicle.task.controllers
    finally:
        s.endpoint.close()


def test_a_hand_loop_over_vehicle_step_reproduces_fleet_sim_bitwise():
    """Three vehicles stepped by hand (each record handed to the neighbours at once, as the
    ideal channel does) give fleet sim's path parameters exactly: COORDINATED is the
    vehicle's own mode, not something the runner does around it."""
    m = _ideal_triangle()
    res = run_mission(m)
    rigs = [build_rig(m, s) for s in m.vehicles]
    assert all(r.vehicle.mode is Mode.COORDINATED for r in rigs)
    dt = m.sim.control_dt_s
    n = int(round(m.duration_s / dt))
    params = {r.vehicle.id: [] for r in rigs}
    for k in range(n + 1):
        t = k * dt
        inbox: dict[int, list] = {r.vehicle.id: [] for r in rigs}
        if k < n:
            for r in rigs:
                out = r.broadcast(t, dt)
                assert isinstance(out, Outgoing) and out.sender == r.vehicle.id
                rec = quantize(CoordRecord.at(out.sender, out.seq, out.t_s, out.value,
                                              clip_aux(out.aux)))
                for j in r.vehicle.task.coordination.neighbours:
                    inbox[j].append((rec, t))
        for r in rigs:
            r.control(t, dt, inbox[r.vehicle.id])
            params[r.vehicle.id].append(r.vehicle.last.path_param)
        if k < n:
            for r in rigs:
                r.advance(dt)
    tel = res.telemetry
    per_log = int(round(m.sim.log_dt_s / dt))
    ticks = [k for k in range(n + 1) if k % per_log == 0 or k == n]
    for vid, series in params.items():
        logged = tel["path_param"][tel["id"] == vid]
        mine = np.array([series[k] for k in ticks])
        assert mine.shape == logged.shape and np.array_equal(mine, logged), vid
    # and the vehicles moved along their paths (the comparison is not of constants)
    assert np.ptp(tel["path_param"]) > 3.0


def test_step_sends_the_due_record_and_counts_the_schedule():
    """The triangle's records every 2 s at 20 Hz: vehicle 1 (phase 0) sends at periods 0,
    40, 80, ...; vehicle 2 at its staggered phase round(1 * 40 / 3) = 13."""
    m = load_mission(TRIANGLE)
    r1, r2 = (build_rig(m, s) for s in m.vehicles[:2])
    dt = m.sim.control_dt_s
    sent = {1: [], 2: []}
    for k in range(90):
        for r in (r1, r2):
            out = r.step(k * dt, dt)
            if out.record is not None:
                sent[r.vehicle.id].append((k, out.record.seq))
            r.advance(dt)
    assert sent[1] == [(0, 0), (40, 1), (80, 2)]
    assert sent[2] == [(13, 0), (53, 1)]
    assert r1.vehicle.coord.broadcasts == 3 and r2.vehicle.coord.broadcasts == 2


def test_a_vehicle_joining_late_numbers_its_records_above_its_past():
    """Entering COORDINATED at fleet time 100 s (a restarted process), message period 2 s:
    the first record's seq is int(100 / 2) + 16 = 66 and the schedule counter is at
    period 100 / 0.05 = 2000."""
    m = load_mission(TRIANGLE)
    rig = build_rig(m, m.vehicles[0], mode=Mode.HOLD)
    v = rig.vehicle
    meas = rig.world.measure()
    v.set_mode(Mode.COORDINATED, meas, 0.0)
    out = v.step(meas, 0.0, m.sim.control_dt_s, t_fleet=100.0)
    assert out.record is not None and out.record.seq == 66 and out.record.t_s == 100.0
    assert v.coord.k == 2001


def test_coordinated_needs_a_coordination_and_loop_step_refuses_it():
    m = load_mission(ROOT / "examples" / "auv_pf_case1.toml")
    rig = build_rig(m, m.vehicles[0])
    v = rig.vehicle
    meas = rig.world.measure()
    with pytest.raises(ValueError, match=r"COORDINATED: no coordination configured"):
        v.set_mode(Mode.COORDINATED, meas, 0.0)
    assert v.mode is Mode.PATH_FOLLOWING
    with pytest.raises(ValueError, match="run by autopilot.vehicle.Vehicle"):
        loop_step(v.task, meas, 0.0, LoopState(mode=Mode.COORDINATED), 0.02)


def test_leaving_and_reentering_coordinated_starts_a_fresh_neighbour_table():
    m = load_mission(TRIANGLE)
    rig = build_rig(m, m.vehicles[1])
    v = rig.vehicle
    dt = m.sim.control_dt_s
    rec = quantize(CoordRecord.at(1, 5, 0.0, 0.5))
    v.step(rig.world.measure(), 0.0, dt, [(rec, 0.0)])
    assert v.coord.table.entry(1).seq == 5
    v.set_mode(Mode.HOLD, rig.world.measure(), dt)
    assert v.coord is None and v.active_path is v.task.path
    v.set_mode(Mode.COORDINATED, rig.world.measure(), 2 * dt)
    v.step(rig.world.measure(), 2 * dt, dt)
    assert v.coord.table.entry(1) is None and v.coord.broadcasts in (0, 1)


def test_the_vehicle_state_has_no_public_writer():
    m = load_mission(TRIANGLE)
    v = build_rig(m, m.vehicles[0]).vehicle
    for name in ("state", "mode", "coord", "task", "output"):
        with pytest.raises(AttributeError):
            setattr(v, name, None)
    with pytest.raises(AttributeError):
        v.anything_else = 1          # __slots__: no attribute can be added from outside


def test_vehicle_id_is_checked():
    m = load_mission(TRIANGLE)
    task = build_rig(m, m.vehicles[0]).vehicle.task
    with pytest.raises(ValueError, match=r"vehicle_id: expected an integer in 1..250, got 0"):
        Vehicle(0, task)


def test_abort_zeroes_the_command():
    m = load_mission(ROOT / "examples" / "auv_pf_case1.toml")
    rig = build_rig(m, m.vehicles[0])
    out = rig.step(0.0, m.sim.control_dt_s)
    assert out.mode is Mode.PATH_FOLLOWING and any(abs(x) > 0 for x in out.tau)
    rig.vehicle.abort()
    out = rig.step(0.02, m.sim.control_dt_s)
    assert out.mode is Mode.ABORT and out.tau == (0.0, 0.0, 0.0) and out.control is None
    assert math.isfinite(rig.world.measure().x)
