"""The SITL vehicle in process (no child process, no ground station): assembly from a
mission file, the law of each mode, faults, mission completion.

A :class:`vehicle_sim.sitl.Sitl` is stepped directly; its STATUSTEXTs are recorded by
replacing the endpoint's ``statustext``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import pytest

from autopilot.loop import Mode
from comms.mavlink import CommandRequest
from comms.mavlink_codec import mavlink
from comms.gcs import waypoint_items
from vehicle_sim.mission import load_mission, parse_mission
from vehicle_sim.__main__ import build_setup, default_mission
from autopilot.failsafe import Failsafe
from vehicle_sim.sitl import Sitl, SitlSettings

M = mavlink
ROOT = __file__.rsplit("/tests/", 1)[0]


def _sitl(mission, vid, has_path=True):
    setup = build_setup(mission, mission.vehicle(vid), has_path=has_path)
    s = Sitl(setup, SitlSettings(sysid=vid, listen="udpin:127.0.0.1:0"))
    s.texts = []
    s.endpoint.statustext = lambda sev, text: s.texts.append(text)
    return s


def _cmd(s, command, *params):
    p = tuple(params) + (0.0,) * (7 - len(params))
    return s.on_command(CommandRequest(command, p, (255, 190)))


@pytest.fixture
def default():
    s = _sitl(parse_mission(default_mission(4)), 4, has_path=False)
    yield s
    s.endpoint.close()


def test_mission_file_vehicle_has_its_path_law_gains_and_the_other_modes():
    s = _sitl(load_mission(f"{ROOT}/examples/auv_pf_case1.toml"), 1)
    try:
        assert s.mode is Mode.PATH_FOLLOWING
        assert set(s.controllers) == {Mode.PATH_FOLLOWING, Mode.PATH_TRACKING,
                                      Mode.TRAJECTORY_TRACKING}
        assert s.params.get("PF_K1") == 0.5 and s.params.get("PF_K2") == 0.1   # Table 5.3
        assert "PT_K_V" in s.params and "TT_K_V" not in s.params   # auv-tt is PT with k_v = 0
        assert s.controllers[Mode.TRAJECTORY_TRACKING].gains.k_v == 0.0
        assert s.params.get("CRUISE_SPEED") == 1.5
        assert _cmd(s, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_ACCEPTED
        for _ in range(50):
            s.step()
        snap = s.snapshot()
        assert snap.mission_total == 0 and snap.mission_state == M.MISSION_STATE_ACTIVE
        assert snap.nav is not None and math.isfinite(snap.nav.xtrack_m)
        assert s.t == pytest.approx(50 * s.dt) and s.dt == pytest.approx(s.setup.control_dt_s)
    finally:
        s.endpoint.close()


def test_a_failing_law_trips_the_guard_into_hold_with_a_fault_and_a_mode_change_clears_it(
        default):
    s = default
    assert s.mission_install(waypoint_items([(0, 5), (50, 5), (90, 30)]))[0] == 0
    assert _cmd(s, M.MAV_CMD_DO_SET_MODE, 1.0, 3.0).result == M.MAV_RESULT_ACCEPTED   # PF (starts IDLE)

    @dataclass(frozen=True)
    class Broken:
        inner: object
        after: int

        def init_memory(self, state, path, ref, tau0=None):
            return (0, self.inner.init_memory(state, path, ref, tau0))

        def step(self, state, path, ref, memory, dt):
            k, mem = memory
            if k >= self.after:
                raise FloatingPointError("division by zero in the law")
            out, mem = self.inner.step(state, path, ref, mem, dt)
            return out, (k + 1, mem)

    s.controllers[Mode.PATH_FOLLOWING] = Broken(s.controllers[Mode.PATH_FOLLOWING], 10)
    s._refresh_task()
    assert _cmd(s, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_ACCEPTED
    for _ in range(20):
        s.step()
    # the guard (issue 10): the vehicle's safe mode (HOLD by default), not ABORT
    assert s.mode is Mode.HOLD and s.vehicle.mode is Mode.HOLD and Failsafe.FAULT in s.flags
    assert any(t.startswith("Failsafe FAULT: Guard: law raised FloatingPointError: division "
                            "by zero") and t.endswith("safe mode HOLD") for t in s.texts), s.texts
    assert all(math.isfinite(v) for v in s.rig.world.state)
    snap = s.snapshot()
    assert snap.system_state == M.MAV_STATE_CRITICAL and snap.custom_mode == Mode.HOLD.value
    r = _cmd(s, M.MAV_CMD_DO_SET_MODE, float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 3.0)
    assert r.result == M.MAV_RESULT_ACCEPTED
    assert Failsafe.FAULT not in s.flags and s.mode is Mode.PATH_FOLLOWING


def test_a_non_finite_command_is_a_fault(default):
    s = default
    assert s.mission_install(waypoint_items([(0, 5), (50, 5), (90, 30)]))[0] == 0
    assert _cmd(s, M.MAV_CMD_DO_SET_MODE, 1.0, 3.0).result == M.MAV_RESULT_ACCEPTED   # PF (starts IDLE)

    @dataclass(frozen=True)
    class NaNLaw:
        inner: object

        def init_memory(self, state, path, ref, tau0=None):
            return self.inner.init_memory(state, path, ref, tau0)

        def step(self, state, path, ref, memory, dt):
            out, mem = self.inner.step(state, path, ref, memory, dt)
            return replace(out, tau_r=math.nan), mem

    s.controllers[Mode.PATH_FOLLOWING] = NaNLaw(s.controllers[Mode.PATH_FOLLOWING])
    s._refresh_task()
    _cmd(s, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    s.step()
    assert s.mode is Mode.HOLD    # the guard's safe mode (issue 10), was ABORT
    assert any("Failsafe FAULT: Guard: non-finite command tau_r = nan" in t
               for t in s.texts), s.texts
    s.step()
    assert all(math.isfinite(v) for v in s.rig.world.state)


def test_pt_and_tt_run_on_an_uploaded_path_and_the_mission_completes(default):
    s = default
    assert s.mission_install(waypoint_items([(0, 0), (20, 0), (40, 5)]))[0] == 0
    for mode in (Mode.PATH_TRACKING, Mode.TRAJECTORY_TRACKING, Mode.PATH_FOLLOWING):
        r = _cmd(s, M.MAV_CMD_DO_SET_MODE, float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                 float(mode.value))
        assert r.result == M.MAV_RESULT_ACCEPTED
        if not s.armed:
            assert _cmd(s, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_ACCEPTED
        for _ in range(100):
            s.step()
        assert s.vehicle.mode is mode and s.vehicle.last is not None
    for _ in range(4000):
        s.step()
        if s.mission_complete:
            break
    assert s.mission_complete and s.mode is Mode.HOLD
    assert "Mission complete: holding" in s.texts


def test_disarmed_vehicle_puts_out_no_thrust(default):
    s = default
    assert _cmd(s, M.MAV_CMD_DO_SET_MODE, 1.0, 16.0).result == M.MAV_RESULT_ACCEPTED
    for _ in range(5):
        s.step()
    assert s.vehicle.tau == (0.0, 0.0, 0.0)
    assert set(s.snapshot().servo_pwm) == {1500}


def test_docs_list_every_parameter_with_its_default_and_every_stream_with_its_rate(default):
    """docs/mavlink.md is the contract: it must not drift from the code."""
    from comms.mavlink_codec import STREAMS

    doc = open(f"{ROOT}/docs/mavlink.md", encoding="utf-8").read()
    rows = {}
    for line in doc.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 5 and cells[0].startswith("`") and cells[0].endswith("`"):
            rows.setdefault(cells[0].strip("`"), []).append(float(cells[4]))
    auv = _sitl(load_mission(f"{ROOT}/examples/auv_pf_case1.toml"), 1)
    try:
        for s in (default, auv):
            for spec in s.params.specs:
                assert spec.name in rows, f"{spec.name} missing from docs/mavlink.md"
                if s is default or spec.name[:3] in ("TT_", "PF_", "PT_"):
                    assert any(v == pytest.approx(spec.default, rel=1e-5)
                               for v in rows[spec.name]), spec.name
    finally:
        auv.endpoint.close()
    for st in STREAMS:
        line = next((ln for ln in doc.splitlines() if ln.startswith(f"| {st.name} |")), None)
        assert line is not None, f"stream {st.name} missing from docs/mavlink.md"
        rate = line.split("|")[2].strip().split()[0]
        assert float(rate) == st.default_hz, st.name


def test_paced_loop_counts_the_control_periods_that_start_late():
    """A 0.5 s stall of the wall clock at t = 0.4 s (step 20 of 50 at 50 Hz): the loop
    runs behind until it has caught up (max_lag 10 s: no re-anchoring), and every period
    that starts more than one period (20 ms) after its scheduled instant is counted, then
    sent as NAMED_VALUE_INT STEPS / LATE_STEPS."""
    import time

    from comms.mavlink_codec import STREAM_BY_ID

    jump = [0.0]

    def clock():
        return time.monotonic() + jump[0]

    mission = parse_mission(default_mission(4))
    setup = build_setup(mission, mission.vehicle(4), has_path=False)
    s = Sitl(setup, SitlSettings(sysid=4, listen="udpin:127.0.0.1:0", speedup=1.0,
                                 duration_s=1.0, max_lag_s=10.0), clock=clock)
    plain_step = s.step

    def step():
        if s.k == 20:
            jump[0] = 0.5
        plain_step()

    s.step = step
    try:
        assert s.run_loop() == 0
    finally:
        s.endpoint.close()
    assert s.paced_steps == 50 and s.overruns == 0
    # the periods at t = 0.40 .. 0.88 s start 500 - (t - 0.40) * 1000 ms late once the
    # loop sprints (a fraction of a ms each): steps 21 .. ~43 are more than 20 ms late (~23)
    assert 22 <= s.late_steps <= 27, s.late_steps
    named = {m.name: m.value for m in
             STREAM_BY_ID[M.MAVLINK_MSG_ID_NAMED_VALUE_INT].encode(s.snapshot(), None)}
    assert named == {"FAILSAFE": 0, "STEPS": 50, "LATE_STEPS": s.late_steps}
