"""The ground-station subcommands of ``fleet``: launch, status, arm, disarm, mode, start,
stop, upload, param, watch, run.

::

    fleet launch MISSION.toml [--speedup K] [--base-port P|auto] [--restart] [--hosts FILE]
    fleet status  [TARGETS] [--json]
    fleet arm     [TARGETS] [--force]          fleet disarm [TARGETS] [--force]
    fleet mode MODE [TARGETS]                  (idle, hold, tt, pf, pt, coordinated, abort or its number)
    fleet start   [TARGETS]                    (MAV_CMD_MISSION_START)
    fleet stop    [TARGETS] [--disarm] [--shutdown]  (mode HOLD; --shutdown: end the fleet)
    fleet upload  [TARGETS] (--waypoints X,Y X,Y ... | --loiter X,Y,R[,TURNS] | --file F) [--speed V]
    fleet param get NAME... [TARGETS]          fleet param set NAME VALUE [TARGETS]
    fleet param diff [TARGETS] [--file F.parm]
    fleet watch   [TARGETS] [--interval S] [--count N]
    fleet run MISSION.toml --out DIR [--speedup K] [--restart] [--base-port P|auto] ...

TARGETS says which vehicles and where they are:

- ``--fleet NAME``: a fleet started by ``fleet launch`` (which writes its registry,
  ``<runtime dir>/<NAME>.json``: ids, endpoints, pids, and its own pid and process start
  time; the runtime dir is ``$AUV_FLEET_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/auv-fleet``,
  else ``/tmp/auv-fleet-<uid>``). One fleet per name: a second ``fleet launch`` of a
  mission whose fleet is running is refused, naming the running one; the registry of a
  dead ``fleet launch`` (``kill -9``) is removed by the next command that reads the
  registries. Without any target option the one running fleet is used;
- ``--mission FILE``: the vehicle ids of a mission on the default ports
  (``--base-port``, 14560 + id);
- ``--vehicles 1,2,5`` or ``--vehicles 1=127.0.0.1:14561,2=127.0.0.1:15000``;
- ``--id N`` (repeatable): only these vehicles of the fleet;
- ``--signing-key FILE``: sign with this MAVLink 2 key (a ``fleet launch --hosts``
  fleet's key is found through its registry: docs/multihost.md).

Every command that changes something tracks each vehicle's acknowledgement with the
protocol's retries (:mod:`comms.gcs`), prints one line per vehicle (``vehicle 2: OK`` or
``vehicle 2: FAILED: MAV_CMD_COMPONENT_ARM_DISARM DENIED: Arming denied: ...``) and exits
1 when any vehicle failed; 2 for bad options or an invalid mission; 0 otherwise. A
vehicle that does not answer within ``--timeout`` is named as unreachable.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import secrets
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from autopilot.loop import Mode
from comms.gcs import (GcsError, GroundStation, LinkState, ParamError, UnreachableError,
                       _astuple, waypoint_items)
from comms.mavlink_mission import GLOBAL_FRAMES, LOCAL_FRAMES, MissionItem
from comms.mavlink_signing import load_key
from comms.zenoh_transport import ZenohAuth
from vehicle_sim.fleet_link import fleet_key
from vehicle_sim.mission import MissionError, PathType, load_mission

from .agent import RemoteFleet, add_agent_subcommand, read_agent_credentials, read_hosts
from .fleet_status import format_status, mode_name, status_rows
from .launcher import (FleetLauncher, LaunchError, member_args, members_only,
                       open_rendezvous)
from .owner import me, owned_tempdir, owner_alive, reclaim_tempdirs
from .report import (OutputDirError, _swap_into_place, check_out_dir, compute_summary,
                     format_summary_table, merge_extra, write_outputs)
from .speedup import SPEEDUP_EXPECTED, check_speedup, heartbeat_floor_s
from .mission_check import ineffective_keys
from .supervisor import RunError, RunOptions, Supervisor
from .web_cli import add_view_subcommand, add_web_options, print_url
from .web_map import LiveSource, WebMap, WebMapError

__all__ = [
    "add_subcommands",
    "runtime_dir",
    "parse_mode",
    "read_waypoint_file",
    "EXIT_OK",
    "EXIT_FAILED",
    "EXIT_INVALID",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2

_MODE_ALIASES = {"idle": Mode.IDLE.value, "manual": Mode.IDLE.value,
                 "hold": Mode.HOLD.value, "poshold": Mode.HOLD.value,
                 "tt": Mode.TRAJECTORY_TRACKING.value,
                 "trajectory-tracking": Mode.TRAJECTORY_TRACKING.value,
                 "trajectory_tracking": Mode.TRAJECTORY_TRACKING.value,
                 "pf": Mode.PATH_FOLLOWING.value, "path-following": Mode.PATH_FOLLOWING.value,
                 "path_following": Mode.PATH_FOLLOWING.value, "auto": Mode.PATH_FOLLOWING.value,
                 "pt": Mode.PATH_TRACKING.value, "path-tracking": Mode.PATH_TRACKING.value,
                 "path_tracking": Mode.PATH_TRACKING.value, "guided": Mode.PATH_TRACKING.value,
                 "coordinated": Mode.COORDINATED.value, "co": Mode.COORDINATED.value,
                 "abort": Mode.ABORT.value, "surface": Mode.ABORT.value}


class _UsageError(ValueError):
    """A bad option (exit 2)."""


def _err(cmd: str, msg: str) -> None:
    print(f"fleet {cmd}: error: {msg}", file=sys.stderr)


# --------------------------------------------------------------------------------------
# Registry of launched fleets
# --------------------------------------------------------------------------------------
def runtime_dir() -> Path:
    """Where ``fleet launch`` writes its registry files."""
    env = os.environ.get("AUV_FLEET_RUNTIME_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg:
        return Path(xdg) / "auv-fleet"
    return Path(tempfile_dir()) / f"auv-fleet-{os.getuid()}"


def tempfile_dir() -> str:
    return tempfile.gettempdir()


def _registry_live(data: dict) -> bool:
    """Whether the ``fleet launch`` that wrote a registry is still that process."""
    return owner_alive({"pid": data.get("pid"), "start": data.get("pid_start")})


def _registries() -> list[dict]:
    """The registries of running fleets; a dead owner's registry is removed (reclaimed)."""
    d = runtime_dir()
    out = []
    if not d.is_dir():
        return out
    for p in sorted(d.glob("*.json")):
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(data, dict):
            continue
        if _registry_live(data):
            data["_file"] = str(p)
            out.append(data)
        else:
            with contextlib.suppress(OSError):
                p.unlink()
    return out


class _FleetRunning(Exception):
    """A fleet of that name is running (its registry)."""

    def __init__(self, registry: dict, path: Path) -> None:
        self.registry, self.path = registry, path
        vs = registry.get("vehicles") or {}
        where = ", ".join(f"{vid} at {v.get('endpoint', '?')}" for vid, v in sorted(
            vs.items(), key=lambda kv: int(kv[0]))) or "still starting"
        pid = registry.get("pid")
        super().__init__(
            f"fleet {registry.get('name')!r} is already running: 'fleet launch' pid {pid} "
            f"({registry.get('mission')}), vehicles {where} (registry {path}); stop it first "
            f"(Ctrl-C in its terminal, or kill {pid}), or give this mission another "
            "[mission] name")


def _claim_registry(name: str, data: dict) -> Path:
    """Create the registry of fleet ``name`` if no live fleet holds it (one atomic
    ``link``: two launches at once cannot both win); a dead owner's is replaced. Raises
    :class:`_FleetRunning` naming the running fleet."""
    d = runtime_dir()
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    p = d / f"{name}.json"
    tmp = d / f".{name}.{os.getpid()}.claim"
    tmp.write_text(json.dumps(data, indent=2))
    try:
        for _ in range(3):
            try:
                os.link(tmp, p)
                return p
            except FileExistsError:
                pass
            try:
                other = json.loads(p.read_text())
            except FileNotFoundError:
                continue
            except (OSError, ValueError):
                other = None
            if isinstance(other, dict) and _registry_live(other):
                raise _FleetRunning(other, p)
            with contextlib.suppress(FileNotFoundError):
                p.unlink()          # a dead owner's (or unreadable): reclaimed
        raise _FleetRunning({"name": name}, p)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def _write_registry(name: str, data: dict) -> Path:
    d = runtime_dir()
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    p = d / f"{name}.json"
    tmp = p.with_suffix(f".json.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, p)
    return p


def _release_registry(p: Path) -> None:
    """Remove our registry (only if it is still ours)."""
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return
    mine = me()
    if isinstance(data, dict) and data.get("pid") == mine["pid"] \
            and data.get("pid_start") == mine["start"]:
        with contextlib.suppress(OSError):
            p.unlink()


# --------------------------------------------------------------------------------------
# Targets
# --------------------------------------------------------------------------------------
def _add_targets(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("targets")
    g.add_argument("--fleet", metavar="NAME", help="a fleet started with 'fleet launch'")
    g.add_argument("--mission", metavar="FILE", help="the vehicles of this mission, on the "
                                                     "default ports")
    g.add_argument("--vehicles", metavar="LIST",
                   help="ids (1,2,3) or id=host:port pairs (1=127.0.0.1:14561,...)")
    g.add_argument("--base-port", type=int, default=14560, metavar="P",
                   help="vehicle N listens on P + N (default 14560)")
    g.add_argument("--id", type=int, action="append", dest="ids", metavar="N",
                   help="only vehicle N (repeatable; default: every vehicle)")
    g.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="seconds to wait for each vehicle's heartbeat (default 5)")
    g.add_argument("--signing-key", metavar="FILE",
                   help="sign with this MAVLink 2 key (default: the key of a 'fleet "
                        "launch --hosts' fleet, from its registry)")


def _pick_registry(args) -> dict:
    """The registry of the fleet the target options name (``--fleet``, or the one
    running); raises _UsageError."""
    regs = _registries()
    if args.fleet:
        regs = [r for r in regs if r.get("name") == args.fleet]
        if not regs:
            names = ", ".join(r.get("name", "?") for r in _registries()) or "none"
            raise _UsageError(f"--fleet {args.fleet!r}: no such running fleet "
                              f"(running: {names})")
    if not regs:
        raise _UsageError("no running fleet found: start one with 'fleet launch "
                          "MISSION.toml', or name the vehicles with --mission or "
                          "--vehicles")
    if len(regs) > 1:
        raise _UsageError("several fleets are running (" + ", ".join(
            r.get("name", "?") for r in regs) + "): choose one with --fleet NAME")
    return regs[0]


def _signing(args) -> bytes | None:
    """The MAVLink 2 signing key of the targets: ``--signing-key FILE``, else the one
    the registry of a ``fleet launch --hosts`` fleet names (its 0600 file)."""
    path = getattr(args, "signing_key", None)
    if path is None and not (args.mission or args.vehicles):
        path = _pick_registry(args).get("signing_key_file")
    if path is None:
        return None
    try:
        return load_key(path)
    except (OSError, ValueError) as exc:
        raise _UsageError(f"the fleet's signing key {path}: {exc}") from None


def _hosts_of(args) -> dict[int, str] | None:
    """``{id: agent}`` of a multi-host fleet's registry (None for one host)."""
    if args.mission or args.vehicles:
        return None
    reg = _pick_registry(args)
    if not reg.get("agents"):
        return None
    return {int(k): v.get("agent") for k, v in (reg.get("vehicles") or {}).items()}


def _with_hosts(rows: list[dict], targets, agents) -> list[dict]:
    """A multi-host fleet's status rows with each vehicle's ``host`` and ``agent``."""
    if agents is None:
        return rows
    for r in rows:
        r["host"] = targets[r["id"]][0]
        r["agent"] = agents.get(r["id"])
    return rows


def _targets(args) -> dict[int, tuple[str, int]]:
    """``{id: (host, port)}`` from the target options (raises _UsageError)."""
    chosen: dict[int, tuple[str, int]] = {}
    given = [x for x in (args.fleet, args.mission, args.vehicles) if x]
    if len(given) > 1:
        raise _UsageError("give one of --fleet, --mission, --vehicles")
    if args.vehicles:
        for part in args.vehicles.split(","):
            part = part.strip()
            if not part:
                continue
            vid_s, sep, addr = part.partition("=")
            try:
                vid = int(vid_s)
            except ValueError:
                raise _UsageError(f"--vehicles: {part!r}: expected ID or ID=HOST:PORT") from None
            if sep:
                host, _, port = addr.rpartition(":")
                if not host or not port.isdigit():
                    raise _UsageError(f"--vehicles: {part!r}: expected ID=HOST:PORT")
                chosen[vid] = (host, int(port))
            else:
                chosen[vid] = ("127.0.0.1", args.base_port + vid)
    elif args.mission:
        try:
            mission = load_mission(args.mission)
        except MissionError as exc:
            raise _UsageError(str(exc)) from None
        chosen = {v.id: ("127.0.0.1", args.base_port + v.id) for v in mission.vehicles}
    else:
        reg = _pick_registry(args)
        if not reg.get("vehicles"):
            raise _UsageError(f"fleet {reg.get('name')!r} is still starting (pid "
                              f"{reg.get('pid')}): no vehicle answers yet")
        for vid, v in reg["vehicles"].items():
            chosen[int(vid)] = (v["host"], int(v["port"]))
    if args.ids:
        unknown = [i for i in args.ids if i not in chosen]
        if unknown:
            raise _UsageError(f"--id {unknown}: not in the fleet (vehicles "
                              f"{sorted(chosen)})")
        chosen = {i: chosen[i] for i in args.ids}
    if not chosen:
        raise _UsageError("no vehicles selected")
    return chosen


def _open(args, cmd: str, extra_wait: bool = False):
    """A started GroundStation on the targets and the ids that answered; prints the
    unreachable ones."""
    targets = _targets(args)
    key = _signing(args)
    # a vehicle on another host is reached from any of this host's addresses; our own
    # link id, so that our signed stream is not taken for a replay of the launcher's
    loop = all(h.startswith("127.") or h == "localhost" for h, _ in targets.values())
    gcs = GroundStation(targets, heartbeat_hz=5.0,
                        bind=("127.0.0.1" if loop else "0.0.0.0", 0), signing_key=key,
                        link_id=2 + secrets.randbelow(254))
    gcs.start()
    try:
        gcs.wait_heartbeats(timeout=args.timeout)
        missing: list[int] = []
    except UnreachableError as exc:
        missing = list(getattr(exc, "missing", []))
        for vid in missing:
            host, port = targets[vid]
            print(f"vehicle {vid}: UNREACHABLE: no heartbeat within {args.timeout:g} s "
                  f"from {host}:{port}", file=sys.stderr)
    ok = [vid for vid in sorted(targets) if vid not in missing]
    return gcs, ok, missing


# --------------------------------------------------------------------------------------
# Commands
# --------------------------------------------------------------------------------------
def parse_mode(text: str) -> int:
    """A mode name (``pf``, ``path-following``, ``HOLD``...) or number -> custom mode."""
    t = text.strip().lower()
    if t.isdigit():
        v = int(t)
        try:
            Mode(v)
        except ValueError:
            raise _UsageError(f"mode {text!r}: expected one of the custom mode numbers "
                              + ", ".join(str(m.value) for m in Mode)) from None
        return v
    if t in _MODE_ALIASES:
        return _MODE_ALIASES[t]
    for m in Mode:
        if m.name.lower() == t:
            return m.value
    raise _UsageError(f"mode {text!r}: expected one of "
                      + ", ".join(sorted(set(_MODE_ALIASES))) + " or a number")


def _report(results: dict, missing: list[int], what: str) -> int:
    failed = bool(missing)
    for vid in sorted(results):
        r = results[vid]
        if isinstance(r, Exception):
            failed = True
            text = str(r)
            if text.startswith(f"vehicle {vid}: "):
                text = text[len(f"vehicle {vid}: "):]
            print(f"vehicle {vid}: FAILED: {text}")
        else:
            extra = ""
            if hasattr(r, "attempts") and getattr(r, "attempts", 1) > 1:
                extra = f" (after {r.attempts} attempts)"
            print(f"vehicle {vid}: OK: {what}{extra}")
    return EXIT_FAILED if failed else EXIT_OK


def _simple(args, cmd: str, fn, what: str) -> int:
    try:
        gcs, ok, missing = _open(args, cmd)
    except _UsageError as exc:
        _err(cmd, str(exc))
        return EXIT_INVALID
    try:
        results = gcs.for_each(ok, lambda vid: fn(gcs, vid))
    finally:
        gcs.close()
    return _report(results, missing, what)


def _cmd_arm(args) -> int:
    return _simple(args, "arm", lambda g, vid: g.arm(vid, force=args.force), "armed")


def _cmd_disarm(args) -> int:
    return _simple(args, "disarm", lambda g, vid: g.disarm(vid, force=args.force), "disarmed")


def _cmd_mode(args) -> int:
    try:
        mode = parse_mode(args.mode)
    except _UsageError as exc:
        _err("mode", str(exc))
        return EXIT_INVALID
    return _simple(args, "mode", lambda g, vid: g.set_mode(vid, mode),
                   f"mode {mode_name(mode)}")


def _cmd_start(args) -> int:
    return _simple(args, "start", lambda g, vid: g.mission_start(vid), "mission started")


def _cmd_stop(args) -> int:
    reg = None
    if args.shutdown:
        try:
            if args.mission or args.vehicles:
                raise _UsageError("--shutdown ends a fleet started by 'fleet launch': "
                                  "select it with --fleet NAME (or no target option)")
            if args.ids:
                raise _UsageError("--shutdown ends the whole fleet: no --id")
            reg = _pick_registry(args)
        except _UsageError as exc:
            _err("stop", str(exc))
            return EXIT_INVALID
    disarm = args.disarm or args.shutdown

    def fn(g, vid):
        r = g.set_mode(vid, Mode.HOLD)
        if disarm:
            r = g.disarm(vid)
        return r

    status = _simple(args, "stop", fn, "holding" + (" and disarmed" if disarm else ""))
    if reg is None or status == EXIT_INVALID:
        return status
    return max(status, _shutdown(reg, args.shutdown_timeout))


def _shutdown(reg: dict, timeout_s: float) -> int:
    """End a launched fleet: SIGTERM to its ``fleet launch`` (the process the registry
    names, checked by its start time), which stops its vehicles: its own processes, or
    through the agents for a multi-host fleet, each agent stopping its vehicles and
    answering with their exit statuses. Waits for the launcher to end."""
    owner = {"pid": reg.get("pid"), "start": reg.get("pid_start")}
    name = reg.get("name")
    if not owner_alive(owner):
        print(f"fleet '{name}': its 'fleet launch' (pid {owner['pid']}) has already ended")
        return EXIT_OK
    try:
        os.kill(int(owner["pid"]), signal.SIGTERM)
    except OSError as exc:
        print(f"fleet '{name}': FAILED: cannot signal its 'fleet launch' (pid "
              f"{owner['pid']}): {exc}")
        return EXIT_FAILED
    deadline = time.monotonic() + timeout_s
    ev = threading.Event()
    while owner_alive(owner) and time.monotonic() < deadline:
        ev.wait(0.05)
    if owner_alive(owner):
        print(f"fleet '{name}': FAILED: its 'fleet launch' (pid {owner['pid']}) did not end "
              f"within {timeout_s:g} s of SIGTERM")
        return EXIT_FAILED
    agents = sorted(reg.get("agents") or {})
    print(f"fleet '{name}': stopped: its 'fleet launch' (pid {owner['pid']}) ended"
          + (f" after asking agents {', '.join(agents)} to stop their vehicles"
             if agents else ", every vehicle process stopped"))
    return EXIT_OK


def _cmd_status(args) -> int:
    try:
        agents = _hosts_of(args)
        targets = _targets(args)
        gcs, ok, missing = _open(args, "status")
    except _UsageError as exc:
        _err("status", str(exc))
        return EXIT_INVALID
    try:
        deadline = time.monotonic() + min(3.0, args.timeout)
        for vid in ok:
            for t in ("LOCAL_POSITION_NED", "NAV_CONTROLLER_OUTPUT", "NAMED_VALUE_FLOAT"):
                if gcs.vehicle(vid).get(t) is None:
                    gcs.wait_message(vid, t, max(0.0, deadline - time.monotonic()))
            if "LATE_STEPS" not in gcs.vehicle(vid).named:     # 1 Hz
                gcs.wait_message(vid, "NAMED_VALUE_INT", max(0.0, deadline - time.monotonic()),
                                 lambda m: m.name == "LATE_STEPS")
        rows = _with_hosts(status_rows(gcs, sorted(ok) + sorted(missing)), targets, agents)
    finally:
        gcs.close()
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_status(rows))
    return EXIT_FAILED if missing else EXIT_OK


def _cmd_watch(args) -> int:
    try:
        agents = _hosts_of(args)
        targets = _targets(args)
        gcs, ok, missing = _open(args, "watch")
    except _UsageError as exc:
        _err("watch", str(exc))
        return EXIT_INVALID
    ids = sorted(ok) + sorted(missing)
    tty = sys.stdout.isatty()
    lines = 0
    n = 0
    stop = threading.Event()
    web = None
    try:
        if args.web:
            try:
                web = WebMap(LiveSource(gcs, ids, _watched_mission(args)), port=args.web_port)
            except WebMapError as exc:
                _err("watch", str(exc))
                return EXIT_INVALID
            print_url(web, "live")
        while not stop.is_set():
            table = format_status(_with_hosts(status_rows(gcs, ids), targets, agents))
            if tty and lines:
                sys.stdout.write(f"\x1b[{lines}F")
            sys.stdout.write(("\x1b[2K" if tty else "") + table.replace(
                "\n", "\n" + ("\x1b[2K" if tty else "")) + "\n")
            if not tty:
                sys.stdout.write("\n")
            sys.stdout.flush()
            lines = table.count("\n") + 1
            n += 1
            if args.count and n >= args.count:
                break
            stop.wait(args.interval)
    except KeyboardInterrupt:
        pass
    finally:
        if web is not None:
            web.close()
        gcs.close()
    return EXIT_OK


def _watched_mission(args):
    """The mission of the watched fleet, for the map's path and formation: ``--mission``,
    or the one ``fleet launch`` recorded in its registry (None when neither is readable)."""
    files = [args.mission] if args.mission else [
        r.get("mission") for r in _registries()
        if not args.fleet or r.get("name") == args.fleet]
    for f in files:
        if f:
            try:
                return load_mission(f)
            except MissionError:
                return None
    return None


def read_waypoint_file(path: str) -> tuple[list, float | None]:
    """Mission items from a file: a QGroundControl ``QGC WPL 110`` plain-text mission, or a
    mission TOML whose ``[path]`` is waypoints or a circle (with its speed)."""
    p = Path(path)
    text = p.read_text()
    if text.startswith("QGC WPL"):
        items = []
        for ln, line in enumerate(text.splitlines()[1:], start=2):
            if not line.strip():
                continue
            f = line.split("\t") if "\t" in line else line.split()
            if len(f) < 12:
                raise _UsageError(f"{path}:{ln}: expected 12 fields (QGC WPL 110), got {len(f)}")
            seq, cur, frame, cmd = int(f[0]), int(f[1]), int(f[2]), int(f[3])
            p1, p2, p3, p4, x, y, z = (float(v) for v in f[4:11])
            auto = int(float(f[11]))

            scale = 1e7 if frame in GLOBAL_FRAMES else (1e4 if frame in LOCAL_FRAMES else 1.0)
            items.append(MissionItem(len(items), frame, cmd, 0, auto, p1, p2, p3, p4,
                                     int(round(x * scale)), int(round(y * scale)), z))
        return items, None

    try:
        mission = load_mission(p)
    except MissionError as exc:
        raise _UsageError(str(exc)) from None
    spec = mission.path_spec
    speed = float(mission.vehicles[0].reference.speed.value(0.0)[0]) if mission.vehicles else None
    if spec.type is PathType.WAYPOINTS:
        return waypoint_items([tuple(pt) for pt in spec.params["points_m"]],
                              speed_m_s=speed), speed
    if spec.type is PathType.CIRCLE:
        return _loiter_items(spec.params["center_m"][0], spec.params["center_m"][1],
                             spec.params["radius_m"] * spec.params["direction"], 0.0,
                             speed), speed
    raise _UsageError(f"{path}: a [path] of type {spec.type.value!r} has no MAVLink mission "
                      "form (waypoints and circle do); the vehicle loads it from the mission "
                      "file instead")


def _loiter_items(x: float, y: float, radius: float, turns: float, speed: float | None):
    items = []
    if speed is not None:
        items.append(MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                 0, 1, 1.0, float(speed), -1.0, 0.0, 0, 0, 0.0))
    items.append(MissionItem(len(items), mavlink.MAV_FRAME_LOCAL_NED,
                             mavlink.MAV_CMD_NAV_LOITER_TURNS, 0, 1, float(turns), 0.0,
                             float(radius), 0.0, int(round(x * 1e4)), int(round(y * 1e4)), 0.0))
    return items


def _cmd_upload(args) -> int:
    try:
        sources = [s for s in (args.waypoints, args.loiter, args.file) if s]
        if len(sources) != 1:
            raise _UsageError("give exactly one of --waypoints, --loiter, --file")
        if args.waypoints:
            pts = []
            for w in args.waypoints:
                try:
                    x, y = (float(v) for v in w.split(","))
                except ValueError:
                    raise _UsageError(f"--waypoints: {w!r}: expected X,Y in metres") from None
                pts.append((x, y))
            items = waypoint_items(pts, speed_m_s=args.speed)
        elif args.loiter:
            try:
                vals = [float(v) for v in args.loiter.split(",")]
            except ValueError:
                raise _UsageError(f"--loiter {args.loiter!r}: expected X,Y,R[,TURNS]") from None
            if len(vals) not in (3, 4):
                raise _UsageError(f"--loiter {args.loiter!r}: expected X,Y,R[,TURNS]")
            items = _loiter_items(vals[0], vals[1], vals[2], vals[3] if len(vals) == 4 else 0.0,
                                  args.speed)
        else:
            items, _ = read_waypoint_file(args.file)
            if args.speed is not None:
                items = waypoint_items([], speed_m_s=args.speed) + items
        gcs, ok, missing = _open(args, "upload")
    except (_UsageError, OSError, ValueError) as exc:
        _err("upload", str(exc))
        return EXIT_INVALID

    def one(vid):
        gcs.mission_upload(vid, items)
        back = gcs.mission_download(vid)

        if [_astuple(a)[1:] for a in back] != [_astuple(a)[1:] for a in
                                              [type(b)(i, *_astuple(b)[1:]) for i, b in
                                               enumerate(items)]]:
            raise GcsError(vid, "the mission read back differs from the one uploaded")
        return len(items)

    try:
        results = gcs.for_each(ok, one)
    finally:
        gcs.close()
    return _report(results, missing, f"{len(items)} mission item(s) uploaded and read back")


def _read_parm(path: str) -> dict[str, float]:
    out = {}
    for ln, line in enumerate(Path(path).read_text().splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) < 2:
            raise _UsageError(f"{path}:{ln}: expected NAME VALUE")
        try:
            out[parts[0]] = float(parts[1])
        except ValueError:
            raise _UsageError(f"{path}:{ln}: {parts[1]!r} is not a number") from None
    return out


def _cmd_param(args) -> int:
    cmd = f"param {args.param_cmd}"
    try:
        ref = _read_parm(args.file) if getattr(args, "file", None) else None
        if args.param_cmd == "set":
            try:
                value = float(args.value)
            except ValueError:
                raise _UsageError(f"value {args.value!r}: expected a number") from None
        gcs, ok, missing = _open(args, cmd)
    except (_UsageError, OSError) as exc:
        _err(cmd, str(exc))
        return EXIT_INVALID
    try:
        if args.param_cmd == "get":
            def one(vid):
                return {n: gcs.param_get(vid, n).value for n in args.names}

            results = gcs.for_each(ok, one)
            failed = bool(missing)
            for vid in sorted(results):
                r = results[vid]
                if isinstance(r, Exception):
                    failed = True
                    print(f"vehicle {vid}: FAILED: {str(r).removeprefix(f'vehicle {vid}: ')}")
                else:
                    print(f"vehicle {vid}: " + "  ".join(f"{n} = {v:g}" for n, v in r.items()))
            return EXIT_FAILED if failed else EXIT_OK
        if args.param_cmd == "set":
            def one(vid):
                return gcs.param_set(vid, args.name, value)

            results = gcs.for_each(ok, one)
            return _report(results, missing, f"{args.name} = {value:g}")
        # diff
        lists = gcs.for_each(ok, gcs.param_list)
        failed = bool(missing)
        good = {}
        for vid, r in sorted(lists.items()):
            if isinstance(r, Exception):
                failed = True
                print(f"vehicle {vid}: FAILED: {str(r).removeprefix(f'vehicle {vid}: ')}")
            else:
                good[vid] = {n: pv.value for n, pv in r.items()}
        names = sorted(set().union(*[set(p) for p in good.values()])) if good else []
        diffs = []
        for n in names:
            vals = {vid: p.get(n) for vid, p in good.items()}
            if ref is not None:
                if n in ref and any(v is None or not math.isclose(v, ref[n], rel_tol=1e-6,
                                                                  abs_tol=1e-9)
                                    for v in vals.values()):
                    diffs.append((n, ref[n], vals))
            elif len({None if v is None else round(v, 9) for v in vals.values()}) > 1:
                diffs.append((n, None, vals))
        ids = sorted(good)
        if not diffs:
            print("no differences" + (f" from {args.file}" if ref is not None else
                                      f" between vehicles {ids}"))
        else:
            head = f"{'parameter':<16} " + (f"{'file':>10} " if ref is not None else "") + \
                " ".join(f"{'v' + str(i):>10}" for i in ids)
            print(head)
            for n, r, vals in diffs:
                print(f"{n:<16} " + (f"{r:>10.6g} " if ref is not None else "") +
                      " ".join(f"{vals[i]:>10.6g}" if vals[i] is not None else f"{'-':>10}"
                               for i in ids))
        return EXIT_FAILED if failed else EXIT_OK
    except ParamError as exc:  # pragma: no cover - reported per vehicle above
        print(str(exc))
        return EXIT_FAILED
    finally:
        gcs.close()


# --------------------------------------------------------------------------------------
# launch
# --------------------------------------------------------------------------------------
def _base_port(text: str):
    if text == "auto":
        return None
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a port number or 'auto'") from None
    if not 1024 <= v <= 65000:
        raise argparse.ArgumentTypeError(f"{v}: expected a port in 1024..65000")
    return v


def _speedup(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    try:
        return check_speedup(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text}: expected {SPEEDUP_EXPECTED}") from None


class _Stop(Exception):
    pass


#: ``fleet launch``'s directory of zenoh credentials (removed at exit; a dead launcher's
#: is reclaimed by the next launch).
ZENOH_DIR_PREFIX = "auv-fleet-zenoh-"


def _write_key(path: Path, key: bytes) -> Path:
    """A signing key file, 0600 from its creation (64 hexadecimal digits)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(key.hex() + "\n")
    return path


def _close_router(zt) -> None:
    try:
        zt.close()
    except Exception as exc:  # noqa: BLE001 - zenoh's close times out on a dead link
        print(f"fleet launch: zenoh router close: {exc}", file=sys.stderr)


def _start_remote(stack: contextlib.ExitStack, args, mission, plan, agents, reg: dict,
                  cancel: threading.Event):
    """``fleet launch --hosts``: the fleet's router on the plan's address (members only,
    agents included), a signing key, the vehicles through the agents. The credentials
    and the key go into an owned 0700 directory (the key file 0600), whose paths the
    registry holds; returns ``(RemoteFleet, the ground station's options)``."""
    ids = [v.id for v in mission.vehicles]
    reclaim_tempdirs(ZENOH_DIR_PREFIX)
    cdir = owned_tempdir(ZENOH_DIR_PREFIX)
    os.chmod(cdir, 0o700)
    stack.callback(shutil.rmtree, cdir, True)
    creds = members_only(cdir, mission.name, ids, agents)
    zt, _ = open_rendezvous(mission.name, ids, host=plan.address, credentials=creds,
                            port=plan.router_port)
    stack.callback(_close_router, zt)
    key = secrets.token_bytes(32) if plan.signing else None
    reg.update({"supervisor": plan.address, "router": plan.router,
                "hosts_file": str(Path(args.hosts).resolve()),
                "agents": {n: list(v) for n, v in plan.agents.items()},
                "zenoh_credentials": str(cdir),
                "signing_key_file": (str(_write_key(cdir / "signing.key", key))
                                     if key is not None else None)})
    fl = RemoteFleet(zt.session, fleet_key(mission.name), plan, mission.file,
                     speedup=args.speedup, gcs=None,
                     coordinated=getattr(mission, "coordination", None) is not None,
                     vehicle_credentials={vid: ZenohAuth.read(f)
                                          for vid, f in creds.vehicle_files.items()},
                     signing_key=key, cancel=cancel)
    return stack.enter_context(fl), {"bind": (plan.address, 0), "signing_key": key,
                                     "link_id": 1}


def _cmd_launch(args) -> int:
    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        _err("launch", str(exc))
        return EXIT_INVALID
    ids = [v.id for v in mission.vehicles]
    plan = agents = None
    if args.hosts:
        try:
            if args.zenoh_open:
                raise ValueError("a multi-host fleet is members only (no --zenoh-open)")
            plan = read_hosts(args.hosts, ids)
            agents = read_agent_credentials(plan.credentials, plan.agents)
        except ValueError as exc:
            _err("launch", str(exc) + (" (make them with fleet agent --make-credentials)"
                                       if plan is not None else ""))
            return EXIT_INVALID
    coordinated = getattr(mission, "coordination", None) is not None
    zenoh_ep = None
    creds = None
    extra = None
    if coordinated:
        def extra(vid: int) -> list[str]:
            return member_args(zenoh_ep, creds, vid)
    stop = threading.Event()
    why = {"sig": None}

    def on_signal(signum, frame):
        why["sig"] = signal.Signals(signum).name
        stop.set()

    name = mission.name
    reg = {"name": name, "mission": mission.file, "pid": os.getpid(),
           "pid_start": me()["start"], "speedup": args.speedup, "started": time.time(),
           "state": "starting", "vehicles": {}}
    try:
        reg_path = _claim_registry(name, reg)
    except _FleetRunning as exc:
        _err("launch", str(exc))
        return EXIT_FAILED
    except OSError as exc:
        _err("launch", f"cannot write the fleet registry in {runtime_dir()}: {exc}")
        return EXIT_FAILED
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM,
                                                    signal.SIGHUP)}
    status = EXIT_OK
    try:
        with contextlib.ExitStack() as stack:
            gcs_kw = {}
            if plan is not None:    # the vehicles on the agents' hosts
                fl, gcs_kw = _start_remote(stack, args, mission, plan, agents, reg, stop)
            elif coordinated:       # the fleet's zenoh router (members only by default)
                if not args.zenoh_open:
                    reclaim_tempdirs(ZENOH_DIR_PREFIX)
                    cdir = owned_tempdir(ZENOH_DIR_PREFIX)
                    stack.callback(shutil.rmtree, cdir, True)
                    creds = members_only(cdir, mission.name, ids)
                zt, zenoh_ep = open_rendezvous(mission.name, ids, credentials=creds)
                stack.enter_context(zt)
            if plan is None:
                fl = stack.enter_context(FleetLauncher(
                    mission.file, ids, speedup=args.speedup, base_port=args.base_port,
                    extra_args=extra))
            gcs = stack.enter_context(GroundStation(
                fl.endpoints(), heartbeat_hz=max(1.0, args.speedup),
                min_heartbeat_period_s=heartbeat_floor_s(
                    args.speedup, mission.sim.pace_quantum_s), **gcs_kw))
            try:
                gcs.wait_heartbeats(timeout=10.0 + 2.0 * len(ids),
                                    wake=lambda: _launch_check(fl))
            except UnreachableError as exc:
                _err("launch", str(exc))
                fl.keep_logs()
                for vid in getattr(exc, "missing", []):
                    tail = fl.vehicles[vid].stderr_tail(4)
                    if tail:
                        print(f"vehicle {vid} log ({fl.vehicles[vid].log_path}):\n{tail}",
                              file=sys.stderr)
                return EXIT_FAILED
            reg["state"] = "running"
            reg["vehicles"] = {str(vid): {"host": h, "port": p, "pid": fl.vehicles[vid].pid,
                                          "endpoint": f"udpin:{h}:{p}",
                                          "name": mission.vehicle(vid).name,
                                          "restarts": 0}
                               for vid, (h, p) in fl.endpoints().items()}
            if plan is not None:
                for vid, agent in plan.host_of().items():
                    reg["vehicles"][str(vid)]["agent"] = agent
            reg_path = _write_registry(name, reg)
            print(f"fleet '{name}': {len(ids)} vehicle(s) at speed-up {args.speedup:g} "
                  f"(registry {reg_path})")
            print(f"{'id':>3}  {'name':<16} {'endpoint':<24} {'pid':>8}"
                  + ("  agent" if plan is not None else ""))
            for vid, (h, p) in sorted(fl.endpoints().items()):
                print(f"{vid:>3}  {mission.vehicle(vid).name:<16} {'udpin:' + h + ':' + str(p):<24} "
                      f"{fl.vehicles[vid].pid:>8}"
                      + (f"  {plan.host_of()[vid]}" if plan is not None else ""))
            print("ready: connect a ground station to these endpoints; Ctrl-C stops the fleet",
                  flush=True)
            states = {vid: LinkState.OK for vid in ids}
            t_end = time.monotonic() + args.duration if args.duration else None
            while not stop.is_set():
                for _, _, text in getattr(fl, "drain_events", list)():  # agents lost
                    print(f"fleet launch: {text}", file=sys.stderr, flush=True)
                for vid, rc in fl.exited():
                    print(f"fleet launch: vehicle {vid} process exited with status {rc}",
                          file=sys.stderr, flush=True)
                    if args.restart:
                        try:
                            fl.restart(vid)     # a multi-host fleet's: by its agent
                        except LaunchError as exc:
                            if plan is None:
                                raise
                            # its agent lost or refusing: the others go on
                            print(f"fleet launch: {exc}", file=sys.stderr, flush=True)
                            continue
                        entry = reg["vehicles"][str(vid)]
                        entry["pid"] = fl.vehicles[vid].pid
                        entry["restarts"] = entry.get("restarts", 0) + 1
                        _write_registry(name, reg)
                        print(f"fleet launch: vehicle {vid} restarted (pid "
                              f"{fl.vehicles[vid].pid}, restart {entry['restarts']})",
                              file=sys.stderr, flush=True)
                for vid, st in gcs.link_states().items():
                    if st is not states[vid]:
                        print(f"fleet launch: vehicle {vid} link {st.value}", file=sys.stderr,
                              flush=True)
                        states[vid] = st
                if t_end is not None and time.monotonic() >= t_end:
                    break
                stop.wait(0.1)
    except LaunchError as exc:
        _err("launch", str(exc))
        status = EXIT_FAILED
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _release_registry(reg_path)
    if status == EXIT_OK:
        print(f"fleet launch: stopped ({why['sig'] or 'done'}); every vehicle process ended",
              file=sys.stderr)
    return status


def _launch_check(fl) -> None:
    for vid, rc in fl.exited():
        fl.keep_logs()
        tail = fl.vehicles[vid].stderr_tail(4)
        raise LaunchError(vid, f"process exited with status {rc} during start-up"
                               + (f":\n{tail}" if tail else ""))


# --------------------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------------------
def _fault(text: str):
    try:
        t, vid, what = text.split(":")
        return float(t), int(vid), what
    except ValueError:
        raise argparse.ArgumentTypeError(f"--fault {text!r}: expected T:ID:kill, "
                                         "T:ID:freeze or T:ID:thaw") from None


class _HeldInterrupt:
    """SIGINT as KeyboardInterrupt inside ``with guard:``, except inside
    ``with guard.held():``, where a Ctrl-C is held until the block ends (then raised, or
    dropped with ``discard=True``). Only in the main thread (where Python runs signal
    handlers); elsewhere both are no-ops."""

    def __init__(self) -> None:
        self._hold = 0
        self._pending = False
        self._old = None

    def _on_sigint(self, signum, frame) -> None:
        if self._hold:
            self._pending = True
        else:
            raise KeyboardInterrupt

    def __enter__(self) -> "_HeldInterrupt":
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def __exit__(self, *exc) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None

    @contextlib.contextmanager
    def held(self, discard: bool = False):
        installed = self._old is None and \
            threading.current_thread() is threading.main_thread()
        if installed:
            self.__enter__()
        self._hold += 1
        try:
            yield
        finally:
            self._hold -= 1
            pending, self._pending = self._pending, False
            if installed:
                self.__exit__()
            if pending and not discard and not self._hold:
                raise KeyboardInterrupt


def _cmd_run(args) -> int:
    try:
        mission = load_mission(args.mission).with_overrides(duration_s=args.duration)
    except MissionError as exc:
        _err("run", str(exc))
        return EXIT_INVALID
    try:
        out_dir = check_out_dir(args.out)
        opts = RunOptions(speedup=args.speedup, base_port=args.base_port, restart=args.restart,
                          live=(False if args.quiet else (True if args.live else None)),
                          quiet=args.quiet, tlogs=not args.no_tlogs,
                          faults=tuple(args.fault or ()), zenoh_open=args.zenoh_open,
                          web_port=args.web_port if args.web else None,
                          hosts=(read_hosts(args.hosts, [v.id for v in mission.vehicles])
                                 if args.hosts else None))
    except (OutputDirError, ValueError) as exc:
        _err("run", str(exc))
        return EXIT_INVALID
    for w in list(mission.warnings) + ineffective_keys(mission):
        print(f"fleet run: warning: {w}", file=sys.stderr)
    sup = Supervisor(mission, opts)
    guard = _HeldInterrupt()
    stage: Path | None = None
    written = False
    out = out_dir
    try:
        try:
            result = sup.run()
        except KeyboardInterrupt:
            _err("run", "interrupted (Ctrl-C): every vehicle was disarmed and its process "
                        f"stopped; nothing was written to {args.out}")
            return 130
        except RunError as exc:
            _err("run", f"{exc} (every vehicle process was stopped; nothing was written to "
                        f"{args.out})")
            return EXIT_FAILED
        # Outputs: written whole into a staging sibling of --out (the report, then the
        # .tlog files), which replaces --out in one rename with Ctrl-C held: an
        # interruption before it leaves --out as it was, after it the outputs are whole.
        with guard:
            summary = compute_summary(result.telemetry, mission)
            merge_extra(summary, result.summary_extra)
            parent = out_dir.absolute().parent
            parent.mkdir(parents=True, exist_ok=True)
            stage = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.stage-", dir=parent))
            stage.rmdir()           # a fresh name: write_outputs renames its work into it
            write_outputs(stage, mission, result.telemetry, summary, plots=not args.no_plots)
            if result.tlog_dir is not None and result.tlog_dir.is_dir():
                for p in sorted(result.tlog_dir.glob("*.tlog")):
                    os.replace(p, stage / p.name)
            with guard.held():
                _swap_into_place(stage, out_dir.absolute())
                stage, written = None, True
    except KeyboardInterrupt:
        if not written:
            if stage is not None:
                with guard.held(discard=True):
                    shutil.rmtree(stage, ignore_errors=True)
            _err("run", "interrupted (Ctrl-C) while writing the outputs: every vehicle "
                        f"process was stopped; nothing was written to {args.out}")
        else:
            _err("run", f"interrupted (Ctrl-C) after the outputs were written to {args.out}")
        return 130
    except Exception as exc:  # noqa: BLE001 - a report failure: exit 1 with the reason

        traceback.print_exc(file=sys.stderr)
        _err("run", f"{type(exc).__name__}: {exc}")
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        return EXIT_FAILED
    finally:
        with guard.held(discard=True):
            sup.cleanup()
    if args.json:
        print(json.dumps(json.loads((Path(out) / "summary.json").read_text()), indent=2))
    elif not args.quiet:
        print(format_summary_table(summary))
        d = Path(out).resolve()
        names = ["telemetry.csv", "summary.json"] + ([] if args.no_plots else ["plots/"])
        if not args.no_tlogs:
            names += [f"vehicle_{v.id}.tlog" for v in mission.vehicles]
        print("\noutputs: " + ", ".join(str(d / n) + ("/" if n.endswith("/") else "")
                                        for n in names))
        if args.web:
            print(f"replay the map: fleet view {d}")
    return EXIT_OK


# --------------------------------------------------------------------------------------
# argparse wiring
# --------------------------------------------------------------------------------------
def add_subcommands(sub) -> None:
    """Add the ground-station subcommands to ``fleet``'s subparsers; each sets
    ``args.gcs_handler``."""
    p = sub.add_parser("run", help="run a mission across SITL processes over MAVLink",
                       description="Launch one SITL process per vehicle (plus zenoh for a "
                                   "coordinated fleet), drive them over MAVLink, and write "
                                   "the same outputs as 'fleet sim' plus one .tlog per vehicle.")
    p.add_argument("mission", metavar="MISSION.toml")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--speedup", type=_speedup, default=1.0, metavar="K",
                   help="simulation speed over the wall clock (default 1)")
    p.add_argument("--base-port", type=_base_port, default=14560, metavar="P|auto",
                   help="vehicle N listens on P + N (default 14560); 'auto': free ports")
    p.add_argument("--restart", action="store_true",
                   help="restart a vehicle whose process dies or hangs; it rejoins")
    p.add_argument("--duration", type=float, metavar="S", help="override [mission] duration_s")
    p.add_argument("--fault", type=_fault, action="append", metavar="T:ID:kill|freeze|thaw",
                   help="inject a fault at mission time T (repeatable; demonstrations, tests)")
    p.add_argument("--live", action="store_true", help="live table even when not a terminal")
    p.add_argument("--quiet", action="store_true",
                   help="print nothing on success: no events, no table (mission warnings "
                        "and errors still go to stderr)")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.add_argument("--no-plots", action="store_true", help="skip plots/*.png")
    p.add_argument("--no-tlogs", action="store_true", help="skip the .tlog files")
    p.add_argument("--zenoh-open", action="store_true",
                   help="coordination mesh without credentials or access control (any "
                        "local process can hear and publish records; default: members only)")
    p.add_argument("--hosts", metavar="FILE",
                   help="a multi-host fleet: which agent runs which vehicles (TOML, "
                        "docs/multihost.md)")
    add_web_options(p)
    p.set_defaults(gcs_handler=_cmd_run)
    add_agent_subcommand(sub)

    p = sub.add_parser("launch", help="start a fleet of SITL processes and keep it running",
                       description="Start one SITL process per vehicle, print each "
                                   "vehicle's endpoint, and keep them running until Ctrl-C.")
    p.add_argument("mission", metavar="MISSION.toml")
    p.add_argument("--speedup", type=_speedup, default=1.0, metavar="K",
                   help="simulation speed over the wall clock (default 1)")
    p.add_argument("--base-port", type=_base_port, default=14560, metavar="P|auto",
                   help="vehicle N listens on P + N (default 14560); 'auto': free ports")
    p.add_argument("--restart", action="store_true", help="restart a vehicle that exits")
    p.add_argument("--zenoh-open", action="store_true",
                   help="coordination mesh without credentials or access control (any "
                        "local process can hear and publish records; default: members only)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S wall seconds (default: until Ctrl-C)")
    p.add_argument("--hosts", metavar="FILE",
                   help="a multi-host fleet: which agent runs which vehicles (TOML, "
                        "docs/multihost.md)")
    p.set_defaults(gcs_handler=_cmd_launch)

    p = sub.add_parser("status", help="one row per vehicle of a running fleet")
    _add_targets(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(gcs_handler=_cmd_status)

    for name, fn, helptext in (("arm", _cmd_arm, "arm the vehicles"),
                               ("disarm", _cmd_disarm, "disarm the vehicles")):
        p = sub.add_parser(name, help=helptext)
        _add_targets(p)
        p.add_argument("--force", action="store_true", help="force (param2 = 21196)")
        p.set_defaults(gcs_handler=fn)

    p = sub.add_parser("mode", help="set the mode (idle, hold, tt, pf, pt, coordinated, abort)")
    p.add_argument("mode", metavar="MODE")
    _add_targets(p)
    p.set_defaults(gcs_handler=_cmd_mode)

    p = sub.add_parser("start", help="start the mission (MAV_CMD_MISSION_START)")
    _add_targets(p)
    p.set_defaults(gcs_handler=_cmd_start)

    p = sub.add_parser("stop", help="stop: HOLD (and --disarm)")
    _add_targets(p)
    p.add_argument("--disarm", action="store_true",
                   help="disarm after entering HOLD (thrusters off)")
    p.add_argument("--shutdown", action="store_true",
                   help="then end the fleet started by 'fleet launch': its vehicle "
                        "processes stop (a multi-host fleet's through their agents)")
    p.add_argument("--shutdown-timeout", type=float, default=30.0, metavar="S",
                   help="seconds to wait for the launcher to end (default 30)")
    p.set_defaults(gcs_handler=_cmd_stop)

    p = sub.add_parser("upload", help="upload a path (waypoints or loiter) or a mission file")
    _add_targets(p)
    p.add_argument("--waypoints", nargs="+", metavar="X,Y", help="local NED waypoints, m")
    p.add_argument("--loiter", metavar="X,Y,R[,TURNS]",
                   help="circle about (X, Y), radius R m (> 0 clockwise), TURNS (0 forever)")
    p.add_argument("--file", metavar="FILE",
                   help="QGC WPL 110 mission, or a mission TOML with a waypoint/circle path")
    p.add_argument("--speed", type=float, metavar="V", help="DO_CHANGE_SPEED first, m/s")
    p.set_defaults(gcs_handler=_cmd_upload)

    p = sub.add_parser("param", help="get, set or diff parameters")
    psub = p.add_subparsers(dest="param_cmd", metavar="get|set|diff", required=True)
    q = psub.add_parser("get", help="read parameters")
    q.add_argument("names", nargs="+", metavar="NAME")
    _add_targets(q)
    q.set_defaults(gcs_handler=_cmd_param)
    q = psub.add_parser("set", help="set a parameter (confirmed from the echo)")
    q.add_argument("name", metavar="NAME")
    q.add_argument("value", metavar="VALUE")
    _add_targets(q)
    q.set_defaults(gcs_handler=_cmd_param)
    q = psub.add_parser("diff", help="parameters that differ between vehicles (or from a file)")
    _add_targets(q)
    q.add_argument("--file", metavar="F.parm", help="NAME VALUE lines to compare against")
    q.set_defaults(gcs_handler=_cmd_param)

    p = sub.add_parser("watch", help="live view of a running fleet")
    _add_targets(p)
    p.add_argument("--interval", type=float, default=0.5, metavar="S",
                   help="seconds between redraws (default 0.5)")
    p.add_argument("--count", type=int, default=0, metavar="N", help="stop after N redraws")
    add_web_options(p)
    p.set_defaults(gcs_handler=_cmd_watch)

    add_view_subcommand(sub)
