"""The run's settings: ``[mission]``, ``[sim]``, ``[world]``, ``[report]`` and
``[failsafe]``."""
from __future__ import annotations

import difflib

from autopilot.loop import Mode

from .schema import (MAX_DURATION_S, MAX_PACE_QUANTUM_S, PACE_QUANTUM_S, FailsafeSettings,
                     MissionInfo, PlantKind, ReportSettings, SimSettings, ThrusterSettings,
                     WorldSettings)
from .table import _Table

#: The values of ``[failsafe] safe_mode``.
SAFE_MODE_NAMES = ("HOLD", "SURFACE")


def _read_mission(root: _Table) -> MissionInfo:
    t = root.table("mission", required=True)
    name = t.string("name")
    if not name.strip():
        raise t.error("name", "empty", value=name, expected="a non-empty string")
    info = MissionInfo(
        name=name,
        duration_s=t.number("duration_s", lo=0.0, hi=MAX_DURATION_S, lo_open=True, unit="s"),
        seed=t.integer("seed", 0, lo=0),
        description=t.string("description", ""),
    )
    t.finish()
    return info


def _whole_multiple(a: float, b: float) -> bool:
    n = round(a / b)
    return n >= 1 and abs(a - n * b) <= 1e-9 * max(a, b)


def _read_sim(root: _Table) -> SimSettings:
    t = root.table("sim")
    dt = t.number("physics_dt_s", 0.01, lo=0.0, hi=1.0, lo_open=True, unit="s")
    ctl = t.number("control_rate_hz", 50.0, lo=0.0, hi=1000.0, lo_open=True, unit="Hz")
    log = t.number("log_rate_hz", 10.0, lo=0.0, hi=1000.0, lo_open=True, unit="Hz")
    plant = PlantKind(t.string("plant", "dynamic", choices=[p.value for p in PlantKind]))
    quantum = t.number("pace_quantum_s", PACE_QUANTUM_S, lo=0.0, hi=MAX_PACE_QUANTUM_S,
                       unit="s of wall time")
    if not _whole_multiple(1.0 / ctl, dt):
        raise t.error("control_rate_hz", f"the control period {1.0 / ctl:g} s is not a whole "
                      f"number of physics steps of {dt:g} s", value=ctl,
                      expected="1/control_rate_hz = n * physics_dt_s, n >= 1")
    if not _whole_multiple(1.0 / log, dt):
        raise t.error("log_rate_hz", f"the log period {1.0 / log:g} s is not a whole "
                      f"number of physics steps of {dt:g} s", value=log,
                      expected="1/log_rate_hz = n * physics_dt_s, n >= 1")
    t.finish()
    return SimSettings(physics_dt_s=dt, control_rate_hz=ctl, log_rate_hz=log, plant=plant,
                       pace_quantum_s=quantum)



def _read_world(root: _Table) -> WorldSettings:
    t = root.table("world")
    current = t.numbers("current_m_s", (0.0, 0.0), length=2, unit="m/s, [north, east]")
    th = t.table("thrusters")
    thrusters = ThrusterSettings(
        enabled=th.boolean("enabled", False),
        time_constant_s=th.number("time_constant_s", 0.0, lo=0.0, unit="s"),
        tunnel=th.boolean("tunnel", True),
        tunnel_u_half_m_s=th.number("tunnel_u_half_m_s", 0.5, lo=0.0, lo_open=True, unit="m/s"),
        onboard_time_constant_s=th.number("onboard_time_constant_s", None, lo=0.0, unit="s"),
    )
    th.finish()
    t.finish()
    return WorldSettings(current_m_s=current, thrusters=thrusters)


def _read_report(root: _Table) -> ReportSettings:
    t = root.table("report")
    rep = ReportSettings(
        converge_position_m=t.number("converge_position_m", 0.25, lo=0.0, lo_open=True, unit="m"),
        converge_heading_rad=t.number("converge_heading_rad", 0.1, lo=0.0, lo_open=True,
                                      unit="rad"),
    )
    t.finish()
    return rep


def _read_failsafe(root: _Table) -> FailsafeSettings:
    t = root.table("failsafe")
    expected = "one of " + ", ".join(f'"{n}"' for n in SAFE_MODE_NAMES)
    name = t.string("safe_mode", "HOLD", expected=expected)
    norm = name.strip().upper()
    if norm not in SAFE_MODE_NAMES:
        close = difflib.get_close_matches(norm, SAFE_MODE_NAMES, n=1)
        raise t.error("safe_mode", "unknown safe mode", value=name, expected=expected,
                      hint=f'did you mean "{close[0]}"?' if close else "")
    fs = FailsafeSettings(
        safe_mode=Mode[norm], envelope=t.boolean("envelope", True),
        envelope_margin=t.number("envelope_margin", None, lo=1.0, unit="times the limits"),
    )
    t.finish()
    return fs
