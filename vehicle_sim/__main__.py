"""Start one simulated vehicle: ``auv-sitl`` (console script) or ``python -m vehicle_sim``.

::

    auv-sitl --id N [--mission FILE.toml] [--mavlink udpin:127.0.0.1:PORT]
             [--gcs udpout:HOST:PORT] [--speedup K] [--home LAT,LON] [--duration S]
             [--signing-key FILE] [--mission-timeout S] [--mission-retries N]
             [--pace-quantum S] [--print-params]
             [--zenoh-connect ENDPOINT ...] [--zenoh-listen ENDPOINT ...] [--mission-time T]

The vehicle listens on ``udpin:127.0.0.1:(14560 + N)`` by default and speaks the
contract of ``docs/mavlink.md``. Exit status: 0 after SIGINT/SIGTERM or ``--duration``,
2 for bad arguments or an invalid mission (the message names the problem), 1 when the
vehicle cannot start (e.g. the port is taken).

Mission file: the vehicle with id N of the mission (its model, controller, gains,
actuation, start state, rates, thrusters and current; ``[sim] pace_quantum_s``, the paced
loop's wake-up period unless ``--pace-quantum`` is given) and the mission's path, which
the vehicle holds as its initial path (replaced by a MAVLink mission upload). The mission's
duration, seed, report settings and other vehicles are not used; a speed profile
contributes its first speed as the cruise speed. Without ``--mission`` the vehicle is
:func:`default_mission`: the chapter-6 unicycle model with its thrusters, the unicycle
TT/PF/PT laws, 50 Hz control, starting at home at rest, with no path (upload one).

A fleet member: with a mission that has ``[formation]`` and ``--zenoh-connect`` (the
supervisor's zenoh endpoint; ``fleet run`` and ``fleet launch`` pass it), the vehicle is
coordinated: it has the mode COORDINATED with the mission's coordination law on board,
MISSION_START enters it, and its records cross zenoh (:mod:`vehicle_sim.fleet_link`).
Without ``--zenoh-connect`` the same mission gives a lone vehicle (no COORDINATED).

The vehicle is assembled from the mission by :func:`vehicle_sim.rig.build_rig`, the same
assembly as the in-process runner's.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import sys
import threading
from typing import Any, Sequence

from comms.mavlink import parse_udp
from comms.mavlink_signing import load_key
from comms.zenoh_transport import CoordTransport, ZenohAuth, ZenohMode

from .fleet_link import FLEET_MAX_LAG_S, FleetLink, fleet_key
from .mission import (LAWS, MAX_PACE_QUANTUM_S, PACE_QUANTUM_S, Mission, MissionError,
                      load_mission, parse_mission)
from .mission_plan import PathPlan, PlanKind
from .parent_watch import watch_parent
from .rig import build_rig
from .signals import ignore_stop_signals
from .sitl import Sitl, SitlSettings, VehicleSetup
from autopilot.loop import Mode

__all__ = ["main", "build_parser", "default_mission", "build_setup", "DEFAULT_PORT_BASE"]

#: Vehicle N listens on 127.0.0.1:(DEFAULT_PORT_BASE + N) by default.
DEFAULT_PORT_BASE = 14560
# PACE_QUANTUM_S (from vehicle_sim.mission.schema): the paced loop's default wake-up
# period, wall s, which a mission's ``[sim] pace_quantum_s`` and ``--pace-quantum`` change.
# A longer one costs less CPU at real time (BENCHMARKS.md, "Session 8"), but the telemetry
# then comes in bursts, and at speed-ups of 4 and more more than one heartbeat a burst: the
# ground station's heartbeat-period floor is the quantum (fleet.speedup.heartbeat_floor_s),
# else its LOST detection is fooled (tests/test_fleet_run.py failed before that floor).


def default_mission(vehicle_id: int) -> dict:
    """The mission (as parsed TOML) of a vehicle started without ``--mission``.

    Its ``[path]`` is a placeholder the vehicle drops: it starts with no path.
    """
    return {
        "mission": {"name": f"sitl-{vehicle_id}", "duration_s": 1.0},
        "sim": {"physics_dt_s": 0.01, "control_rate_hz": 50.0},
        "path": {"type": "line"},
        "world": {"thrusters": {"enabled": True, "time_constant_s": 0.1}},
        "defaults": {"model": "unicycle-ch6", "controller": "unicycle-pf",
                     "reference": {"speed_m_s": 1.0}},
        "vehicle": [{"id": vehicle_id,
                     "start": {"x": 0.0, "y": 0.0, "psi": 0.0, "u": 0.0}}],
    }


def _home(text: str) -> tuple[float, float]:
    try:
        lat_s, lon_s = text.split(",")
        lat, lon = float(lat_s), float(lon_s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--home {text!r}: expected LAT,LON in degrees") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
        raise argparse.ArgumentTypeError(
            f"--home {text!r}: expected latitude in [-90, 90] and longitude in [-180, 180]")
    return lat, lon


def _quantum(text: str) -> float:
    v = _nonneg_float(text)
    if v > MAX_PACE_QUANTUM_S:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a number in [0, {MAX_PACE_QUANTUM_S:g}] (s of wall time)")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number >= 0")
    return v


def _pos_float(text: str) -> float:
    v = _nonneg_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number > 0")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="auv-sitl",
                                description="One simulated AUV speaking MAVLink 2 (docs/mavlink.md).")
    p.add_argument("--id", type=int, required=True, help="vehicle id = MAVLink system id (1..250)")
    p.add_argument("--mission", metavar="FILE.toml", help="mission file (docs/mission.md)")
    p.add_argument("--mavlink", metavar="udpin:HOST:PORT",
                   help="where to listen (default udpin:127.0.0.1:14560+ID)")
    p.add_argument("--gcs", action="append", default=[], metavar="udpout:HOST:PORT",
                   help="ground station to push to from the start (repeatable)")
    p.add_argument("--speedup", type=_nonneg_float, default=1.0, metavar="K",
                   help="simulation speed over wall clock (default 1; 0 = as fast as possible)")
    p.add_argument("--home", type=_home, default=(0.0, 0.0), metavar="LAT,LON",
                   help="home position in degrees (default 0,0)")
    p.add_argument("--duration", type=_pos_float, default=None, metavar="S",
                   help="stop after S seconds of simulation time (default: run until signalled)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key file (32 bytes, 64 hex digits or a passphrase)")
    p.add_argument("--mission-timeout", type=_pos_float, default=1.5, metavar="S",
                   help="mission upload: wall-clock seconds before re-requesting an item (1.5)")
    p.add_argument("--mission-retries", type=int, default=5, metavar="N",
                   help="mission upload: re-requests before giving up (5)")
    p.add_argument("--pace-quantum", type=_quantum, default=None, metavar="S",
                   help="wall-clock seconds between the paced loop's wake-ups; the simulation "
                        "runs ahead of the wall clock by at most this (default: the "
                        f"mission's [sim] pace_quantum_s, else {PACE_QUANTUM_S:g})")
    p.add_argument("--print-params", action="store_true",
                   help="print the parameter table (Markdown) and exit")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="a fleet member: the zenoh endpoint to connect to (the supervisor's), "
                        "e.g. tcp/127.0.0.1:7447 (repeatable; needs a mission with [formation])")
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (loopback), repeatable")
    p.add_argument("--zenoh-credentials", metavar="FILE",
                   help="a member of a members-only fleet: connect to the fleet's zenoh "
                        "router (--zenoh-connect) as its client with the USER:PASSWORD in "
                        "FILE (made by the launcher, mode 0600)")
    p.add_argument("--mission-time", type=float, default=0.0, metavar="T",
                   help="a fleet member's mission time at MISSION_START until the first FRP "
                        "record, s (a restarted vehicle's estimate)")
    return p


def build_setup(mission: Mission, spec: Any, *, has_path: bool = True,
                coordinated: bool = False, link: Any = None) -> VehicleSetup:
    """The :class:`vehicle_sim.sitl.VehicleSetup` of one mission vehicle.

    The rig is :func:`vehicle_sim.rig.build_rig` (the in-process runner's assembly); the
    controllers of the vehicle's other path modes are built from the laws registered for
    its model kind with their default gains (the mission's law keeps the mission's gains).
    ``coordinated``: a fleet member (the mission's coordination on board, COORDINATED is
    the mode MISSION_START enters; ``link`` is its :class:`vehicle_sim.fleet_link.FleetLink`).
    """
    rig = build_rig(mission, spec, mode=spec.mode, coordinated=coordinated)
    controllers = dict(rig.vehicle.task.controllers)
    fixed = {spec.mode: frozenset(LAWS[spec.controller].gains_fixed)}
    kind = spec.model.kind
    for law_kind, info in LAWS.items():
        if info.vehicle is not kind or info.mode in controllers:
            continue
        try:
            other = dataclasses.replace(spec, controller=law_kind, mode=info.mode,
                                        gains=dict(info.gains_defaults), options={})
            ctrl = other.build_controller()
            if hasattr(ctrl, "gains") and hasattr(ctrl.gains, "actuation"):
                ctrl = dataclasses.replace(ctrl, gains=dataclasses.replace(
                    ctrl.gains, actuation=spec.actuation))
        except Exception as exc:  # a law not installed, or not valid for this model
            print(f"auv-sitl: note: no {info.mode.name} law ({law_kind.value}: {exc})",
                  file=sys.stderr)
            continue
        controllers[info.mode] = ctrl
        fixed[info.mode] = frozenset(info.gains_fixed)
    speed = float(spec.reference.speed.value(0.0)[0])
    plan = PathPlan()
    if has_path:
        path = mission.path
        sched = spec.reference.schedule
        closed = bool(getattr(path, "closed", False))
        tau_end = math.inf if closed else float(path.tau_max)
        plan = PathPlan(PlanKind.FILE, path, tau_end=tau_end,
                        tau_per_speed=(sched.tau_dot / speed) if speed > 0 else 1.0,
                        schedule_tau0=sched.tau0, target_tau0=rig.vehicle.task.tau0)
    return VehicleSetup(rig=rig, control_dt_s=mission.sim.control_dt_s,
                        controllers=controllers,
                        auto_mode=Mode.COORDINATED if coordinated else spec.mode,
                        cruise_speed_m_s=speed if speed > 0 else 1.0, file_plan=plan,
                        name=spec.name, fixed_gains=fixed, link=link)


def pace_quantum(args: argparse.Namespace, mission: Mission) -> float:
    """The paced loop's wake-up period, wall s: ``--pace-quantum`` when given, else the
    mission's ``[sim] pace_quantum_s`` (:data:`PACE_QUANTUM_S` when the file has none)."""
    return mission.sim.pace_quantum_s if args.pace_quantum is None else args.pace_quantum


def main(argv: Sequence[str] | None = None) -> int:
    """Run one vehicle (see the module docstring); returns the exit status."""
    args = build_parser().parse_args(argv)
    watch_parent()      # launched by a fleet: die with the launcher (vehicle_sim/parent_watch.py)
    if not 1 <= args.id <= 250:
        print(f"auv-sitl: --id {args.id}: expected a vehicle id in 1..250", file=sys.stderr)
        return 2
    try:
        if args.mission:
            mission = load_mission(args.mission)
            try:
                spec = mission.vehicle(args.id)
            except KeyError:
                ids = ", ".join(str(v.id) for v in mission.vehicles)
                print(f"auv-sitl: {args.mission}: no vehicle with id {args.id} "
                      f"(vehicle ids: {ids})", file=sys.stderr)
                return 2
        else:
            mission = parse_mission(default_mission(args.id), file="<default vehicle>")
            spec = mission.vehicle(args.id)
    except MissionError as exc:
        print(f"auv-sitl: {exc}", file=sys.stderr)
        return 2
    coordinated = bool(args.zenoh_connect or args.zenoh_listen)
    if coordinated and not args.mission:
        print("auv-sitl: --zenoh-connect/--zenoh-listen: a fleet member needs --mission "
              "(a mission with [formation])", file=sys.stderr)
        return 2
    if coordinated and mission.coordination is None:
        print(f"auv-sitl: {args.mission}: no [formation]: --zenoh-connect/--zenoh-listen are "
              "for a fleet member (leave them out for a lone vehicle)", file=sys.stderr)
        return 2
    zauth = None
    if args.zenoh_credentials:
        if not args.zenoh_connect or args.zenoh_listen:
            print("auv-sitl: --zenoh-credentials: a member of a members-only fleet connects "
                  "to its router (--zenoh-connect) and listens on nothing (no "
                  "--zenoh-listen)", file=sys.stderr)
            return 2
        try:
            zauth = ZenohAuth.read(args.zenoh_credentials)
        except ValueError as exc:
            print(f"auv-sitl: --zenoh-credentials: {exc}", file=sys.stderr)
            return 2
    listen = args.mavlink or f"udpin:127.0.0.1:{DEFAULT_PORT_BASE + args.id}"
    try:
        if parse_udp(listen).kind != "udpin":
            raise ValueError(f"--mavlink {listen!r}: expected udpin:HOST:PORT")
        for g in args.gcs:
            if parse_udp(g, "udpout").kind != "udpout":
                raise ValueError(f"--gcs {g!r}: expected udpout:HOST:PORT")
        key = load_key(args.signing_key) if args.signing_key else None
        if args.mission_retries < 0:
            raise ValueError(f"--mission-retries {args.mission_retries}: expected >= 0")
        if not math.isfinite(args.mission_time):
            raise ValueError(f"--mission-time {args.mission_time!r}: expected a finite time in s")
        extra = {"max_lag_s": FLEET_MAX_LAG_S} if coordinated else {}
        settings = SitlSettings(sysid=args.id, listen=listen, gcs=tuple(args.gcs),
                                speedup=args.speedup, home_deg=args.home,
                                duration_s=args.duration, signing_key=key,
                                mission_timeout_s=args.mission_timeout,
                                mission_retries=args.mission_retries,
                                pace_quantum_s=pace_quantum(args, mission), **extra)
    except ValueError as exc:
        print(f"auv-sitl: {exc}", file=sys.stderr)
        return 2
    link = None
    if coordinated:
        cs = mission.coordination
        link = FleetLink(args.id, cs.graph.neighbours(args.id), cs.channel.link, mission.seed,
                         speedup=args.speedup, mission_time0=args.mission_time,
                         duration_s=mission.duration_s)
    setup = build_setup(mission, spec, has_path=bool(args.mission), coordinated=coordinated,
                        link=link)
    if args.print_params:
        settings = dataclasses.replace(settings, listen="udpin:127.0.0.1:0", gcs=())
        sitl = Sitl(setup, settings)
        sitl.endpoint.close()
        print(sitl.params.markdown())
        return 0
    if link is None:
        return _run(setup, settings, args, listen)
    try:
        secure = {} if zauth is None else {"mode": ZenohMode.CLIENT, "auth": zauth}
        transport = CoordTransport(fleet_key(mission.name), args.id, listen=args.zenoh_listen,
                                   connect=args.zenoh_connect, on_record=link.on_record, **secure,
                                   hear_other_fleets=False,
                                   senders=mission.coordination.graph.neighbours(args.id))
    except Exception as exc:  # noqa: BLE001 - zenoh refuses the endpoints
        print(f"auv-sitl: cannot open the zenoh session: {exc}", file=sys.stderr)
        return 1
    with transport:
        link.transport = transport
        return _run(setup, settings, args, listen,
                    f", zenoh {args.zenoh_listen or '-'} -> {args.zenoh_connect or '-'}")


def _run(setup: VehicleSetup, settings: SitlSettings, args: argparse.Namespace, listen: str,
         where: str = "") -> int:
    """Open the vehicle's endpoint and run its loop until stopped; the exit status."""
    try:
        sitl = Sitl(setup, settings)
    except OSError as exc:
        print(f"auv-sitl: {exc}", file=sys.stderr)
        return 1
    sitl.install_signal_handlers()
    if setup.link is None:
        # Waypoint paths need scipy.interpolate (about 0.5 s of CPU to import): a lone
        # vehicle loads it beside the running loop rather than stalling the loop on the first
        # mission upload. A fleet member does not: its fleet starts all at once, and 48
        # processes importing it beside their loops starved the first vehicles' loops
        # (the supervisor's configuration commands went unanswered in bench_fleet_sitl).
        threading.Thread(target=importlib.import_module, args=("scipy.interpolate",),
                         daemon=True).start()
    print(f"auv-sitl: vehicle {args.id} ({setup.name}) on {listen}{where}, speed-up "
          f"{args.speedup:g}", file=sys.stderr, flush=True)
    try:
        return sitl.run_loop()
    finally:
        ignore_stop_signals()      # a SIGTERM storm cannot kill it while it closes


if __name__ == "__main__":
    sys.exit(main())
