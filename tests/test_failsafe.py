"""The failsafe monitor as pure onboard logic (:mod:`autopilot.failsafe`): times, values
and settings in, events and latched flags out; no endpoint, no clock."""
from __future__ import annotations

from dataclasses import dataclass

from autopilot.failsafe import (Failsafe, FailsafeEvent, FailsafeMonitor, Severity)
from autopilot.loop import Mode
from autopilot.types import VehicleState

PARAMS = {"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 5.0, "FS_GCS_ACTION": 1,
          "FENCE_ENABLE": 1, "FENCE_RADIUS": 100.0, "FS_SAT_ENABLE": 1, "FS_SAT_TIME": 0.1}


def test_gcs_lost_fires_once_after_the_timeout_asks_for_hold_and_clears_on_a_heartbeat():
    fs = FailsafeMonitor()
    assert fs.check_gcs(100.0, True, Mode.PATH_FOLLOWING, PARAMS) is None   # none heard yet
    assert fs.gcs_heard(1.0) is None
    assert fs.check_gcs(6.0, True, Mode.PATH_FOLLOWING, PARAMS) is None     # 5 s: not more
    ev = fs.check_gcs(6.02, True, Mode.PATH_FOLLOWING, PARAMS)
    assert ev == FailsafeEvent(
        Severity.CRITICAL, "Failsafe GCS_LOST: last GCS heartbeat t=1.000 s, timeout 5 s, "
        "fired t=6.020 s; action hold", Mode.HOLD, "GCS failsafe")
    assert fs.flags == Failsafe.GCS_LOST
    assert fs.check_gcs(7.0, True, Mode.HOLD, PARAMS) is None                # latched
    ev = fs.gcs_heard(8.5)
    assert (ev.severity, ev.text, ev.mode) == (
        Severity.NOTICE, "GCS heartbeat regained at t=8.500 s: failsafe cleared", None)
    assert fs.flags == Failsafe(0)


def test_gcs_lost_disarmed_reports_the_action_not_applied():
    fs = FailsafeMonitor()
    fs.gcs_heard(0.0)
    ev = fs.check_gcs(5.5, False, Mode.IDLE, dict(PARAMS, FS_GCS_ACTION=2))
    assert ev.mode is None
    assert ev.text.endswith("; action abort (not applied: disarmed)")


def test_geofence_aborts_when_armed_and_clears_back_inside():
    fs = FailsafeMonitor()
    inside, outside = VehicleState(60.0, 80.0, 0.0, 0.0), VehicleState(60.0, 80.5, 0.0, 0.0)
    assert fs.check_fence(1.0, inside, True, Mode.PATH_FOLLOWING, PARAMS) is None  # 100.0 m
    ev = fs.check_fence(1.25, outside, True, Mode.PATH_FOLLOWING, PARAMS)
    assert ev == FailsafeEvent(Severity.CRITICAL, "Failsafe GEOFENCE: 100.4 m from home > "
                               "FENCE_RADIUS 100 m at t=1.250 s; action ABORT",
                               Mode.ABORT, "geofence")
    assert fs.check_fence(1.5, outside, True, Mode.ABORT, PARAMS) is None
    ev = fs.check_fence(2.0, inside, True, Mode.ABORT, PARAMS)
    assert ev.text == "Back inside the geofence (100.0 m <= 100 m)" and ev.mode is None
    assert fs.flags == Failsafe(0)


@dataclass
class _Alloc:
    at_limit: tuple
    saturated: frozenset = frozenset()


@dataclass
class _Table:
    names: tuple = ("port", "starboard")


def test_saturation_is_reported_after_fs_sat_time_and_cleared_after_one_second():
    fs = FailsafeMonitor()
    sat, free = _Alloc((False, True)), _Alloc((False, False))
    events = [fs.check_saturation(0.02 * k, True, sat, _Table(), PARAMS) for k in range(6)]
    fired = [(k, e) for k, e in enumerate(events) if e is not None]
    assert [k for k, _ in fired] == [5]                  # 0.10 s after it began at t = 0
    assert fired[0][1].text == ("Failsafe THRUST_SATURATION: starboard at limit for 0.10 s "
                                "(since t=0.000 s; DOFs cut: none cut)")
    assert fs.flags == Failsafe.THRUST_SATURATION
    assert fs.check_saturation(1.0, True, free, _Table(), PARAMS) is None    # clear starts
    assert fs.check_saturation(1.98, True, free, _Table(), PARAMS) is None
    ev = fs.check_saturation(2.0, True, free, _Table(), PARAMS)
    assert (ev.severity, ev.text) == (Severity.NOTICE, "Thruster saturation cleared")
    assert fs.flags == Failsafe(0)


def test_a_fault_is_reported_once_and_cleared_by_a_mode_selection():
    fs = FailsafeMonitor()
    ev = fs.fault(3.0, "control law failed (boom)")
    assert ev.text == "Failsafe FAULT at t=3.000 s: control law failed (boom); ABORT"
    assert fs.fault(3.02, "again") is None and fs.flags == Failsafe.FAULT
    fs.clear_fault()
    assert fs.flags == Failsafe(0)
