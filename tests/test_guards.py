"""The onboard command guard (issue 10, item 3): a law that raises, a non-finite command or
law memory, or a command out of the vehicle's envelope puts the vehicle in its safe mode
(HOLD or SURFACE, ``[failsafe] safe_mode``), the reason is recorded, nothing non-finite
reaches the plant, and ``fleet sim`` runs on and writes the event to summary.json.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, replace

import numpy as np
import pytest

from autopilot.failsafe import Failsafe
from autopilot.guard import DEFAULT_MARGIN, Envelope, Guard, GuardTrip, TripKind
from autopilot.loop import Mode
from autopilot.models import INFANTE, SIRENE, UNICYCLE_CH4
from comms.mavlink import CommandRequest
from comms.mavlink_codec import mavlink
from fleet.cli import main as fleet_main
from fleet.report import compute_summary, merge_extra
from fleet.sim import guard_figures, run_mission
from vehicle_sim.mission import MissionError, parse_mission
from vehicle_sim.__main__ import build_setup
from vehicle_sim.rig import build_rig
from vehicle_sim.sitl import Sitl, SitlSettings
from vehicle_sim.world import ForceCommand

ROOT = __file__.rsplit("/tests/", 1)[0]


#: The thesis's case 1 (SIRENE, S-path, Tables 5.1-5.3), written out here rather than read
#: from examples/auv_pf_case1.toml (which now runs the robust law with thrusters): these
#: tests need the literal law (``variant = "thesis"``, the (5.21) yaw-rate law) on ideal
#: actuators, which trips at 50 Hz and converges at 200 Hz. physics_dt_s = 0.005 s divides
#: every control period used here (50 and 200 Hz).
CASE1_TOML = """
[mission]
name = "guard-case1"
duration_s = {duration_s}
seed = 0

[sim]
physics_dt_s = 0.005
control_rate_hz = {rate_hz}
log_rate_hz = 10
plant = "dynamic"

[path]
type = "s-path"
tau_range = [0.0, 150.0]

[defaults]
model = "sirene"
controller = "auv-pf"
actuation = "under"

[defaults.gains]
k0 = 0.1
k1 = 0.5
k2 = 0.1
k3 = 0.1
k4 = 0.1
side_slip = "model"
yaw_rate_law = "cascade"
variant = "thesis"

[defaults.reference]
speed_m_s = 1.5

[[vehicle]]
id = 1
name = "SIRENE"
tau0 = 0.0
start = {{ x = 60.0, y = -20.0, psi = 1.5707963267948966, u = 0.1, v = 0.0, r = 0.0 }}
"""


def _case1_text(rate_hz: float = 50.0, duration_s: float = 5.0) -> str:
    return CASE1_TOML.format(rate_hz=rate_hz, duration_s=duration_s)


def _case1(rate_hz: float = 50.0, duration_s: float = 5.0, **failsafe) -> dict:
    """The thesis's case 1, literal law, ideal actuators, at ``rate_hz``."""
    data = tomllib.loads(_case1_text(rate_hz, duration_s))
    if failsafe:
        data["failsafe"] = failsafe
    return data


# ---------------------------------------------------------------------- the envelope ----
def test_envelope_comes_from_the_thrusters_and_the_design_envelope():
    e = Envelope.for_model(SIRENE)
    # default_table(SIRENE): stern pair +-5803.4 N at y = +-0.5 m, tunnel 449.55 N at x = 1.4 m
    assert e.tau_max == pytest.approx((2 * 5803.354946, 449.55, 5803.354946 + 1.4 * 449.55))
    assert (e.speed_max_m_s, e.yaw_rate_max_rad_s, e.margin) == (2.0, 0.55, DEFAULT_MARGIN)
    i = Envelope.for_model(INFANTE)
    assert (i.speed_max_m_s, i.yaw_rate_max_rad_s) == (4.0, 0.2)
    u = Envelope.for_model(UNICYCLE_CH4, margin=2.0)
    # unicycle_table: each wheel max(F/2, N/(2L)) = max(5, 10/0.4) = 25 N, both forward
    assert u.tau_max[0] == pytest.approx(50.0)
    assert u.speed_max_m_s == 1.2 and u.yaw_rate_max_rad_s == pytest.approx(1.5 * math.pi)
    with pytest.raises(ValueError, match="margin: expected a number >= 1"):
        Envelope.for_model(SIRENE, margin=0.5)
    with pytest.raises(ValueError, match="safe_mode: expected one of HOLD, SURFACE"):
        Guard(Mode.ABORT)


def test_the_guard_names_what_it_found():
    g = Guard(envelope=Envelope((100.0, 10.0, 50.0), 2.0, 0.5, margin=10.0))
    assert g.check(None, (999.0, 0.0, 0.0), None) is None
    assert g.check(None, (1001.0, 0.0, 0.0), None) == (
        TripKind.OUT_OF_ENVELOPE, "command out of envelope: |tau_u| = 1001 N > 10 x 100 N")
    assert g.check(None, (0.0, 0.0, math.inf), None) == (
        TripKind.NON_FINITE_COMMAND, "non-finite command tau_r = inf")

    @dataclass(frozen=True)
    class Mem:
        tau: float
        w: tuple

    assert g.check(None, (0.0, 0.0, 0.0), Mem(1.0, (0.0, math.nan))) == (
        TripKind.NON_FINITE_MEMORY, "non-finite law memory memory.w[1] = nan")


# ---------------------------------------------------------------- fleet sim, case 1 -----
def test_case1_at_50hz_holds_with_the_reason_and_fleet_sim_writes_its_outputs(tmp_path,
                                                                             capsys):
    """The issue's reproduction: before the guard, ``fleet sim`` stopped with
    ``ValueError: command.tau_r: expected a finite number`` and wrote nothing."""
    mission = parse_mission(_case1(50.0, 5.0))
    res = run_mission(mission)
    tel = res.telemetry
    assert list(tel["mode"][:1]) == ["PATH_FOLLOWING"] and set(tel["mode"][1:]) == {"HOLD"}
    for c in ("x", "y", "psi", "u", "v", "r", "tau_u", "tau_r"):
        assert all(math.isfinite(v) for v in tel[c]), c
    summary = merge_extra(compute_summary(tel, mission), res.summary_extra)
    [ev] = summary["events"]
    assert ev["vehicle"] == 1 and ev["t"] == pytest.approx(0.04)
    assert (ev["type"], ev["kind"], ev["mode"], ev["safe_mode"]) == (
        "guard_trip", "out_of_envelope", "PATH_FOLLOWING", "HOLD")
    # ideal actuators: margin 1000 over SIRENE's 6433 N m of yaw moment
    assert ev["reason"].startswith("command out of envelope: |tau_r| = 1.405e+07 N m > "
                                   "1000 x 6433 N m"), ev
    assert summary["vehicles"]["1"]["final_mode"] == "HOLD"
    assert summary["vehicles"]["1"]["guard_trips"] == 1

    # the same through the CLI: outputs written, the event in summary.json
    f = tmp_path / "case1_50hz.toml"
    f.write_text(_case1_text(50, 3.0))
    out = tmp_path / "out"
    assert fleet_main(["sim", str(f), "--out", str(out), "--no-plots"]) == 0
    assert ("vehicle 1: Guard: command out of envelope: |tau_r| = 1.405e+07 N m > 1000 x "
            "6433 N m in PATH_FOLLOWING at t=0.040 s; safe mode HOLD") in capsys.readouterr().out
    disk = json.loads((out / "summary.json").read_text())
    assert [e["kind"] for e in disk["events"]] == ["out_of_envelope"]
    assert "HOLD" in (out / "telemetry.csv").read_text()


def test_without_the_envelope_the_nan_is_caught_before_the_plant():
    """``envelope = false``: the law at 50 Hz runs until its command is NaN; the guard
    catches it (non-finite command or memory) and the plant never gets it."""
    mission = parse_mission(_case1(50.0, 5.0, envelope=False, safe_mode="SURFACE"))
    rig = build_rig(mission, mission.vehicles[0])
    dt = mission.sim.control_dt_s
    for k in range(int(5.0 / dt)):
        out = rig.control(k * dt, dt)
        if out.trip is not None:
            break
        rig.advance(dt)
    trip = out.trip
    assert trip is not None and trip.safe_mode is Mode.SURFACE
    assert trip.kind in (TripKind.NON_FINITE_COMMAND, TripKind.NON_FINITE_MEMORY,
                         TripKind.LAW_ERROR), trip
    assert out.mode is Mode.SURFACE and out.tau == (0.0, 0.0, 0.0)
    assert rig.command.tau_u == 0.0 and rig.command.tau_r == 0.0
    assert rig.vehicle.mode is Mode.SURFACE and rig.vehicle.state.memory is None
    rig.advance(dt)
    assert rig.vehicle.trips == (trip,)


# ------------------------------------------------------------- injected law failures ----
@dataclass(frozen=True)
class _Sabotage:
    """A law that, from period ``after`` on, does ``what`` (a wrapper of a real law)."""

    inner: object
    after: int
    what: str

    def init_memory(self, state, path, ref, tau0=None):
        return (0, self.inner.init_memory(state, path, ref, tau0))

    def step(self, state, path, ref, memory, dt):
        k, mem = memory
        out, mem = self.inner.step(state, path, ref, mem, dt)
        if k >= self.after:
            if self.what == "raise":
                raise ZeroDivisionError("float division by zero")
            if self.what == "nan-command":
                out = replace(out, tau_r=math.nan)
            if self.what == "nan-memory":
                return out, (k + 1, replace(mem, tau=math.nan))
        return out, (k + 1, mem)


def _sabotaged_rig(what: str, after: int = 5):
    """thesis case 1 at its 200 Hz (converging) with the law sabotaged at period ``after``."""
    mission = parse_mission(_case1(200.0, 1.0))
    rig = build_rig(mission, mission.vehicles[0])
    v = rig.vehicle
    ctrl = v.task.controllers[Mode.PATH_FOLLOWING]
    v.set_task(replace(v.task, controllers={Mode.PATH_FOLLOWING: _Sabotage(ctrl, after, what)}))
    return rig, mission.sim.control_dt_s


@pytest.mark.parametrize("what, kind, reason", [
    ("raise", TripKind.LAW_ERROR, "law raised ZeroDivisionError: float division by zero"),
    ("nan-command", TripKind.NON_FINITE_COMMAND, "non-finite command tau_r = nan"),
    ("nan-memory", TripKind.NON_FINITE_MEMORY, "non-finite law memory memory[1].tau = nan"),
])
def test_an_injected_failure_trips_into_hold_in_the_period_it_happens(what, kind, reason):
    rig, dt = _sabotaged_rig(what)
    sent = []
    for k in range(20):
        out = rig.control(k * dt, dt)
        sent.append(rig.command)
        rig.advance(dt)
    v = rig.vehicle
    [trip] = v.trips
    assert (trip.kind, trip.reason, trip.mode, trip.safe_mode) == (
        kind, reason, Mode.PATH_FOLLOWING, Mode.HOLD)
    assert trip.t == pytest.approx(5 * dt)          # the period it happened in
    assert trip.text == (f"Guard: {reason} in PATH_FOLLOWING at t={5 * dt:.3f} s; "
                         f"safe mode HOLD")
    assert GuardTrip.parse("Failsafe FAULT: " + trip.text) == trip
    assert v.mode is Mode.HOLD and out.mode is Mode.HOLD and out.control is None
    for c in sent:
        assert all(math.isfinite(x) for x in (c.tau_u, c.tau_v, c.tau_r)), c
    assert all(math.isfinite(x) for x in rig.world.state)


def test_safe_mode_setting_is_validated_with_the_field_and_the_allowed_values():
    assert parse_mission(_case1(safe_mode="surface")).failsafe.safe_mode is Mode.SURFACE
    assert parse_mission(_case1()).failsafe.safe_mode is Mode.HOLD
    with pytest.raises(MissionError) as ei:
        parse_mission(_case1(safe_mode="HOVER"))
    msg = str(ei.value)
    assert "failsafe.safe_mode" in msg and '"HOLD", "SURFACE"' in msg and "HOVER" in msg
    with pytest.raises(MissionError, match='did you mean "SURFACE"'):
        parse_mission(_case1(safe_mode="SURFAC"))
    with pytest.raises(MissionError, match=r"failsafe\.safe_mode.*wrong type"):
        parse_mission(_case1(safe_mode=1))
    with pytest.raises(MissionError, match=r"failsafe\.envelope_margin"):
        parse_mission(_case1(envelope_margin=0.5))
    with pytest.raises(MissionError, match=r"failsafe\.safemode.*safe_mode"):
        parse_mission(_case1(safemode="HOLD"))
    fs = parse_mission(_case1(envelope_margin=3.0)).failsafe
    assert fs.margin(True) == 3.0 and fs.margin(False) == 3.0
    fs = parse_mission(_case1()).failsafe
    assert (fs.margin(True), fs.margin(False)) == (10.0, 1000.0)
    assert math.isinf(parse_mission(_case1(envelope=False)).failsafe.margin(True))


# ------------------------------------------------------------------ a coordinated fleet --
def test_a_fleet_member_that_trips_holds_and_the_fleet_runs_on():
    """The three-INFANTE pipeline (examples/fleet_pipeline.toml, ideal actuators) at 10 Hz
    instead of 50: vehicle 3's law leaves the envelope at t = 11.1 s; it holds, the
    others stay in COORDINATED, and the run writes its coordination figures."""
    with open(f"{ROOT}/examples/fleet_pipeline.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["sim"]["control_rate_hz"] = 10.0
    data["mission"]["duration_s"] = 15.0
    mission = parse_mission(data)
    res = run_mission(mission)
    summary = merge_extra(compute_summary(res.telemetry, mission), res.summary_extra)
    [ev] = summary["events"]
    assert (ev["vehicle"], ev["mode"], ev["safe_mode"], ev["kind"]) == (
        3, "COORDINATED", "HOLD", "out_of_envelope")
    assert ev["t"] == pytest.approx(11.1)
    assert ev["reason"].startswith("command out of envelope: |tau_r| = ")
    assert ev["reason"].endswith(" N m > 1000 x 1.508e+04 N m")
    modes = {k: v["final_mode"] for k, v in summary["vehicles"].items()}
    assert modes == {"1": "COORDINATED", "2": "COORDINATED", "3": "HOLD"}
    assert [v["guard_trips"] for v in summary["vehicles"].values()] == [0, 0, 1]
    assert "coordination" in summary["fleet"]
    tel = res.telemetry
    assert all(math.isfinite(v) for c in ("x", "y", "tau_u", "tau_r") for v in tel[c])


# ------------------------------------------------------------------------- the SITL -----
def test_sitl_reports_the_trip_and_shows_the_surface_mode_in_its_heartbeat():
    mission = parse_mission(_case1(50.0, 5.0, safe_mode="SURFACE"))
    setup = build_setup(mission, mission.vehicle(1))
    s = Sitl(setup, SitlSettings(sysid=1, listen="udpin:127.0.0.1:0"))
    texts = []
    s.endpoint.statustext = lambda sev, text: texts.append((sev, text))
    try:
        assert s.on_command(CommandRequest(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                           (1.0,) + (0.0,) * 6, (255, 190))).result == 0
        for _ in range(10):
            s.step()
        assert s.mode is Mode.SURFACE and s.vehicle.mode is Mode.SURFACE
        [(sev, text)] = [t for t in texts if "Guard:" in t[1]]
        assert sev == mavlink.MAV_SEVERITY_CRITICAL
        assert text.startswith("Failsafe FAULT: Guard: command out of envelope: |tau_r| = ")
        assert text.endswith(" N m > 1000 x 6433 N m in PATH_FOLLOWING at t=0.040 s; "
                             "safe mode SURFACE")
        snap = s.snapshot()
        assert snap.custom_mode == Mode.SURFACE.value == 32 and Failsafe.FAULT in s.flags
        assert s.vehicle.tau == (0.0, 0.0, 0.0)
        assert all(math.isfinite(v) for v in s.rig.world.state)
    finally:
        s.endpoint.close()


@pytest.mark.slow
def test_fleet_run_finishes_and_writes_the_trip_as_an_event(tmp_path):
    """``fleet run``: one SITL process (case 1 at 50 Hz), 3 s at speed-up 4."""
    pytest.importorskip("zenoh")
    f = tmp_path / "case1_50hz.toml"
    f.write_text(_case1_text(50, 130.0))
    out = tmp_path / "run"
    code = fleet_main(["run", str(f), "--out", str(out), "--duration", "3", "--speedup", "4",
                       "--base-port", "auto", "--no-plots", "--no-tlogs", "--quiet"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    [ev] = summary["events"]
    assert (ev["vehicle"], ev["type"], ev["kind"], ev["mode"], ev["safe_mode"]) == (
        1, "guard_trip", "out_of_envelope", "PATH_FOLLOWING", "HOLD")
    assert ev["reason"].startswith("command out of envelope: |tau_r| = ")
    assert 0.0 < ev["t"] < 3.0
    assert summary["vehicles"]["1"]["final_mode"] == "HOLD"
    assert "HOLD" in (out / "telemetry.csv").read_text()


def test_a_failing_world_aborts_its_vehicle_and_is_put_back_at_rest():
    """What the guard cannot see: a plant whose integration fails under a finite force
    (here 1e300 N m on SIRENE). ``fleet sim`` goes on (:meth:`Rig.advance_or_recover`)."""
    mission = parse_mission(_case1(50.0, 1.0))
    rig = build_rig(mission, mission.vehicles[0])
    dt = mission.sim.control_dt_s
    rig.control(0.0, dt)
    pose = (rig.meas.x, rig.meas.y, rig.meas.psi)
    rig.command = ForceCommand(0.0, 0.0, 1e300)
    with np.errstate(all="ignore"):
        why = rig.advance_or_recover(dt)
    assert why is not None and why.startswith(("non-finite plant state", "plant step failed"))
    assert rig.faults == [(pytest.approx(dt), Mode.PATH_FOLLOWING, why)]
    assert rig.vehicle.mode is Mode.ABORT
    assert tuple(rig.world.state[:3]) == pytest.approx(pose)
    assert tuple(rig.world.state[3:6]) == (0.0, 0.0, 0.0)
    assert rig.world.t_s == pytest.approx(dt)
    out = rig.control(dt, dt)
    assert out.mode is Mode.ABORT and out.tau == (0.0, 0.0, 0.0)
    assert rig.advance_or_recover(dt) is None
    summary = guard_figures([rig])
    [ev] = summary["guard_events"]
    assert (ev["type"], ev["mode"], ev["safe_mode"], ev["reason"]) == (
        "plant_fault", "PATH_FOLLOWING", "ABORT", why)
    assert summary["vehicles"][1] == {"guard_trips": 0, "plant_faults": 1}
