"""Telemetry: the SITL vehicle's state as the :class:`comms.mavlink_codec.VehicleSnapshot`
its MAVLink endpoint encodes.

:func:`snapshot` reads the SITL (:class:`vehicle_sim.sitl.Sitl`, through the attributes
listed by :class:`TelemetrySource`) and the onboard vehicle's last period: pose and
velocities, the law's path errors (NAV_CONTROLLER_OUTPUT), thruster PWM, mission progress,
the law's commanded generalized force, a fleet member's neighbour error (its coordination
value minus its neighbours' mean, :func:`neighbour_error`), mode, system state and the
SYS_STATUS sensor bits (a latched failsafe clears the health
bit of what failed), link counters and the paced loop's counts.
"""
from __future__ import annotations

import math
from typing import Any, Protocol

from autopilot.failsafe import Failsafe, FailsafeMonitor
from autopilot.loop import PATH_MODES, Mode
from autopilot.types import VehicleState
from autopilot.vehicle import Vehicle
from comms.mavlink_codec import NavOutput, VehicleSnapshot, mavlink, thrust_to_pwm

from .mission_plan import PathPlan, PlanKind
from .pacing import Pacer
from .rig import Rig

__all__ = ["MODE_FLAGS", "TelemetrySource", "snapshot", "neighbour_error"]

_F = mavlink
#: HEARTBEAT ``base_mode`` flags of each mode.
MODE_FLAGS: dict[Mode, int] = {
    Mode.IDLE: 0,
    Mode.HOLD: _F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED,
    Mode.TRAJECTORY_TRACKING: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED
                               | _F.MAV_MODE_FLAG_GUIDED_ENABLED | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.PATH_FOLLOWING: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
                          | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.PATH_TRACKING: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
                         | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.COORDINATED: (_F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED
                       | _F.MAV_MODE_FLAG_AUTO_ENABLED),
    Mode.ABORT: 0,
    Mode.SURFACE: 0,
}

#: No GPS: the vehicle sends no GPS_RAW_INT (its position is the simulator's, in
#: LOCAL_POSITION_NED and GLOBAL_POSITION_INT), so it claims none.
_SENSORS = (_F.MAV_SYS_STATUS_SENSOR_3D_GYRO | _F.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | _F.MAV_SYS_STATUS_SENSOR_3D_MAG | _F.MAV_SYS_STATUS_AHRS)
#: Present and enabled always; healthy when arming in the selected mode would be
#: accepted (:meth:`vehicle_sim.sitl.Sitl.arming_check`), as ArduPilot reports it.
_PREARM = _F.MAV_SYS_STATUS_PREARM_CHECK
_CONTROLS = (_F.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
             | _F.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
             | _F.MAV_SYS_STATUS_SENSOR_YAW_POSITION
             | _F.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
_MOTORS = _F.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
_FENCE = _F.MAV_SYS_STATUS_GEOFENCE


class TelemetrySource(Protocol):
    """What :func:`snapshot` reads of the SITL."""

    t: float
    dt: float
    unix0_us: int
    armed: bool
    mode: Mode
    plan: PathPlan
    cur_wp: int
    mission_started: bool
    mission_complete: bool
    rig: Rig
    vehicle: Vehicle
    params: Any         # comms.mavlink_params.ParamTable
    endpoint: Any       # comms.mavlink.VehicleEndpoint (its ``counters``)
    failsafe: FailsafeMonitor
    pacer: Pacer

    def arming_check(self, force: bool = False) -> str | None: ...


def neighbour_error(vehicle: Vehicle, dt: float) -> float | None:
    """A COORDINATED vehicle's coordination value (what its records carry: its target's
    path parameter, or its FRP copy for the FRP laws) minus the mean of the values its
    neighbour table holds, each carried forward to now at the law's reference rate
    (what the law itself predicts, ``PredictMode.REFERENCE``). NaN when no neighbour has
    been heard; None outside COORDINATED (not sent).

    This is what the vehicle can see of the coordination: 0 when it agrees with its
    neighbours; the fleet's ``coord_error`` column (``tau_i - mean tau`` of the whole
    fleet) needs every vehicle's parameter and is computed on the ground."""
    st = vehicle.coord
    if st is None or vehicle.mode is not Mode.COORDINATED:
        return None
    t_now = st.k * dt
    vals = []
    for j in st.table.ids():
        e = st.table.entry(j)
        if e is None or not math.isfinite(e.value):
            continue
        try:
            rate = float(st.law.reference_rate(e.value))
        except Exception:  # noqa: BLE001 - a law without a reference rate: no prediction
            rate = 0.0
        vals.append(e.value + rate * max(0.0, t_now - e.t_s))
    if not vals:
        return math.nan
    return float(st.law.value(st.tau, st.cmem)) - sum(vals) / len(vals)


def snapshot(s: TelemetrySource, m: VehicleState, need_nav: bool = True) -> VehicleSnapshot:
    """The vehicle now, measured at ``m`` (``need_nav = False`` skips the path geometry of
    NAV_CONTROLLER_OUTPUT)."""
    vehicle = s.vehicle
    armed = s.armed
    try:
        vn, ve = s.rig.world.ground_velocity_ned()
    except Exception:
        vn = ve = 0.0
    ls_mode = vehicle.mode
    c = vehicle.last if (armed and ls_mode in PATH_MODES) else None
    nav = None
    path_param = side_slip = coord = math.nan
    side_slip = m.beta
    path = vehicle.active_path
    if c is not None and path is not None:
        path_param = c.path_param
        coord = c.path_param_ref - c.path_param
    plan = s.plan
    if need_nav and c is not None and path is not None:
        try:
            pt = path.point(c.path_param)
            xf, yf, psf = float(pt.x), float(pt.y), float(pt.psi)
        except Exception:
            xf, yf, psf = m.x, m.y, m.psi
        if s.cur_wp < len(plan.knots):
            wp_dist = max(0.0, plan.knots[s.cur_wp] - c.path_param)
        elif math.isfinite(plan.tau_end):
            wp_dist = max(0.0, (plan.tau_end - c.path_param) / plan.tau_per_speed)
        else:
            wp_dist = 0.0
        nav = NavOutput(c.ye, psf, math.atan2(yf - m.y, xf - m.x), wp_dist,
                        c.u_cmd - m.u)
    pwm: tuple[int, ...] = ()
    table = vehicle.table
    if table is not None:
        a = vehicle.allocation
        cmds = a.command_n if (a is not None and armed) else (0.0,) * table.n
        pwm = tuple(thrust_to_pwm(cv, -th.max_reverse_n, th.max_forward_n)
                    for cv, th in zip(cmds, table.thrusters))
    if plan.kind is PlanKind.WAYPOINTS:
        seq = plan.wp_seqs[min(s.cur_wp, len(plan.wp_seqs) - 1)]
    else:
        seq = plan.item_seq
    in_mission = armed and ls_mode in PATH_MODES
    if plan.path is None:
        mstate = _F.MISSION_STATE_NO_MISSION
    elif s.mission_complete:
        mstate = _F.MISSION_STATE_COMPLETE
    elif in_mission:
        mstate = _F.MISSION_STATE_ACTIVE
    elif s.mission_started:
        mstate = _F.MISSION_STATE_PAUSED
    else:
        mstate = _F.MISSION_STATE_NOT_STARTED
    mode = s.mode
    flags = s.failsafe.flags
    if mode is Mode.ABORT:
        state = _F.MAV_STATE_EMERGENCY
    elif flags:
        state = _F.MAV_STATE_CRITICAL
    elif armed:
        state = _F.MAV_STATE_ACTIVE
    else:
        state = _F.MAV_STATE_STANDBY
    present = _SENSORS | _CONTROLS | _FENCE | _PREARM | (_MOTORS if table is not None else 0)
    enabled = _SENSORS | _PREARM | (_CONTROLS | (_MOTORS if table is not None else 0)
                                    if armed else 0)
    if s.params.get("FENCE_ENABLE"):
        enabled |= _FENCE
    health = present
    if not armed and s.arming_check() is not None:
        health &= ~_PREARM
    if flags:           # (no failsafe latched: nothing to look up)
        if Failsafe.THRUST_SATURATION in flags:
            health &= ~_MOTORS
        if Failsafe.GEOFENCE in flags:
            health &= ~_FENCE
        if Failsafe.FAULT in flags:
            health &= ~_CONTROLS
    cnt = s.endpoint.counters
    pacer = s.pacer
    t = s.t
    return VehicleSnapshot(
        time_s=t, unix_time_us=s.unix0_us + int(t * 1e6),
        custom_mode=mode.value, mode_flags=MODE_FLAGS[mode], armed=armed,
        system_state=state, x_m=m.x, y_m=m.y, psi_rad=m.psi, u_m_s=m.u, v_m_s=m.v,
        r_rad_s=m.r, vn_m_s=vn, ve_m_s=ve, nav=nav, path_param=path_param,
        side_slip_rad=side_slip, coord_error=coord, servo_pwm=pwm, mission_seq=seq,
        mission_total=plan.total_items, mission_state=mstate,
        mission_mode=1 if in_mission else 2,
        sensors_present=present, sensors_enabled=enabled, sensors_health=health,
        load_permille=pacer.load_permille, errors_comm=cnt.errors_comm,
        errors_count=cnt.errors_count(), failsafe_flags=int(flags),
        paced_steps=pacer.paced_steps, late_steps=pacer.late_steps,
        tau_n=tuple(map(float, vehicle.output.tau)),
        neighbour_error=neighbour_error(vehicle, s.dt))
