"""Start and stop SITL vehicle processes: every exit path kills every child, by pid.

:class:`FleetLauncher` is a context manager over one ``python -m vehicle_sim`` child per
vehicle (:class:`VehicleProcess`). Guarantees:

- On ``__exit__`` (normal end, an exception, KeyboardInterrupt) every child still running
  gets SIGCONT (a frozen child cannot act on SIGTERM) and SIGTERM, and after ``grace_s``
  SIGKILL; then each is waited for, so none is left as a zombie and every socket it held
  is closed with it. ``stop_all`` is idempotent and also registered with :mod:`atexit`.
- If the launcher's own process dies without unwinding (SIGKILL), each child gets SIGKILL
  from the kernel, a stopped child included: children are started with
  ``PR_SET_PDEATHSIG`` (Linux), set between fork and exec and re-checked against the
  parent's pid (:func:`vehicle_sim.parent_watch.die_with_parent`), and each is told its
  launcher's pid (``AUV_FLEET_PARENT_PID``) so that it also leaves by itself when adopted
  by another parent (:func:`vehicle_sim.parent_watch.watch_parent`). The signal is tied to
  the *thread* that started the child, so start children from a thread that lives as long
  as the fleet (the supervisor starts them from its main thread).
- Children run in their own session (``start_new_session``): a Ctrl-C at the terminal
  reaches the supervisor only, which then disarms and stops the vehicles in order.
- Before starting a vehicle its UDP port is checked free on ``host``: a port in use is a
  :class:`LaunchError` naming the vehicle and the port, and nothing is left running.

Ports: vehicle N gets ``base_port + N`` (the SITL's scheme, 14560 + N by default), or
with ``base_port=None`` a free port picked at start (tests, parallel runs).

Each child's stderr goes to ``log_dir/vehicle_<id>.log`` (by default an owned temporary
directory, :func:`fleet.owner.owned_tempdir`, removed on exit unless a vehicle failed, and
reclaimed by the next launcher when its owner died without removing it), so that a
vehicle that fails to start is reported with its own last words
(:meth:`VehicleProcess.stderr_tail`).
"""
from __future__ import annotations

import atexit
import functools
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

from comms.zenoh_transport import (CoordTransport, FleetCredentials, ZenohMode,
                                   write_fleet_credentials)
from vehicle_sim.fleet_link import fleet_key
from vehicle_sim.parent_watch import PARENT_ENV, die_with_parent
from vehicle_sim.process import free_tcp_port, free_udp_port

from .owner import keep_tempdir, owned_tempdir, reclaim_tempdirs

__all__ = [
    "LaunchError",
    "VehicleProcess",
    "FleetLauncher",
    "port_free",
    "free_udp_port",
    "free_tcp_port",
    "open_rendezvous",
    "members_only",
    "member_args",
    "VEHICLE_ZENOH_LISTEN",
    "replace_arg",
]

_ROOT = Path(__file__).resolve().parent.parent
#: The prefix of a launcher's own temporary log directory.
LOG_DIR_PREFIX = "auv-fleet-logs-"


class LaunchError(RuntimeError):
    """A vehicle could not be started (the message names it and says why)."""

    def __init__(self, vehicle_id: int | None, message: str) -> None:
        self.vehicle_id = vehicle_id
        super().__init__(message if vehicle_id is None else f"vehicle {vehicle_id}: {message}")


def port_free(port: int, host: str = "127.0.0.1", kind: int = socket.SOCK_DGRAM) -> bool:
    """Whether ``host:port`` can be bound now (UDP by default)."""
    s = socket.socket(socket.AF_INET, kind)
    try:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


#: what a coordinated vehicle listens on for zenoh: port 0, the kernel's choice at bind
#: time (peers learn it by gossip). A port picked in advance can be taken meanwhile by
#: one of the fleet's own outgoing TCP connections (a 32-vehicle mesh holds ~500).
VEHICLE_ZENOH_LISTEN = "tcp/127.0.0.1:0"


def open_rendezvous(fleet_name: str, ids: Iterable[int], *, on_record=None,
                    host: str = "127.0.0.1", attempts: int = 5,
                    credentials: FleetCredentials | None = None, port: int | None = None):
    """The fleet's zenoh rendezvous: a :class:`comms.zenoh_transport.CoordTransport`
    listening on a free loopback TCP port, under an id none of ``ids`` uses. Returns
    ``(transport, endpoint)``; a port taken between the pick and the bind is retried
    with another (``attempts`` in all; the last failure is raised).

    With ``credentials`` (:func:`members_only`) the rendezvous is the fleet's zenoh
    router, letting in only sessions with the fleet's credentials and enforcing the
    fleet's access control (each vehicle publishes its own key only; the FRP is the
    router's own); the vehicles then connect as its clients. ``port``: listen on this
    port of ``host`` (a multi-host fleet's agreed router endpoint; one attempt)."""
    own = max(set(range(1, 251)) - set(ids))
    secure = {}
    if credentials is not None:
        secure = {"mode": ZenohMode.ROUTER, "auth_dictionary": credentials.dictionary,
                  "acl": credentials.acl}
    if port is not None:
        attempts = 1
    for k in range(attempts):
        endpoint = f"tcp/{host}:{port if port is not None else free_tcp_port(host)}"
        try:
            return (CoordTransport(fleet_key(fleet_name), own, listen=[endpoint],
                                   on_record=on_record, hear_other_fleets=False, **secure),
                    endpoint)
        except Exception:  # noqa: BLE001 - zenoh's bind error; try another port
            if k == attempts - 1:
                raise
    raise AssertionError("unreachable")


def members_only(directory: str | os.PathLike, fleet_name: str, ids: Iterable[int],
                 agents=None) -> FleetCredentials:
    """Fresh zenoh credentials and access control for a fleet (the default of ``fleet
    run`` and ``fleet launch``; see :func:`comms.zenoh_transport.write_fleet_credentials`),
    in ``directory`` (made 0700; the caller removes it); ``agents``: the launch agents'
    ``{name: ZenohAuth}`` of a multi-host fleet (:mod:`fleet.agent`)."""
    return write_fleet_credentials(str(directory), fleet_key(fleet_name), ids, agents)


def member_args(endpoint: str, credentials: FleetCredentials | None, vid: int) -> list[str]:
    """A fleet member's zenoh options: a client of the fleet's router with its own
    credentials file, or (an open fleet, ``credentials`` None) a peer of the mesh."""
    if credentials is None:
        return ["--zenoh-connect", endpoint, "--zenoh-listen", VEHICLE_ZENOH_LISTEN]
    return ["--zenoh-connect", endpoint, "--zenoh-credentials", credentials.vehicle_files[vid]]


def replace_arg(argv: list[str], flag: str, value: str) -> list[str]:
    """``argv`` with ``flag``'s value set to ``value`` (appended when absent): a
    restarted vehicle's command line (its restart mission, its mission time)."""
    out = list(argv)
    if flag in out:
        out[out.index(flag) + 1] = value
    else:
        out += [flag, value]
    return out


class Freezable:
    """``freeze``/``thaw`` over a ``signal(sig) -> bool`` and a ``frozen`` flag (a local
    :class:`VehicleProcess` or an agent's :class:`fleet.agent.RemoteVehicle`)."""

    frozen: bool

    def signal(self, sig: int) -> bool:  # pragma: no cover - each class has its own
        raise NotImplementedError

    def freeze(self) -> bool:
        """SIGSTOP: the process stops answering (a hung vehicle)."""
        ok = self.signal(signal.SIGSTOP)
        self.frozen = self.frozen or ok
        return ok

    def thaw(self) -> bool:
        """SIGCONT to a frozen process."""
        ok = self.signal(signal.SIGCONT)
        if ok:
            self.frozen = False
        return ok


@dataclass
class VehicleProcess(Freezable):
    """One SITL child.

    Attributes
    ----------
    vehicle_id, port : int
    argv : list of str
        The full command line.
    proc : subprocess.Popen or None
    log_path : Path
        Its stderr.
    started_wall : float
        ``time.monotonic()`` at the last start.
    starts : int
        How many times it was started (restarts + 1).
    frozen : bool
        Stopped with SIGSTOP (:meth:`freeze`).
    """

    vehicle_id: int
    port: int
    argv: list
    log_path: Path
    proc: subprocess.Popen | None = None
    started_wall: float = 0.0
    starts: int = 0
    frozen: bool = False

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    @property
    def endpoint(self) -> str:
        return f"udpin:127.0.0.1:{self.port}"

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def start(self, env: dict | None = None) -> None:
        if self.alive():
            raise LaunchError(self.vehicle_id, f"already running (pid {self.pid})")
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "ab") as err:
            self.proc = subprocess.Popen(
                self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                cwd=str(_ROOT), env=env, start_new_session=True,
                preexec_fn=functools.partial(die_with_parent, os.getpid()), close_fds=True)
        self.started_wall = time.monotonic()
        self.starts += 1
        self.frozen = False

    def signal(self, sig: int) -> bool:
        """Send ``sig`` to the child by pid (False when it is gone)."""
        if not self.alive():
            return False
        try:
            os.kill(self.proc.pid, sig)
            return True
        except ProcessLookupError:
            return False

    def stop(self, grace_s: float = 3.0) -> int | None:
        """SIGCONT + SIGTERM, SIGKILL after ``grace_s``; waits; returns the exit status."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGTERM)
            try:
                p.wait(grace_s)
            except subprocess.TimeoutExpired:
                self.kill()
        return p.poll()

    def kill(self) -> int | None:
        """SIGKILL and wait."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            try:
                os.kill(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        p.wait()
        self.frozen = False
        return p.returncode

    def stderr_tail(self, lines: int = 8) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.strip().splitlines()[-lines:])


class FleetLauncher:
    """One SITL process per vehicle (a context manager; see the module docstring).

    Parameters
    ----------
    mission_file : path
        Passed to each vehicle as ``--mission``.
    vehicle_ids : iterable of int
    speedup : float
        ``--speedup`` (K; 1 = real time).
    base_port : int or None
        Vehicle N listens on ``base_port + N``; None: a free port each.
    host : str
        Where the vehicles listen (loopback).
    extra_args : callable ``(vehicle_id) -> list of str``, optional
        More ``auv-sitl`` arguments per vehicle (``--gcs``, zenoh endpoints, ...).
    log_dir : path, optional
        Where the children's stderr goes (default: a temporary directory, removed on exit
        unless a child failed).
    grace_s : float
        SIGTERM to SIGKILL delay.
    python : str
        Interpreter for the children.
    module : str
        The vehicle program, run as ``python -m MODULE`` (``vehicle_sim``: ``auv-sitl``,
        a fleet member when its extra arguments include ``--zenoh-connect``).
    """

    def __init__(self, mission_file: str | os.PathLike, vehicle_ids: Iterable[int], *,
                 speedup: float = 1.0, base_port: int | None = 14560, host: str = "127.0.0.1",
                 extra_args: Callable[[int], Sequence[str]] | None = None,
                 log_dir: str | os.PathLike | None = None, grace_s: float = 3.0,
                 python: str = sys.executable, module: str = "vehicle_sim") -> None:
        self.mission_file = str(Path(mission_file).resolve())
        self.ids = list(vehicle_ids)
        if len(set(self.ids)) != len(self.ids):
            raise ValueError(f"vehicle ids {self.ids}: duplicates")
        for vid in self.ids:
            if isinstance(vid, bool) or not isinstance(vid, int) or not 1 <= vid <= 250:
                raise ValueError(f"vehicle id {vid!r}: expected an integer in 1..250")
        if not (isinstance(speedup, (int, float)) and speedup >= 0):
            raise ValueError(f"speedup: expected a number >= 0, got {speedup!r}")
        self.speedup = float(speedup)
        self.base_port = base_port
        self.host = host
        self.extra_args = extra_args
        self.grace_s = grace_s
        self.python = python
        self.module = module
        self._own_log_dir = log_dir is None
        if log_dir is None:
            reclaim_tempdirs(LOG_DIR_PREFIX)        # what a killed launcher left
        self.log_dir = Path(log_dir) if log_dir is not None else owned_tempdir(LOG_DIR_PREFIX)
        self.vehicles: dict[int, VehicleProcess] = {}
        self._lock = threading.Lock()
        self._stopped = False
        self._failed = False
        env = dict(os.environ)
        env["PYTHONPATH"] = str(_ROOT) + (os.pathsep + env["PYTHONPATH"]
                                          if env.get("PYTHONPATH") else "")
        env.setdefault("PYTHONUNBUFFERED", "1")
        env[PARENT_ENV] = str(os.getpid())
        self._env = env
        self._reported: set[tuple[int, int]] = set()

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "FleetLauncher":
        atexit.register(self.stop_all)
        try:
            self.start_all()
        except BaseException:
            self.stop_all()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()
        atexit.unregister(self.stop_all)

    def port_of(self, vid: int) -> int:
        v = self.vehicles.get(vid)
        if v is not None:
            return v.port
        if self.base_port is None:
            # a free port no other vehicle of this launcher holds (the kernel may hand the
            # same ephemeral port out twice once it is released)
            taken = {v.port for v in self.vehicles.values()}
            for _ in range(64):
                port = free_udp_port(self.host)
                if port not in taken:
                    return port
            raise LaunchError(vid, "no free UDP port found on " + self.host)
        return self.base_port + vid

    def argv(self, vid: int, port: int) -> list[str]:
        args = [self.python, "-m", self.module, "--id", str(vid), "--mission",
                self.mission_file, "--mavlink", f"udpin:{self.host}:{port}",
                "--speedup", repr(self.speedup)]
        if self.extra_args is not None:
            args.extend(str(a) for a in self.extra_args(vid))
        return args

    def start_all(self) -> None:
        """Start every vehicle (LaunchError naming the first that cannot start)."""
        for vid in self.ids:
            self.start(vid)

    def start(self, vid: int) -> VehicleProcess:
        """Start (or restart, same port) one vehicle."""
        with self._lock:
            if self._stopped:
                raise LaunchError(vid, "the launcher has been stopped")
            v = self.vehicles.get(vid)
            port = v.port if v is not None else self.port_of(vid)
            if not port_free(port, self.host):
                self._failed = True
                raise LaunchError(vid, f"UDP port {self.host}:{port} is in use (another "
                                       "vehicle or ground station?); choose another "
                                       "--base-port")
            if v is None:
                v = VehicleProcess(vid, port, self.argv(vid, port),
                                   self.log_dir / f"vehicle_{vid}.log")
                self.vehicles[vid] = v
            try:
                v.start(self._env)
            except OSError as exc:
                self._failed = True
                raise LaunchError(vid, f"cannot start {v.argv[0]}: {exc}") from None
            return v

    def restart(self, vid: int) -> VehicleProcess:
        """Kill a vehicle's process (if still there) and start it again on its port."""
        v = self.vehicles[vid]
        v.kill()
        deadline = time.monotonic() + 2.0
        while not port_free(v.port, self.host) and time.monotonic() < deadline:
            threading.Event().wait(0.02)
        return self.start(vid)

    def exited(self) -> list[tuple[int, int]]:
        """Vehicles whose process has ended since last asked: ``[(id, returncode)]``."""
        out = []
        for vid, v in list(self.vehicles.items()):
            rc = v.returncode
            if rc is not None and (vid, v.starts) not in self._reported:
                self._reported.add((vid, v.starts))
                out.append((vid, rc))
        return out

    def alive_ids(self) -> list[int]:
        return [vid for vid, v in self.vehicles.items() if v.alive()]

    def pids(self) -> dict[int, int]:
        return {vid: v.pid for vid, v in self.vehicles.items() if v.pid is not None}

    def endpoints(self) -> dict[int, tuple[str, int]]:
        return {vid: (self.host, v.port) for vid, v in self.vehicles.items()}

    def stop_all(self) -> dict[int, int | None]:
        """Stop every child (idempotent): SIGCONT+SIGTERM to all, SIGKILL after the grace
        period, wait for each. Returns ``{id: exit status}``."""
        with self._lock:
            self._stopped = True
            procs = list(self.vehicles.values())
        for v in procs:
            if v.alive():
                v.signal(signal.SIGCONT)
                v.signal(signal.SIGTERM)
        deadline = time.monotonic() + self.grace_s
        out: dict[int, int | None] = {}
        for v in procs:
            if v.proc is None:
                continue
            try:
                v.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            if v.proc.poll() is None:
                v.kill()
            else:
                v.proc.wait()
            out[v.vehicle_id] = v.proc.returncode
        if self._own_log_dir:
            if self._failed:
                keep_tempdir(self.log_dir)
            else:
                shutil.rmtree(self.log_dir, ignore_errors=True)
        return out

    def keep_logs(self) -> None:
        """Do not remove the temporary log directory on exit (a vehicle failed)."""
        self._failed = True
        if self._own_log_dir:
            keep_tempdir(self.log_dir)
