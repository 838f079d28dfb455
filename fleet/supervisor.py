"""``fleet run``: one SITL process per vehicle, driven over MAVLink from start to report.

:func:`run_fleet` (and the :class:`Supervisor` behind it) does, in order:

1. **Launch.** For a coordinated mission (``[formation]``), open the supervisor's zenoh
   session listening on a loopback endpoint (multicast scouting off,
   :class:`comms.zenoh_transport.CoordTransport`); every vehicle connects to it (and,
   through unicast gossip, to the others). Start one vehicle process per
   ``[[vehicle]]`` (:class:`fleet.launcher.FleetLauncher`): ``python -m vehicle_sim`` for
   independent vehicles, ``python -m vehicle_sim --zenoh-connect ...`` (the same SITL plus the
   coordination law on board and its zenoh peer) for a coordinated fleet. Each is told
   to push its MAVLink to the supervisor's ground-station socket (``--gcs udpout:``).
2. **Wait for every heartbeat** (:meth:`comms.gcs.GroundStation.wait_heartbeats`; a
   vehicle not heard is named, with its process's last words when it died).
3. **Upload.** Per vehicle, concurrently: the telemetry streams the report needs, at the
   mission's log rate (LOCAL_POSITION_NED, ATTITUDE, NAV_CONTROLLER_OUTPUT,
   NAMED_VALUE_FLOAT, SERVO_OUTPUT_RAW; the others it does not need are turned off);
   the parameters: the mission's gains of the vehicle's law (``PF_*``, ``PT_*``, ``TT_*``,
   and ``CO_*`` for the COORDINATED mode) and its cruise speed, each set with PARAM_SET
   and confirmed from the echoed value (a vehicle started from another file would be
   brought to the mission's values, and a refusal stops the run naming the parameter).
   The path itself is the mission's: every vehicle process loads the mission file and
   holds its path from the start (a polynomial pipeline has no MAVLink mission-item
   form; for a coordinated fleet the process builds its formation path, which changes in
   time). ``fleet upload`` sends a waypoint or loiter path over the mission protocol.
4. **Arm and start.** Mode IDLE, arm (thrusters live, law not running yet), then
   MISSION_START to every vehicle at once, which enters the mission's mode (PF, PT, TT or
   COORDINATED). Mission time 0 of each vehicle is its simulation time at the start,
   read back with REQUEST_MESSAGE(SYSTEM_TIME) sent right behind MISSION_START (the
   vehicle answers both in the same service window, before its next control period).
5. **Supervise** until every vehicle's mission time reaches the duration: a live table
   and a progress bar on a terminal (:class:`LiveView`); link supervision (a vehicle is
   LOST within two heartbeat periods, :mod:`comms.gcs`); a process that exits or a vehicle
   lost for ``restart_after_periods`` heartbeat periods is reported, and with
   ``restart=True`` killed (by pid) and started again from its last reported state
   (position, heading, speeds, path parameter) at its current mission time, then armed
   and started: it rejoins the formation through the coordination law.
6. **Stop** (also on Ctrl-C, SIGTERM, an error, or a vehicle crash without restart):
   disarm every vehicle still heard, stop every process (SIGTERM, SIGKILL after the
   grace period, by pid), close the ground-station socket and the zenoh session.
7. **Report**: the telemetry, resampled from the MAVLink samples onto the mission's log
   grid ``t = k / log_rate_hz`` of mission time, goes through
   :func:`fleet.report.compute_summary` and :func:`fleet.report.write_outputs` exactly as
   ``fleet sim``'s does, plus ``vehicle_<id>.tlog`` per vehicle (every frame each way,
   readable by ``mavlogdump.py``).

Telemetry columns from MAVLink (docs/mavlink.md): ``x, y`` (LOCAL_POSITION_NED), ``psi,
r`` (ATTITUDE), ``u, v`` (the ground velocity rotated into the body frame: equal to the
water-relative speeds ``fleet sim`` logs when there is no current), ``beta``,
``path_param`` and ``path_param_ref = path_param + COORD_ERR`` (NAMED_VALUE_FLOAT), ``ye``
(NAV_CONTROLLER_OUTPUT's cross-track error, the law's own), ``xe``/``psie`` from the
geometry of the vehicle's path at its target (``xe`` along the path tangent, ``psie`` the
course error ``psi + beta - psi_F``, the AUV laws' definition; the heading error for
unicycles), ``mode``, ``u_cmd`` (``u`` + NAV_CONTROLLER_OUTPUT's ``aspd_error``);
``tau_*`` the law's commanded force (NAMED_VALUE_FLOAT ``TAU_*``); with thrusters also
``tau_*_alloc`` and ``saturated``, the resultant of the thrusters' commands decoded from
SERVO_OUTPUT_RAW (PWM resolution 1/400 of each thruster's range; PWM 0 is no output, never
a force: :func:`servo_forces`). For a coordinated
fleet also ``formation_error`` (distance to the slot ``p_i(tau_mean, t)``, the in-process
runner's definition) and ``coord_error`` (``tau_i - tau_mean``).
"""
from __future__ import annotations

import contextlib
import dataclasses
import enum
import math
import re
import secrets
import shutil
import signal
import sys
import threading
import time
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
import tomli_w
from pymavlink.dialects.v20 import common as mavlink

from autopilot.allocation import default_table, unicycle_table
from autopilot.guard import GuardTrip
from autopilot.loop import Mode
from autopilot.models import UnicycleParams
from autopilot.neighbours import Plausibility, RecordScreen
from comms.coordination import CoordRecord
from comms.gcs import GcsError, GroundStation, LinkState, Timing, UnreachableError
from comms.mavlink_codec import pwm_to_thrust
from comms.zenoh_transport import ZenohAuth
from vehicle_sim.mission import PlantKind
from vehicle_sim.fleet_link import FLEET_MAX_LAG_S, fleet_key
from vehicle_sim.gain_params import gain_param_name
from vehicle_sim.mission_plan import MAX_SPEED_M_S

from .agent import RemoteFleet, read_agent_credentials
from .fleet_status import format_status, status_rows
from .ground_errors import GroundErrors
from .launcher import (FleetLauncher, LaunchError, member_args, members_only,
                       open_rendezvous, replace_arg)
from .live_view import LiveView
from .owner import owned_tempdir, reclaim_tempdirs
from .report import TELEMETRY_COLUMNS, guard_event
from .speedup import check_speedup, heartbeat_floor_s
from .telemetry_store import TelemetryLog
from .web_map import LiveSource, WebMap, WebMapError

__all__ = [
    "RunOptions",
    "RunError",
    "RunResult",
    "Supervisor",
    "run_fleet",
    "TelemetryLog",
    "STREAM_IDS",
    "RUN_DIR_PREFIX",
    "servo_forces",
]

#: The prefix of ``fleet run``'s temporary run directory (in the temporary directory).
RUN_DIR_PREFIX = "fleet-run-"

#: Streams the report needs (set to the mission's log rate) and the ones turned off.
STREAM_IDS = (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE,
              mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
              mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
_OFF_IDS = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_VFR_HUD)
_SERVO_ID = mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW


class RunError(RuntimeError):
    """``fleet run`` could not complete (the message names the vehicle and says why)."""

    def __init__(self, message: str, vehicle_id: int | None = None) -> None:
        self.vehicle_id = vehicle_id
        super().__init__(message)


@dataclass(frozen=True)
class RunOptions:
    """How ``fleet run`` runs.

    Attributes
    ----------
    speedup : float
        K for every vehicle (> 0).
    base_port : int or None
        Vehicle N listens on ``base_port + N``; None: free ports.
    restart : bool
        Restart a vehicle whose process exits or that stays lost.
    restart_after_periods, restart_after_min_s : float
        A vehicle LOST for longer than this many heartbeat periods and this many wall
        seconds (a stall of a loaded machine is not a hang) is restarted (``restart``).
    max_restarts : int
        Restarts per vehicle before it is given up (marked failed; the others go on).
    heartbeat_timeout_s : float or None
        Wall seconds to wait for the first heartbeats (None: 10 s + 2 s per vehicle).
    lost_periods : float
        Silence (heartbeat periods) after which a vehicle is LOST.
    live : bool or None
        Live table and progress bar (None: when ``stream`` is a terminal).
    quiet : bool
        Print no event lines either (``fleet run --quiet``).
    tlogs : bool
        Write ``vehicle_<id>.tlog``.
    grace_s : float
        SIGTERM to SIGKILL delay when stopping the processes.
    wall_timeout_s : float or None
        Give up after this many wall seconds of supervision (None: 3 x duration / K + 30).
    faults : tuple of (float, int, str)
        Injected faults for tests and demonstrations: ``(mission time s, vehicle id,
        "kill" | "freeze" | "thaw")`` (thaw: SIGCONT to a frozen vehicle).
    web_port : int or None
        Serve the live map (:mod:`fleet.web_map`) on 127.0.0.1 at this port (0: a free
        one) while the fleet runs; None: no map.
    zenoh_open : bool
        The coordination mesh without credentials (any local process can join it, hear
        and publish records); by default only the fleet's members get in
        (:func:`fleet.launcher.members_only`).
    hosts : fleet.agent.HostPlan or None
        A multi-host fleet: the vehicles run on the agents of the hosts file
        (:mod:`fleet.agent`, docs/multihost.md); None: every vehicle on this host.
    """

    speedup: float = 1.0
    base_port: int | None = 14560
    restart: bool = False
    restart_after_periods: float = 5.0
    restart_after_min_s: float = 2.0
    max_restarts: int = 3
    heartbeat_timeout_s: float | None = None
    lost_periods: float = 1.8
    live: bool | None = None
    quiet: bool = False
    tlogs: bool = True
    grace_s: float = 3.0
    wall_timeout_s: float | None = None
    faults: tuple = ()
    web_port: int | None = None
    zenoh_open: bool = False
    hosts: object = None

    def __post_init__(self) -> None:
        check_speedup(self.speedup)
        for t, vid, what in self.faults:
            if what not in ("kill", "freeze", "thaw"):
                raise ValueError(f"fault {what!r}: expected 'kill', 'freeze' or 'thaw'")


@dataclass
class RunResult:
    """What :func:`run_fleet` returns: telemetry columns, the runner's extra summary
    figures, the events log and where the .tlog files were written (a temporary
    directory until :func:`fleet.gcs_cli` moves them into ``--out``)."""

    telemetry: dict[str, np.ndarray]
    summary_extra: dict
    events: list[dict] = field(default_factory=list)
    tlog_dir: Path | None = None


# --------------------------------------------------------------------------------------
# The supervisor
# --------------------------------------------------------------------------------------
class _Interrupted(Exception):
    pass


class Supervisor:
    """Runs one mission across SITL processes (see the module docstring).

    Parameters
    ----------
    mission : vehicle_sim.mission.Mission
        Validated (its ``file`` must be readable: every process loads it).
    options : RunOptions
    stream : text stream
        Where the live view and events go (stderr).
    """

    def __init__(self, mission, options: RunOptions, *, stream: TextIO | None = None) -> None:
        self.mission = mission
        self.opt = options
        self.stream = stream if stream is not None else sys.stderr
        self.coordination = getattr(mission, "coordination", None)
        self.ids = [v.id for v in mission.vehicles]
        self.specs = {v.id: v for v in mission.vehicles}
        self.log = TelemetryLog(options.speedup)
        self.events: list[dict] = []
        self.records: dict[int, list[int]] = {}
        self.records_implausible: dict[int, dict[str, int]] = {}
        period = (self.coordination.channel.message_period_s if self.coordination is not None
                  else None)
        self._screen = RecordScreen(Plausibility(
            max_ahead_s=options.speedup * FLEET_MAX_LAG_S + 2.0, record_period_s=period))
        self.w0_wall: float | None = None
        self.params_set: dict[int, int] = {}
        self.pids: dict[int, list[int]] = {}
        self._frp_seq = 0
        self.restarts: dict[int, int] = {vid: 0 for vid in self.ids}
        self.lost_wall: dict[int, float] = {}
        self.dead: set[int] = set()
        self._stop = threading.Event()
        self._done = False
        self._interrupt: str | None = None
        self._supervising = False
        reclaim_tempdirs(RUN_DIR_PREFIX)    # the run directories of killed supervisors
        self._tmp = owned_tempdir(RUN_DIR_PREFIX)
        self.tlog_dir = self._tmp / "tlogs"
        self.gcs: GroundStation | None = None
        self.launcher: FleetLauncher | None = None
        self.zenoh = None
        self.zenoh_endpoint: str | None = None
        self.credentials = None
        live = options.live
        if live is None:
            isatty = getattr(self.stream, "isatty", None)
            live = bool(isatty and isatty())
        self.view = LiveView(self.stream, live, mission.duration_s, mission.name,
                             quiet=options.quiet)
        self.t_wall_start: float | None = None
        self.web_url: str | None = None

    # ------------------------------------------------------------------ events
    def _event(self, kind: str, vid: int | None, text: str, **extra) -> None:
        t = self.log.mission_time(vid) if vid is not None else None
        if t is None and vid is None:
            ts = [self.log.mission_time(v) for v in self.ids]
            ts = [x for x in ts if x is not None]
            t = min(ts) if ts else None
        ev = {"kind": kind, "vehicle": vid, "t_mission_s": t,
              "t_wall_s": time.monotonic() - (self.t_wall_start or time.monotonic()),
              "text": text, **extra}
        self.events.append(ev)
        where = f"t = {t:7.2f} s" if t is not None else "t =     -  "
        self.view.event(f"fleet run: {where}: {text}")

    def _on_link(self, sysid: int, old: LinkState, new: LinkState) -> None:
        if self._done:
            return
        now = time.monotonic()
        if new is LinkState.LOST:
            self.lost_wall[sysid] = now
            link = self.gcs.vehicle(sysid)
            silence = now - link.last_heartbeat_wall if link.last_heartbeat_wall else None
            self._event("lost", sysid, f"vehicle {sysid} LOST: no heartbeat for "
                                       f"{silence:.3f} s = {silence / link.heartbeat_period_s():.2f} "
                                       f"heartbeat periods of {link.heartbeat_period_s():.3f} s",
                        period_s=link.heartbeat_period_s(), silence_s=silence)
        elif new is LinkState.OK and old is LinkState.LOST:
            self.lost_wall.pop(sysid, None)
            self._event("regained", sysid, f"vehicle {sysid} heard again")

    def _on_record(self, item) -> None:
        """The supervisor hears every vehicle's coordination records (counted); records a
        vehicle cannot have sent (seq far ahead of its last, or a time far ahead of the
        fleet's clock: :class:`autopilot.neighbours.RecordScreen`) are counted apart, as
        ``records_implausible``, not as the vehicle's."""
        r = item.record
        t_now = self.fleet_time() if self.w0_wall is not None else None
        why = self._screen.check(r.sender, r.seq, r.t_ms * 1e-3, r.value, t_now)
        if why is not None:
            k = self.records_implausible.setdefault(r.sender, {})
            k[why.value] = k.get(why.value, 0) + 1
            return
        c = self.records.setdefault(item.record.sender, [0, 0])
        c[0] += 1
        c[1] += len(item.payload)

    # ------------------------------------------------------------------ processes
    def _vehicle_args(self, vid: int) -> list[str]:
        args = ["--gcs", f"udpout:127.0.0.1:{self.gcs.address[1]}"]
        if self.coordination is not None:
            args += member_args(self.zenoh_endpoint, self.credentials, vid)
        return args

    def _launch(self, stack: contextlib.ExitStack) -> None:
        if self.opt.hosts is not None:
            return self._launch_remote(stack)
        mission = self.mission
        if self.coordination is not None:
            if not self.opt.zenoh_open:
                self.credentials = members_only(self._tmp / "zenoh", mission.name, self.ids)
            zt, self.zenoh_endpoint = open_rendezvous(mission.name, self.ids,
                                                      on_record=self._on_record,
                                                      credentials=self.credentials)
            self.zenoh = stack.enter_context(zt)
        period = 1.0 / self.opt.speedup          # vehicle heartbeat: 1 Hz of sim time
        self.gcs = stack.enter_context(GroundStation(
            self.ids, heartbeat_hz=max(1.0, self.opt.speedup),
            heartbeat_period_s=None, lost_periods=self.opt.lost_periods,
            min_heartbeat_period_s=heartbeat_floor_s(
                self.opt.speedup, mission.sim.pace_quantum_s),
            tlog_dir=self.tlog_dir if self.opt.tlogs else None,
            timing=Timing(command_timeout_s=max(0.3, min(1.0, 5 * period)))))
        self.gcs.add_listener(self.log)
        self.gcs.on_link_change(self._on_link)
        self.launcher = FleetLauncher(mission.file, self.ids, speedup=self.opt.speedup,
                                      base_port=self.opt.base_port,
                                      extra_args=self._vehicle_args,
                                      log_dir=self._tmp / "logs", grace_s=self.opt.grace_s)
        stack.callback(self._shutdown)
        self.launcher.__enter__()
        for vid, (host, port) in self.launcher.endpoints().items():
            self.gcs.add_vehicle(vid, (host, port))
            self.pids.setdefault(vid, []).append(self.launcher.vehicles[vid].pid)

    def _launch_remote(self, stack: contextlib.ExitStack) -> None:
        """A multi-host fleet: the router on the plan's address (members only, agents
        included), the ground station on that address too, the vehicles through the
        agents (:class:`fleet.agent.RemoteFleet`), MAVLink 2 signing unless the plan
        turns it off."""
        plan, mission = self.opt.hosts, self.mission
        if self.opt.zenoh_open:
            raise LaunchError(None, "a multi-host fleet is members only (no --zenoh-open)")
        try:
            agents = read_agent_credentials(plan.credentials, plan.agents)
        except ValueError as exc:
            raise LaunchError(None, f"{exc} (make them with fleet agent --make-credentials)")
        self.credentials = members_only(self._tmp / "zenoh", mission.name, self.ids, agents)
        zt, self.zenoh_endpoint = open_rendezvous(
            mission.name, self.ids, on_record=self._on_record, host=plan.address,
            credentials=self.credentials, port=plan.router_port)
        self.zenoh = zt
        stack.callback(_close_router, zt)
        key = secrets.token_bytes(32) if plan.signing else None
        self.gcs = stack.enter_context(GroundStation(
            {}, bind=(plan.address, 0), heartbeat_hz=max(1.0, self.opt.speedup),
            heartbeat_period_s=None, lost_periods=self.opt.lost_periods,
            min_heartbeat_period_s=heartbeat_floor_s(
                self.opt.speedup, mission.sim.pace_quantum_s),
            tlog_dir=self.tlog_dir if self.opt.tlogs else None, signing_key=key,
            timing=Timing(command_timeout_s=max(0.3, min(1.0, 5.0 / self.opt.speedup)))))
        self.gcs.add_listener(self.log)
        self.gcs.on_link_change(self._on_link)
        creds = {vid: ZenohAuth.read(f) for vid, f in self.credentials.vehicle_files.items()}
        self.launcher = RemoteFleet(
            self.zenoh.session, fleet_key(mission.name), plan, mission.file,
            speedup=self.opt.speedup, gcs=f"udpout:{plan.address}:{self.gcs.address[1]}",
            coordinated=self.coordination is not None, vehicle_credentials=creds,
            signing_key=key, grace_s=self.opt.grace_s)
        stack.callback(self._shutdown)
        self.launcher.__enter__()
        for vid, (host, port) in self.launcher.endpoints().items():
            self.gcs.add_vehicle(vid, (host, port))
            self.pids.setdefault(vid, []).append(self.launcher.vehicles[vid].pid)
        self._event("agents", None, "vehicles placed: " + "; ".join(
            f"{name}: {ids}" for name, ids in plan.agents.items()), agents=dict(plan.agents))

    def _check_exits(self, during: str) -> None:
        for kind, vid, text in getattr(self.launcher, "drain_events", list)():
            self._event(kind, vid, text)
        for vid, rc in self.launcher.exited():
            tail = self.launcher.vehicles[vid].stderr_tail()
            if during != "run" or not self.opt.restart:
                self.dead.add(vid)
            self._event("exited", vid, f"vehicle {vid} process exited with status {rc}"
                        + (f": {tail.splitlines()[-1]}" if tail else ""), returncode=rc)
            if during != "run":
                raise RunError(f"vehicle {vid}: process exited with status {rc} during "
                               f"{during}" + (f":\n{tail}" if tail else ""), vid)
            if self.opt.restart:
                self._restart(vid, f"process exited with status {rc}")

    def _wait_heartbeats(self, ids: list[int], timeout: float) -> None:
        try:
            self.gcs.wait_heartbeats(ids, timeout=timeout,
                                     wake=lambda: self._check_exits("start-up"))
        except UnreachableError as exc:
            missing = getattr(exc, "missing", ids)
            tails = []
            for vid in missing:
                t = self.launcher.vehicles[vid].stderr_tail(4)
                if t:
                    tails.append(f"vehicle {vid} log:\n{t}")
            raise RunError(str(exc) + ("\n" + "\n".join(tails) if tails else ""),
                           missing[0] if len(missing) == 1 else None) from None

    # ------------------------------------------------------------------ configuration
    def _configure(self, vid: int) -> None:
        g = self.gcs
        for mid, hz in self._streams():
            g.set_message_interval(vid, mid, hz)
        n = self._upload_params(vid)
        self.params_set[vid] = n
        g.set_mode(vid, Mode.IDLE)
        g.arm(vid)

    def _mission_params(self, vid: int) -> dict[str, float]:
        """The mission's settings of vehicle ``vid`` as its MAVLink parameters: the law's
        gains (``<TT|PF|PT|CO>_<GAIN>``, docs/mavlink.md; an Enum by its index) and the
        cruise speed."""
        spec = self.specs[vid]
        out: dict[str, float] = {}
        try:
            gains = spec.build_controller().gains
        except Exception:  # noqa: BLE001 - a law without gains: nothing to set
            gains = None
        modes = [spec.mode] + ([Mode.COORDINATED] if self.coordination is not None else [])
        if gains is not None:
            for f in dataclasses.fields(gains):
                v = getattr(gains, f.name)
                if isinstance(v, enum.Enum):
                    v = float(list(type(v)).index(v))
                elif isinstance(v, bool) or not isinstance(v, (int, float)) \
                        or not math.isfinite(v):
                    continue
                for mode in modes:
                    out[gain_param_name(mode, f.name)] = float(v)
        speed = float(spec.reference.speed.value(0.0)[0])
        if 0.05 <= speed <= MAX_SPEED_M_S:
            out["CRUISE_SPEED"] = speed
        return out

    def _upload_params(self, vid: int) -> int:
        """Set the mission's parameters on the vehicle, each confirmed from its echo
        (PARAM_VALUE); returns how many were set. A parameter the vehicle does not have
        (another law in another mode) is skipped; a refusal is an error naming it."""
        g = self.gcs
        have = g.param_list(vid)
        n = 0
        for name, value in self._mission_params(vid).items():
            pv = have.get(name)
            if pv is None:
                continue
            g.param_set(vid, name, value, pv.ptype)
            n += 1
        return n

    def _has_thrusters(self) -> bool:
        return bool(self.mission.world.thrusters.enabled
                    and self.mission.sim.plant is PlantKind.DYNAMIC)

    def _streams(self) -> list[tuple[int, float | None]]:
        rate = self.mission.sim.log_rate_hz
        out = [(mid, rate) for mid in STREAM_IDS]
        out.append((_SERVO_ID, rate if self._has_thrusters() else None))
        out.extend((mid, None) for mid in _OFF_IDS)
        return out

    def _start(self, vids: list[int], t_mission: dict[int, float] | None = None) -> None:
        """Start the vehicles at once and record the sim time of each one's start.

        Three tight loops from this one thread, without waiting in between (the vehicles
        then start within microseconds of wall time of each other, plus the phase of
        their control periods): the telemetry intervals again (each stream's phase
        becomes the tick that handles it: at the start, the samples fall on the
        mission's log grid), MISSION_START, REQUEST_MESSAGE(SYSTEM_TIME). A vehicle
        handles its MISSION_START and the request that follows in the same service
        window, so that SYSTEM_TIME (the one right behind the request's ACK) carries the
        simulation time at which its law starts. Then the acknowledgements are
        collected; a missing one is resent through the command protocol (the start time
        is then read with a fresh request).
        """
        g = self.gcs
        streams = self._streams()

        def cmd(vid, command, *p):
            p = list(p) + [0.0] * (7 - len(p))
            return mavlink.MAVLink_command_long_message(vid, 1, command, 0, *p)

        wanted = ("COMMAND_ACK", "SYSTEM_TIME")
        with contextlib.ExitStack() as stack:
            waiters = {vid: stack.enter_context(
                g.expect(vid, lambda x: x.get_type() in wanted)) for vid in vids}
            for vid in vids:
                for mid, hz in streams:
                    us = -1.0 if hz is None else 1e6 / hz
                    g.send(vid, cmd(vid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mid), us))
            # a restart's mission time: the fleet's clock as the MISSION_START leaves
            t_cap = {vid: self.fleet_clock(exclude=vid) for vid in vids
                     if (t_mission or {}).get(vid, 0.0) is None}
            if self.w0_wall is None:
                self.w0_wall = time.monotonic()     # mission time 0 of the fleet clock
            for vid in vids:
                g.send(vid, cmd(vid, mavlink.MAV_CMD_MISSION_START, 0.0, 0.0))
            for vid in vids:
                g.send(vid, cmd(vid, mavlink.MAV_CMD_REQUEST_MESSAGE,
                                float(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME)))
            deadline = time.monotonic() + 1.0 + 0.02 * len(vids)
            got: dict[int, tuple] = {}
            for vid in vids:
                w = waiters[vid]
                acks: dict[int, int] = {}
                m = None
                requested = False       # the SYSTEM_TIME that answers follows its ACK
                while time.monotonic() < deadline:
                    x = w.get(deadline - time.monotonic())
                    if x is None:
                        break
                    if x.get_type() == "SYSTEM_TIME":
                        if requested and m is None:
                            m = x
                    else:
                        acks[x.command] = acks.get(x.command, 0) + (1 if x.result == 0 else -1000)
                        if x.command == mavlink.MAV_CMD_REQUEST_MESSAGE and x.result == 0:
                            requested = True
                    if m is not None and acks.get(mavlink.MAV_CMD_MISSION_START) is not None \
                            and acks.get(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0) >= len(streams):
                        break
                got[vid] = (acks, m)

        def finish(vid: int):
            acks, m = got[vid]
            ms = acks.get(mavlink.MAV_CMD_MISSION_START)
            if ms is None or ms < 0:
                m = None
                g.mission_start(vid)            # raises CommandError with the reason
            if acks.get(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0) < len(streams):
                for mid, hz in streams:
                    g.set_message_interval(vid, mid, hz)
            if m is None:
                m = g.request_message(vid, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME)
            tm0 = (t_mission or {}).get(vid, 0.0)
            if tm0 is None:         # a restart: the fleet's clock at its start (the FRP's)
                tm0 = t_cap[vid]
            self.log.mark_start(vid, m.time_boot_ms * 1e-3, tm0)
            return True

        for vid, res in g.for_each(vids, finish).items():
            if isinstance(res, Exception):
                raise RunError(f"start: {res}", vid)

    # ------------------------------------------------------------------ restart
    def _restart(self, vid: int, why: str) -> None:
        if self.restarts[vid] >= self.opt.max_restarts:
            if vid not in self.dead:
                self.dead.add(vid)
                self._event("restart-failed", vid, f"vehicle {vid}: not restarted again "
                            f"({self.restarts[vid]} restart(s) already; {why})")
            return
        t_now = self.log.mission_time(vid)
        ts = [self.log.mission_time(v) for v in self.ids if v != vid and v not in self.dead]
        ts = [t for t in ts if t is not None]
        t_mission = max(ts) if ts else (t_now or 0.0)
        state = self._last_state(vid)
        self._event("restart", vid, f"restarting vehicle {vid} ({why}) from x = "
                    f"{state['x']:.2f} m, y = {state['y']:.2f} m, tau = {state['tau']:.3f} at "
                    f"mission time {t_mission:.2f} s")
        mfile = self._restart_mission(vid, state, t_mission)
        v = self.launcher.vehicles[vid]
        v.argv = replace_arg(v.argv, "--mission", str(mfile))
        if self.coordination is not None:
            v.argv = replace_arg(v.argv, "--mission-time", repr(t_mission))
        try:
            self.launcher.restart(vid)      # a multi-host fleet's: through its agent
        except LaunchError as exc:
            self.dead.add(vid)
            self._event("restart-failed", vid, f"vehicle {vid} restart failed: {exc}")
            return
        self.pids.setdefault(vid, []).append(v.pid)
        self.restarts[vid] += 1
        self.lost_wall.pop(vid, None)
        try:
            n0 = self.gcs.vehicle(vid).heartbeats
            deadline = time.monotonic() + self._hb_timeout(1)
            ev = threading.Event()
            while self.gcs.vehicle(vid).heartbeats <= n0 + 1:
                if time.monotonic() > deadline:
                    raise RunError(f"vehicle {vid}: no heartbeat after the restart", vid)
                if not v.alive():
                    raise RunError(f"vehicle {vid}: restarted process exited with status "
                                   f"{v.returncode}:\n{v.stderr_tail()}", vid)
                ev.wait(0.02)
            self._configure(vid)
            self._start([vid], {vid: None})
            self._event("rejoined", vid, f"vehicle {vid} restarted and started "
                                         f"(restart {self.restarts[vid]})")
        except (GcsError, RunError) as exc:
            self.dead.add(vid)
            self._event("restart-failed", vid, f"vehicle {vid} restart failed: {exc}")

    def _last_state(self, vid: int) -> dict[str, float]:
        s = self.log.series(vid)
        x = y = 0.0
        u = v = 0.0
        psi = r = 0.0
        if s.pos:
            _, x, y, vn, ve = s.pos[-1]
        else:
            vn = ve = 0.0
        if s.att:
            _, psi, r = s.att[-1]
        u = math.cos(psi) * vn + math.sin(psi) * ve
        v = -math.sin(psi) * vn + math.cos(psi) * ve
        tau = s.named.get("PATH_TAU", [(0, math.nan)])[-1][1]
        return {"x": float(x), "y": float(y), "psi": float(psi), "u": float(u),
                "v": float(v), "r": float(r), "tau": float(tau)}

    def _restart_mission(self, vid: int, st: dict[str, float], t_mission: float) -> Path:
        with open(self.mission.file, "rb") as fh:
            data = tomllib.load(fh)
        for veh in data.get("vehicle", []):
            if veh.get("id") == vid:
                start = dict(veh.get("start", {}))
                keys = ("x", "y", "psi", "u", "v", "r")
                if not hasattr(self.specs[vid].model, "d_v"):
                    keys = ("x", "y", "psi", "u", "r")     # a unicycle has no sway
                    start.pop("v", None)
                start.update({k: st[k] for k in keys})
                veh["start"] = start
                if math.isfinite(st["tau"]):
                    veh["tau0"] = st["tau"]
        path = self._tmp / f"restart_{vid}_{self.restarts[vid] + 1}.toml"
        path.write_text(tomli_w.dumps(data))
        return path

    # ------------------------------------------------------------------ running
    def _hb_timeout(self, n: int) -> float:
        if self.opt.heartbeat_timeout_s is not None:
            return self.opt.heartbeat_timeout_s
        return 10.0 + 2.0 * n      # start-up: each process imports for ~1 s of CPU

    def _shutdown(self) -> None:
        """Disarm what is still heard, then stop every process."""
        self._done = True
        g, fl = self.gcs, self.launcher
        if g is not None and fl is not None and not g.closed:
            alive = [vid for vid in self.ids if fl.vehicles.get(vid) is not None
                     and fl.vehicles[vid].alive() and not fl.vehicles[vid].frozen
                     and g.vehicle(vid).state is LinkState.OK]
            if alive:
                fast = Timing(command_timeout_s=0.2, command_retries=1)
                old = g.timing
                g.timing = fast
                try:
                    g.for_each(alive, lambda vid: g.command_long(
                        vid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,)))
                finally:
                    g.timing = old
        if fl is not None:
            fl.stop_all()

    def _signal(self, signum, frame) -> None:
        self._interrupt = signal.Signals(signum).name
        self._stop.set()

    def _sigint(self, signum, frame) -> None:
        # While supervising, Ctrl-C only asks the loop to stop: a KeyboardInterrupt raised
        # at an arbitrary point (inside a lock, a thread join) could leave the clean-up
        # waiting on a lock; run() raises KeyboardInterrupt once everything is stopped.
        # Before that (launch, configuration) it interrupts at once, as usual.
        if self._supervising:
            self._signal(signum, frame)
        else:
            raise KeyboardInterrupt

    def fleet_clock(self, exclude: int | None = None) -> float:
        """The fleet's mission time now, the clock the FRP records carry: K times the wall
        time since the fleet's MISSION_START burst left (every vehicle's own clock starts
        then, within the few milliseconds it takes to handle it). Before the start, the
        latest mission time a vehicle reported."""
        if self.w0_wall is not None:
            return self.opt.speedup * (time.monotonic() - self.w0_wall)
        ts = [self.log.mission_time(v, now=True) for v in self.ids if v != exclude
              and v not in self.dead and self.gcs.vehicle(v).state is LinkState.OK]
        ts = [t for t in ts if t is not None]
        return float(np.median(ts)) if ts else self.fleet_time()

    def _publish_frp(self) -> None:
        """The formation reference for rejoining vehicles: fleet clock and mean tau."""
        if self.zenoh is None:
            return
        t = self.fleet_clock()
        taus = [self.gcs.vehicle(v).named.get("PATH_TAU") for v in self.ids
                if v not in self.dead]
        taus = [x for x in taus if x is not None and math.isfinite(x)]
        tau = float(np.mean(taus)) if taus else 0.0
        try:
            self.zenoh.publish_frp(CoordRecord.at(self.zenoh.vehicle_id, self._frp_seq, t,
                                                  tau, 0.0))
            self._frp_seq = (self._frp_seq + 1) % 65536
        except Exception:  # noqa: BLE001 - the FRP is a help for rejoining, never fatal
            pass

    def fleet_time(self) -> float:
        """Mission time of the slowest vehicle still heard (a lost one does not hold the
        fleet back)."""
        ts = [self.log.mission_time(v) for v in self.ids if v not in self.dead
              and (self.gcs is None or self.gcs.vehicle(v).state is LinkState.OK)]
        ts = [t for t in ts if t is not None]
        return min(ts) if ts else 0.0

    def run(self) -> RunResult:
        """Launch, start, supervise, stop; returns the telemetry (see the module doc).

        Raises
        ------
        RunError
            Naming the vehicle that failed and why (nothing is left running).
        KeyboardInterrupt
            After a Ctrl-C (everything stopped first).
        """
        opt = self.opt
        old_term = None
        old_int = None
        if threading.current_thread() is threading.main_thread():
            old_term = signal.signal(signal.SIGTERM, self._signal)
            old_int = signal.signal(signal.SIGINT, self._sigint)
        self.t_wall_start = time.monotonic()
        try:
            with contextlib.ExitStack() as stack:
                try:
                    self._launch(stack)
                except LaunchError as exc:
                    raise RunError(str(exc), exc.vehicle_id) from None
                self._wait_heartbeats(self.ids, self._hb_timeout(len(self.ids)))
                if opt.web_port is not None:
                    self._serve_map(stack)
                eps = self.launcher.endpoints()
                self._event("ready", None, f"{len(self.ids)} vehicle(s) answering: "
                            + ", ".join(f"{vid}@{eps[vid][0]}:{eps[vid][1]} (pid "
                                        f"{self.launcher.vehicles[vid].pid})"
                                        for vid in sorted(eps)),
                            endpoints={vid: eps[vid][1] for vid in eps},
                            pids={vid: self.launcher.vehicles[vid].pid for vid in eps})
                res = self.gcs.for_each(self.ids, self._configure)
                for vid, r in sorted(res.items()):
                    if isinstance(r, Exception):
                        raise RunError(f"configuration: {r}", vid)
                self._start(self.ids)
                self._start_frp(stack)
                self._event("started", None, f"mission started on {len(self.ids)} "
                                             f"vehicle(s) at speed-up {opt.speedup:g}")
                self._supervising = True
                try:
                    self._supervise()
                finally:
                    self._supervising = False
                if self._interrupt != "SIGINT":
                    self.view.draw(self._table(), self.fleet_time(), force=True)
            if self._interrupt == "SIGINT":
                raise KeyboardInterrupt     # everything above has been stopped
            telemetry = self._telemetry()
        finally:
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
            if old_int is not None:
                signal.signal(signal.SIGINT, old_int)
            self.view.close()
        if self._interrupt == "SIGTERM":
            raise RunError("stopped by SIGTERM (every vehicle process was stopped)")
        extra = self._extra(telemetry)
        return RunResult(telemetry, extra, self.events, self.tlog_dir if opt.tlogs else None)

    def _serve_map(self, stack: contextlib.ExitStack) -> None:
        """The live map in the browser, for as long as the vehicles run."""
        try:
            web = WebMap(LiveSource(self.gcs, self.ids, self.mission, self.log,
                                    fleet_mean=self.coordination is not None),
                         port=self.opt.web_port)
        except WebMapError as exc:
            raise RunError(str(exc)) from None
        stack.callback(web.close)
        self.web_url = web.url
        self._event("web", None, f"live map at {web.url}", url=web.url)

    def _supervise(self) -> None:
        opt, mission = self.opt, self.mission
        dur = mission.duration_s
        wall_limit = opt.wall_timeout_s if opt.wall_timeout_s is not None else \
            3.0 * dur / opt.speedup + 30.0
        t0 = time.monotonic()
        faults = sorted(opt.faults)
        tick = threading.Event()
        self._supervise_loop(wall_limit, t0, faults, tick)

    def _start_frp(self, stack: contextlib.ExitStack) -> None:
        """Publish the fleet clock and mean path parameter (FRP records) twice per
        second of simulation time from a thread (also while a restart blocks the
        supervision loop), from the start burst on."""
        if self.zenoh is None:
            return
        stop = threading.Event()
        period = 0.5 / self.opt.speedup

        def loop():
            self._publish_frp()
            while not stop.wait(period):
                self._publish_frp()

        th = threading.Thread(target=loop, name="fleet-frp", daemon=True)
        th.start()

        def halt():
            stop.set()
            th.join(2.0)
        stack.callback(halt)

    def _supervise_loop(self, wall_limit: float, t0: float, faults: list, tick) -> None:
        opt, dur = self.opt, self.mission.duration_s
        while not self._stop.is_set():
            self._check_exits("run")
            t = self.fleet_time()
            while faults and t >= faults[0][0]:
                ft, vid, what = faults.pop(0)
                v = self.launcher.vehicles[vid]
                self._event("fault", vid, f"injected fault: {what} vehicle {vid} "
                                          f"(pid {v.pid})")
                if what == "kill":
                    v.signal(signal.SIGKILL)
                elif what == "thaw":
                    v.thaw()
                else:
                    v.freeze()
            if opt.restart:
                for vid, since in list(self.lost_wall.items()):
                    if vid in self.dead:
                        continue
                    period = self.gcs.vehicle(vid).heartbeat_period_s()
                    limit = max(opt.restart_after_periods * period, opt.restart_after_min_s)
                    if time.monotonic() - since > limit:
                        self._restart(vid, "lost")
            live = [v for v in self.ids if v not in self.dead]
            if not live:
                raise RunError("every vehicle has failed")
            if t >= dur - 1e-9 and all(
                    (self.log.mission_time(v) or 0.0) >= dur - 1e-9 for v in live
                    if self.gcs.vehicle(v).state is LinkState.OK):
                # A vehicle that lags the fleet clock (a loaded machine) reports its
                # last log ticks on that clock a little later: keep receiving for a few
                # log periods of wall time so the telemetry grid is complete at t = dur.
                grace_end = time.monotonic() + max(
                    0.25, 3.0 * self.mission.sim.log_dt_s / opt.speedup)
                while time.monotonic() < grace_end and not self._stop.is_set():
                    tick.wait(0.02)
                break
            if time.monotonic() - t0 > wall_limit:
                raise RunError(f"the mission did not reach t = {dur:g} s within "
                               f"{wall_limit:.0f} s of wall time (fleet at t = {t:.1f} s)")
            self.view.draw(self._table(), t)
            tick.wait(min(0.05, 0.5 / opt.speedup))

    # ------------------------------------------------------------------ table
    def _table(self) -> str:
        return format_status(status_rows(self.gcs, self.ids, self.log,
                                         fleet_mean=self.coordination is not None))

    # ------------------------------------------------------------------ outputs
    def _telemetry(self) -> dict[str, np.ndarray]:
        mission = self.mission
        dt = mission.sim.log_dt_s
        n = int(math.floor(mission.duration_s / dt + 1e-9))
        grid = np.arange(n + 1) * dt
        if grid[-1] < mission.duration_s - 1e-9:
            grid = np.append(grid, mission.duration_s)
        wall_ref = self.w0_wall if self.coordination is not None else None
        per = {vid: self.log.resample(vid, grid, wall_ref) for vid in self.ids}
        geo = GroundErrors(mission)
        cols: dict[str, list] = {}
        # the logged parameter is the target's after the control step; the law's errors
        # (and the in-process formation error) are at its parameter before the step: one
        # control period of its rate earlier
        pre = {}
        for vid in self.ids:
            tau = per[vid]["path_param"]
            with np.errstate(all="ignore"):
                rate = np.gradient(tau, grid) if grid.size > 1 else np.zeros(grid.size)
            pre[vid] = tau - np.nan_to_num(rate) * mission.sim.control_dt_s
        taus = np.array([pre[v] for v in self.ids])
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            tau_mean = np.nanmean(taus, axis=0) if taus.size else np.array([])
        for vid in self.ids:
            c = per[vid]
            ok = np.isfinite(c["x"]) & np.isfinite(c["psi"])
            k = np.flatnonzero(ok)
            spec = self.specs[vid]
            tau_pre = pre[vid][k]
            xe, ye_geo, psie, fe = geo.errors(vid, spec, grid[k], c["x"][k], c["y"][k],
                                              c["psi"][k], c["beta"][k], tau_pre,
                                              tau_mean[k] if tau_mean.size else None)
            alloc_u, alloc_v, alloc_r, sat = self._forces(vid, c.get("_servo"), c["u"][k],
                                                          grid[k])
            modes = []
            for mv in c["mode"][k]:
                try:
                    modes.append(Mode(int(mv)).name if np.isfinite(mv) else "IDLE")
                except ValueError:
                    modes.append(str(mv))
            ye = np.where(np.isfinite(c["ye"][k]), c["ye"][k], ye_geo)
            in_path = np.array([m not in ("IDLE", "HOLD", "ABORT") for m in modes], bool)
            u_cmd = np.where(in_path, c["u"][k] + c["aspd_err"][k], np.nan)
            block = {
                "t": grid[k], "id": np.full(k.size, vid), "x": c["x"][k], "y": c["y"][k],
                "psi": c["psi"][k], "u": c["u"][k], "v": c["v"][k], "r": c["r"][k],
                "beta": c["beta"][k], "xe": xe, "ye": ye, "psie": psie,
                "path_param": c["path_param"][k],
                "path_param_ref": c["path_param"][k] + np.nan_to_num(c["coord_err"][k]),
                "tau_u": c["tau_u"][k], "tau_v": c["tau_v"][k], "tau_r": c["tau_r"][k],
                "mode": np.array(modes, dtype=object),
                "u_cmd": u_cmd,
                "ye_geometric": ye_geo,
            }
            if sat is not None:
                block.update({"tau_u_alloc": alloc_u, "tau_v_alloc": alloc_v,
                              "tau_r_alloc": alloc_r, "saturated": sat})
            else:       # no thrusters: nothing to saturate (fleet sim logs 0 too)
                block["saturated"] = np.zeros(k.size)
            if fe is not None:
                block["formation_error"] = fe
                block["dist_target"] = fe
                block["coord_error"] = tau_pre - tau_mean[k]
            for key, val in block.items():
                cols.setdefault(key, []).append(np.asarray(val))
        out: dict[str, np.ndarray] = {}
        for key, parts in cols.items():
            if key == "mode":
                out[key] = np.concatenate(parts).astype(object) if parts else np.array([], object)
            else:
                out[key] = np.concatenate(parts) if parts else np.array([])
        for key in TELEMETRY_COLUMNS:
            out.setdefault(key, np.array([]))
        out["id"] = out["id"].astype(int)
        # rows in (t, id) order, like fleet sim
        order = np.lexsort((out["id"], out["t"]))
        return {k: v[order] for k, v in out.items()}

    def _forces(self, vid: int, servo, u: np.ndarray, grid: np.ndarray):
        """The allocation's resultant force and its saturation, from SERVO_OUTPUT_RAW.

        Returns ``(tau_u_alloc, tau_v_alloc, tau_r_alloc, saturated)``, or four Nones when
        the vehicle has no thrusters. A PWM of 0 is MAVLink's "no output" (a vehicle
        without thrusters sends every channel 0): that sample gives NaN, never the
        reverse limit. ``saturated`` is 1 where a thruster's PWM is at its limit (1100 or
        1900 us, the allocation's clipped command), as ``fleet sim``'s column. The law's
        commanded force (``tau_u``...) comes from NAMED_VALUE_FLOAT ``TAU_*``."""
        none = (None, None, None, None)
        if not servo:
            return none
        spec = self.specs[vid]
        th = self.mission.world.thrusters
        if not th.enabled:
            return none
        try:
            table = (unicycle_table(spec.model) if isinstance(spec.model, UnicycleParams)
                     else default_table(spec.model, with_tunnel=th.tunnel,
                                        tunnel_u_half_m_s=th.tunnel_u_half_m_s))
            t0, tm0 = self.log.series(vid).start[0]
        except Exception:  # noqa: BLE001 - forces are a nicety; never fail the report
            return none
        return servo_forces(table, servo, tm0 - t0, u, grid)

    def _extra(self, telemetry) -> dict:
        g = self.gcs
        vehicles = {}
        for vid in self.ids:
            link = g.vehicle(vid) if g is not None else None
            vehicles[vid] = {
                "params_uploaded": self.params_set.get(vid),
                "restarts": self.restarts[vid],
                "pids": list(self.pids.get(vid, [])),
                "lost_events": link.lost_count if link else None,
                "mavlink_frames_received": link.rx_frames if link else None,
                "link_quality": link.link_quality() if link else None,
                "failed": vid in self.dead,
            }
        wall = time.monotonic() - (self.t_wall_start or time.monotonic())
        extra = {
            "runner": "sitl",
            "speedup": self.opt.speedup,
            "wall_time_s": wall,
            "mavlink_frames_received": g.rx_frames if g else None,
            "mavlink_bad_frames": g.rx_bad if g else None,
            "events": [{k: v for k, v in e.items() if k != "t_wall_s"} for e in self.events],
            "guard_events": self._guard_events(),
            "vehicles": vehicles,
        }
        if self.coordination is not None and "formation_error" in telemetry:
            extra["fleet"] = {"coordination": self._coordination_figures(telemetry)}
            dur = self.mission.duration_s
            for vid in self.ids:
                n, b = self.records.get(vid, (0, 0))
                sel = telemetry["id"] == vid
                fe = telemetry["formation_error"][sel]
                tv = telemetry["t"][sel]
                after = tv >= self.coordination.transient_s
                vehicles[vid].update({
                    "messages_heard_by_supervisor": n,
                    "bytes_heard_by_supervisor": b,
                    "records_implausible": dict(self.records_implausible.get(vid, {})),
                    "bytes_per_s": b / dur if dur > 0 else None,
                    "final_formation_error_m": _last_finite(fe),
                    "max_formation_error_after_transient_m":
                        float(np.nanmax(fe[after])) if np.any(np.isfinite(fe[after])) else None,
                    "final_coord_error": _last_finite(telemetry["coord_error"][sel]),
                })
        return extra

    def _guard_events(self) -> list[dict]:
        """The vehicles' guard trips, from their STATUSTEXTs (summary.json ``events``)."""
        g = self.gcs
        events = []
        for vid in self.ids:
            link = g.vehicle(vid) if g is not None else None
            for _, _, text in (list(link.statustexts) if link is not None else ()):
                trip = GuardTrip.parse(text)
                if trip is not None:
                    events.append(guard_event(vid, trip))
        return events

    def _coordination_figures(self, tel) -> dict:
        """The in-process runner's ``fleet.coordination`` figures, from the telemetry
        (disagreement and formation error on the log grid; messages as heard by the
        supervisor's zenoh session)."""
        spec = self.coordination
        t_all = tel["t"]
        grid = np.unique(t_all)
        dis, fe_max = [], []
        for t in grid:
            sel = t_all == t
            taus = tel["path_param"][sel]
            taus = taus[np.isfinite(taus)]
            fe = tel["formation_error"][sel]
            dis.append(float(taus.max() - taus.min()) if taus.size > 1 else np.nan)
            fe_max.append(float(np.nanmax(fe)) if np.any(np.isfinite(fe)) else np.nan)
        dis, fe_max = np.array(dis), np.array(fe_max)
        after = grid >= spec.transient_s

        def first_below(x, tol):
            ok = np.isfinite(x) & (x <= tol)
            if not ok.size or not ok[-1]:
                return None
            bad = np.flatnonzero(~ok)
            return float(grid[0] if bad.size == 0 else grid[bad[-1] + 1])

        total_msgs = sum(v[0] for v in self.records.values())
        total_bytes = sum(v[1] for v in self.records.values())
        n, dur = len(self.ids), self.mission.duration_s
        return {
            "law": spec.law.value,
            "graph_edges": [list(e) for e in spec.graph.edges],
            "message_period_s": spec.channel.message_period_s,
            "final_disagreement": _last_finite(dis),
            "max_disagreement_after_transient":
                float(np.nanmax(dis[after])) if np.any(np.isfinite(dis[after])) else None,
            "final_formation_error_m": _last_finite(fe_max),
            "max_formation_error_after_transient_m":
                float(np.nanmax(fe_max[after])) if np.any(np.isfinite(fe_max[after])) else None,
            "rms_formation_error_after_transient_m":
                float(np.sqrt(np.nanmean(fe_max[after] ** 2))) if np.any(after) else None,
            "transient_s": spec.transient_s,
            "time_formation_error_below_0.1_m_s": first_below(fe_max, 0.1),
            "time_formation_error_below_0.5_m_s": first_below(fe_max, 0.5),
            "time_disagreement_below_0.01_s": first_below(dis, 0.01),
            "bytes_per_message": 16,
            "messages_heard_by_supervisor": total_msgs,
            "mean_bytes_per_s_per_vehicle": total_bytes / (n * dur) if n and dur else None,
        }

    def cleanup(self) -> None:
        shutil.rmtree(self._tmp, ignore_errors=True)


def servo_forces(table, servo, t_shift: float, u: np.ndarray, grid: np.ndarray):
    """The allocation's resultant force and saturation on ``grid`` (mission time, s) from
    SERVO_OUTPUT_RAW rows ``(t_sim, (pwm1..pwm16))`` (``t_sim + t_shift`` is mission
    time; each grid point takes the last row at or before it), for the thruster
    ``table`` at surge ``u`` (m/s). Returns ``(tau_u, tau_v, tau_r, saturated)`` arrays,
    or four Nones when no row carries a force. PWM 0 is "no output": that row gives NaN,
    never the reverse limit; ``saturated`` is 1 where a thruster's PWM is at 1100 or
    1900 us."""
    none = (None, None, None, None)
    ts = np.array([s_[0] for s_ in servo]) + t_shift
    idx = np.searchsorted(ts, grid + 1e-9, side="right") - 1
    out = np.full((4, grid.size), np.nan)
    for j, i in enumerate(idx):
        if i < 0:
            continue
        pwm = servo[i][1][:table.n]
        if len(pwm) < table.n or any(p == 0 for p in pwm):
            continue            # no output on a channel: not a force
        thrust = []
        for p, thr in zip(pwm, table.thrusters):
            cmd = pwm_to_thrust(p, -thr.max_reverse_n, thr.max_forward_n)
            thrust.append(-cmd if thr.reversed else cmd)
        uj = float(u[j]) if np.isfinite(u[j]) else 0.0
        out[:3, j] = table.generalized_force(thrust, uj)
        out[3, j] = 1.0 if any(p <= 1100 or p >= 1900 for p in pwm) else 0.0
    if not np.isfinite(out[0]).any():
        return none
    return out[0], out[1], out[2], out[3]


def _last_finite(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a[-1]) if a.size else None


def _close_router(zt) -> None:
    """Close a multi-host fleet's router: with a host gone (its links dead, not closed)
    zenoh's close times out after sending its goodbyes; the session is closed anyway."""
    try:
        zt.close()
    except Exception as exc:  # noqa: BLE001 - zenoh.ZError "close operation timed out"
        print(f"fleet run: zenoh router close: {exc}", file=sys.stderr)


def _fleet_key_ok(name: str) -> bool:
    return bool(re.match(r"^[A-Za-z0-9_\-]{1,64}$", name))


def run_fleet(mission, options: RunOptions, *, stream: TextIO | None = None) -> RunResult:
    """Run ``mission`` across SITL processes (see the module docstring)."""
    sup = Supervisor(mission, options, stream=stream)
    return sup.run()
