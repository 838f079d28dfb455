"""A fleet across hosts: ``fleet agent`` on each vehicle host, driven by the supervisor.

One agent runs per host (``fleet agent --name NAME --fleet MISSION-NAME --connect
tcp/ROUTER:PORT --credentials FILE --bind ADDR``). It connects to the fleet's zenoh
router (the supervisor's own session in ROUTER mode, :func:`fleet.launcher.open_rendezvous`)
as a client with its own credentials and listens on ``fleet/<fleet>/agent/<name>/req``
(:func:`comms.zenoh_transport.agent_keys`); the access control lets it subscribe to that
key and publish on ``.../rep`` only. Requests and answers are JSON objects:

``{"op": "launch", "seq", "mission" (the TOML text), "mission_name", "ids", "speedup",
"gcs" ("udpout:HOST:PORT", where the vehicles push MAVLink, or null: the ground stations
reach each vehicle at its own address, ``fleet launch``), "router" (zenoh endpoint),
"credentials" ({id: "USER:PASSWORD"} or null), "signing_key" (64 hex digits or null)}``
    Start those vehicles here (:class:`fleet.launcher.FleetLauncher`, MAVLink ``udpin``
    on ``--bind``, free ports); answer ``{"op": "launched", "seq", "host", "endpoints":
    {id: port}, "pids": {id: pid}}`` or ``{"op": "error", "seq", "message"}``. A repeated
    launch (the supervisor resends until answered) gets the same answer.
``{"op": "heartbeat", "seq"}``
    Answer ``{"op": "status", "seq", "alive": [ids], "exited": {id: [status, last line,
    starts]}}`` (``starts``: which start of the vehicle's process exited, 1 = the first).
``{"op": "restart", "seq", "id", "mission" (TOML text or null), "mission_time" (s or
null)}``
    Kill the vehicle's process if it is still there and start it again on the same
    port (:meth:`fleet.launcher.FleetLauncher.restart`), from that mission (written to a
    file of its own) and at that mission time when given, else with its last command
    line; answer ``{"op": "restarted", "seq", "id", "pid", "starts"}`` (a repeated
    request of the same ``seq`` gets the same answer, nothing restarted twice) or
    ``{"op": "error", "seq", "message"}``. Whether and when to restart is the
    supervisor's: its restart policy and limits are those of a local fleet.
``{"op": "signal", "id", "sig"}``
    Send a signal to one vehicle's process, by pid (the supervisor's injected faults).
``{"op": "stop", "seq"}``
    Stop every vehicle (SIGTERM, SIGKILL after the grace period), answer ``{"op":
    "stopped", "seq", "returncodes"}`` and exit 0.

The agent also stops its vehicles and exits (status 3) when the supervisor is gone: no
request for ``--supervisor-timeout`` wall seconds (5 by default; the supervisor sends a
heartbeat request every 0.5 s) after the launch. Credentials it is handed are written to
files of its own (0600, in a temporary directory removed on exit).

The supervisor side is :class:`RemoteFleet`: the interface of
:class:`fleet.launcher.FleetLauncher` that :class:`fleet.supervisor.Supervisor` uses, over
the agents. Which vehicle runs where is the hosts file (:func:`read_hosts`, ``fleet run
--hosts FILE``; docs/multihost.md).
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import queue
import secrets
import shutil
import signal
import sys
import tempfile
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import zenoh

from comms.zenoh_transport import (ZenohAuth, ZenohMode, agent_keys, agent_user,
                                   make_config)
from vehicle_sim.fleet_link import fleet_key

from .launcher import FleetLauncher, Freezable, LaunchError, replace_arg

__all__ = ["HostPlan", "read_hosts", "make_agent_credentials", "read_agent_credentials",
           "RemoteFleet", "RemoteVehicle", "run_agent", "add_agent_subcommand",
           "HEARTBEAT_S", "SUPERVISOR_TIMEOUT_S", "EXIT_SUPERVISOR_GONE"]

#: The supervisor's heartbeat request period to each agent, wall s.
HEARTBEAT_S = 0.5
#: An agent without a request for this long (wall s) stops its vehicles and exits.
SUPERVISOR_TIMEOUT_S = 5.0
#: The agent's exit status when it stopped its vehicles because the supervisor went silent.
EXIT_SUPERVISOR_GONE = 3


# --------------------------------------------------------------------------------------
# The hosts file and the agents' credentials
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HostPlan:
    """Where a multi-host fleet runs (``fleet run --hosts FILE``).

    Attributes
    ----------
    address : str
        The supervisor's address that every host reaches (router and ground station).
    router_port : int
        The router's TCP port on ``address`` (the agents' ``--connect``).
    agents : {name: [vehicle ids]}
    credentials : Path
        Directory of the agents' credentials files (``agent-<name>.cred``).
    signing : bool
        MAVLink 2 signing (on by default; the key is made per run and handed out in the
        launch requests).
    """

    address: str
    router_port: int
    agents: Mapping[str, list]
    credentials: Path
    signing: bool = True

    @property
    def router(self) -> str:
        return f"tcp/{self.address}:{self.router_port}"

    def host_of(self) -> dict[int, str]:
        return {vid: name for name, ids in self.agents.items() for vid in ids}


def read_hosts(path: str | os.PathLike, ids) -> HostPlan:
    """Read a hosts file (TOML)::

        supervisor = "10.77.1.1"     # address of the supervisor the hosts reach
        router_port = 7447           # its zenoh router's port
        credentials = "agents"       # agent-<name>.cred files (relative to this file)
        signing = true               # MAVLink 2 signing (default true)
        [agents]
        agent-a = [1, 2, 3, 4]
        agent-b = [5, 6, 7, 8]

    Every vehicle id of the mission (``ids``) must be on exactly one agent. ValueError
    naming the file, the key and what was expected."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"hosts file {p}: {exc}") from None

    def need(key, kind, what):
        v = data.get(key)
        if not isinstance(v, kind) or isinstance(v, bool) and kind is not bool:
            raise ValueError(f"hosts file {p}: {key}: expected {what}, got {v!r}")
        return v
    unknown = set(data) - {"supervisor", "router_port", "credentials", "signing", "agents"}
    if unknown:
        raise ValueError(f"hosts file {p}: unknown key(s) {sorted(unknown)}")
    address = need("supervisor", str, "the supervisor's address, e.g. \"10.77.1.1\"")
    port = need("router_port", int, "a TCP port 1..65535")
    if not 0 < port < 65536:
        raise ValueError(f"hosts file {p}: router_port: expected a TCP port 1..65535, got {port}")
    cred = Path(need("credentials", str, "a directory of agent-<name>.cred files"))
    if not cred.is_absolute():
        cred = p.resolve().parent / cred
    signing = data.get("signing", True)
    if not isinstance(signing, bool):
        raise ValueError(f"hosts file {p}: signing: expected true or false, got {signing!r}")
    agents = need("agents", dict, "a table of agent-name = [vehicle ids]")
    seen: dict[int, str] = {}
    for name, vids in agents.items():
        try:
            agent_user(name)
        except ValueError as exc:
            raise ValueError(f"hosts file {p}: agents: {exc}") from None
        if not isinstance(vids, list) or not all(isinstance(v, int) and not isinstance(v, bool)
                                                 for v in vids):
            raise ValueError(f"hosts file {p}: agents.{name}: expected a list of vehicle ids")
        for v in vids:
            if v in seen:
                raise ValueError(f"hosts file {p}: vehicle {v} is on {seen[v]} and {name}")
            seen[v] = name
    ids = list(ids)
    missing = [v for v in ids if v not in seen]
    extra = sorted(set(seen) - set(ids))
    if missing or extra:
        raise ValueError(f"hosts file {p}: agents: vehicles {missing} of the mission are on "
                         f"no agent" if missing else
                         f"hosts file {p}: agents: vehicles {extra} are not in the mission")
    agents = {n: list(v) for n, v in agents.items() if v}
    return HostPlan(address, port, agents, cred, signing)


def _cred_path(directory: str | os.PathLike, name: str) -> Path:
    return Path(directory) / f"{agent_user(name)}.cred"


def make_agent_credentials(directory: str | os.PathLike, names) -> dict[str, Path]:
    """Fresh credentials for the agents ``names`` (``agent-<name>.cred``, 0600, in
    ``directory``, made 0700); an existing file is kept. Copy each to its host."""
    os.makedirs(directory, mode=0o700, exist_ok=True)
    out = {}
    for name in names:
        path = _cred_path(directory, name)
        if not path.exists():
            ZenohAuth(agent_user(name), secrets.token_urlsafe(32)).write(str(path))
        out[name] = path
    return out


def read_agent_credentials(directory: str | os.PathLike, names) -> dict[str, ZenohAuth]:
    """The agents' credentials (ValueError naming a missing or bad file)."""
    return {name: ZenohAuth.read(str(_cred_path(directory, name))) for name in names}


# --------------------------------------------------------------------------------------
# The agent
# --------------------------------------------------------------------------------------
def _write_secret(path: Path, text: str) -> str:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(text + "\n")
    return str(path)


class _Agent:
    def __init__(self, args: argparse.Namespace, out: Callable[..., None]) -> None:
        self.args = args
        self.out = out
        self.req_key, self.rep_key = agent_keys(fleet_key(args.fleet), args.name)
        self.requests: queue.Queue = queue.Queue()
        self.launcher: FleetLauncher | None = None
        self.launched: dict | None = None
        self.last_request: float | None = None
        self.reported: dict[int, list] = {}
        self.restarted: dict[object, dict] = {}     # seq -> answer (a resent request)
        self.tmp = Path(tempfile.mkdtemp(prefix=f"fleet-agent-{args.name}-"))
        os.chmod(self.tmp, 0o700)

    def _on_sample(self, sample) -> None:
        try:
            self.requests.put(json.loads(sample.payload.to_bytes()))
        except (ValueError, UnicodeDecodeError):
            pass

    def _launch(self, req: dict) -> dict:
        if self.launched is not None:
            return dict(self.launched, seq=req.get("seq"))
        mfile = self.tmp / str(Path(str(req.get("mission_name") or "mission.toml")).name)
        mfile.write_text(req["mission"])
        ids = [int(v) for v in req["ids"]]
        creds = {int(k): _write_secret(self.tmp / f"zenoh-v{k}.cred", v)
                 for k, v in (req.get("credentials") or {}).items()}
        key = (_write_secret(self.tmp / "signing.key", req["signing_key"])
               if req.get("signing_key") else None)
        router = req.get("router")

        def extra(vid: int) -> list[str]:
            a = ["--gcs", req["gcs"]] if req.get("gcs") else []
            if router is not None and req.get("coordinated"):
                a += ["--zenoh-connect", router]
                if vid in creds:
                    a += ["--zenoh-credentials", creds[vid]]
            if key is not None:
                a += ["--signing-key", key]
            return a
        fl = FleetLauncher(mfile, ids, speedup=float(req["speedup"]), base_port=None,
                           host=self.args.bind, extra_args=extra,
                           log_dir=self.tmp / "logs")
        fl.__enter__()          # starts every vehicle (stops them all on a failure)
        self.launcher = fl
        self.launched = {"op": "launched", "host": self.args.bind,
                         "endpoints": {str(v): p for v, (_, p) in fl.endpoints().items()},
                         "pids": {str(v): pid for v, pid in fl.pids().items()}}
        self.out(event="launched", ids=ids, pids=fl.pids())
        return dict(self.launched, seq=req.get("seq"))

    def _status(self, req: dict) -> dict:
        fl = self.launcher
        if fl is not None:
            for vid, rc in fl.exited():
                v = fl.vehicles[vid]
                self.reported[vid] = [rc, v.stderr_tail(1), v.starts]
        return {"op": "status", "seq": req.get("seq"),
                "alive": fl.alive_ids() if fl is not None else [],
                "exited": {str(k): v for k, v in self.reported.items()}}

    def _restart(self, req: dict) -> dict:
        seq = req.get("seq")
        if seq in self.restarted:
            return self.restarted[seq]
        fl = self.launcher
        vid = int(req["id"])
        if fl is None or vid not in fl.vehicles:
            raise ValueError(f"vehicle {vid} is not one of this agent's")
        v = fl.vehicles[vid]
        if req.get("mission"):
            mfile = self.tmp / f"restart_{vid}_{v.starts + 1}.toml"
            mfile.write_text(req["mission"])
            v.argv = replace_arg(v.argv, "--mission", str(mfile))
        if req.get("mission_time") is not None:
            v.argv = replace_arg(v.argv, "--mission-time", repr(float(req["mission_time"])))
        fl.restart(vid)
        self.reported.pop(vid, None)
        rep = {"op": "restarted", "seq": seq, "id": vid, "pid": v.pid, "starts": v.starts}
        self.restarted[seq] = rep
        self.out(event="restarted", id=vid, pid=v.pid, starts=v.starts)
        return rep

    def _stop(self) -> dict:
        rcs = self.launcher.stop_all() if self.launcher is not None else {}
        return {str(k): v for k, v in rcs.items()}

    def run(self) -> int:
        a = self.args
        stop = threading.Event()
        why = ["signal"]

        def on_signal(signum, frame):
            why[0] = signal.Signals(signum).name
            stop.set()
        auth = ZenohAuth.read(a.credentials)
        # a client with connect retry: open blocks until the router lets it in
        session = zenoh.open(make_config(ZenohMode.CLIENT, connect=[a.connect], auth=auth))
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        try:
            pub = session.declare_publisher(self.rep_key)
            sub = session.declare_subscriber(self.req_key, self._on_sample)
            self.out(event="ready", name=a.name, key=self.req_key)
            rc = 0
            while not stop.is_set():
                try:
                    req = self.requests.get(timeout=0.1)
                except queue.Empty:
                    req = None
                now = time.monotonic()
                if req is None:
                    if (self.last_request is not None
                            and now - self.last_request > a.supervisor_timeout):
                        why[0] = f"no request for {now - self.last_request:.1f} s"
                        rc = EXIT_SUPERVISOR_GONE
                        break
                    continue
                self.last_request = now
                op = req.get("op")
                try:
                    if op == "launch":
                        rep = self._launch(req)
                    elif op == "heartbeat":
                        rep = self._status(req)
                    elif op == "restart":
                        rep = self._restart(req)
                    elif op == "signal":
                        v = self.launcher.vehicles.get(int(req["id"])) if self.launcher else None
                        if v is not None:
                            v.signal(int(req["sig"]))
                        continue
                    elif op == "stop":
                        rep = {"op": "stopped", "seq": req.get("seq"),
                               "returncodes": self._stop()}
                        pub.put(json.dumps(rep))
                        why[0] = "stop request"
                        break
                    else:
                        continue
                except (LaunchError, KeyError, ValueError, TypeError, OSError) as exc:
                    rep = {"op": "error", "seq": req.get("seq"), "message": str(exc)}
                pub.put(json.dumps(rep))
            rcs = self._stop()
            self.out(event="stopped", why=why[0], returncodes=rcs)
            sub.undeclare()
            pub.undeclare()
            return rc
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            if self.launcher is not None:
                self.launcher.stop_all()
            try:
                session.close()
            except zenoh.ZError as exc:     # the router's link dead: close times out
                print(f"fleet agent: zenoh close: {exc}", file=sys.stderr)
            shutil.rmtree(self.tmp, ignore_errors=True)


def run_agent(args: argparse.Namespace) -> int:
    """``fleet agent`` (see the module docstring)."""
    lock = threading.Lock()

    def out(**obj):
        with lock:
            sys.stdout.write(json.dumps(obj, separators=(",", ":")) + "\n")
            sys.stdout.flush()
    if args.make_credentials:
        if not args.name:
            print("fleet agent: --make-credentials DIR needs --name NAME (repeatable)",
                  file=sys.stderr)
            return 2
        try:
            paths = make_agent_credentials(args.make_credentials, args.name)
        except (OSError, ValueError) as exc:
            print(f"fleet agent: {exc}", file=sys.stderr)
            return 2
        for name, path in paths.items():
            print(f"{name}: {path}")
        return 0
    missing = [f for f in ("fleet", "connect", "credentials", "bind")
               if getattr(args, f) is None]
    if missing or not args.name or len(args.name) != 1:
        print("fleet agent: needs --name NAME (once), --fleet, --connect, --credentials "
              "and --bind" + (f" (missing: {', '.join('--' + m for m in missing)})"
                              if missing else ""), file=sys.stderr)
        return 2
    args.name = args.name[0]
    try:
        agent = _Agent(args, out)
    except ValueError as exc:
        print(f"fleet agent: {exc}", file=sys.stderr)
        return 2
    try:
        return agent.run()
    except ValueError as exc:
        print(f"fleet agent: {exc}", file=sys.stderr)
        return 2


def add_agent_subcommand(sub) -> None:
    """``fleet agent`` (sets ``args.gcs_handler``)."""
    p = sub.add_parser("agent", help="run a multi-host fleet's vehicles on this host",
                       description="Start and stop the vehicles the supervisor of a "
                                   "multi-host fleet assigns to this host (docs/multihost.md).")
    p.add_argument("--name", action="append", metavar="NAME",
                   help="this agent's name (as in the hosts file)")
    p.add_argument("--fleet", metavar="MISSION-NAME", help="the mission's [mission] name")
    p.add_argument("--connect", metavar="tcp/HOST:PORT", help="the fleet's zenoh router")
    p.add_argument("--credentials", metavar="FILE", help="this agent's USER:PASSWORD file")
    p.add_argument("--bind", metavar="ADDR",
                   help="this host's address the supervisor reaches (vehicles' MAVLink)")
    p.add_argument("--supervisor-timeout", type=float, default=SUPERVISOR_TIMEOUT_S,
                   metavar="S", help="stop the vehicles and exit after S s without a "
                                     "request (default 5)")
    p.add_argument("--make-credentials", metavar="DIR",
                   help="write agent-<NAME>.cred for each --name into DIR and exit")
    p.set_defaults(gcs_handler=run_agent)


# --------------------------------------------------------------------------------------
# The supervisor's side
# --------------------------------------------------------------------------------------
@dataclass
class RemoteVehicle(Freezable):
    """A vehicle started by an agent (what the supervisor reads of a VehicleProcess).

    ``argv`` holds the command-line changes for its next start that the supervisor sets
    for a restart (``--mission FILE`` on the supervisor's host, ``--mission-time T``, as
    on a local :class:`fleet.launcher.VehicleProcess`'s full command line):
    :meth:`RemoteFleet.restart` carries them to the agent (the mission as its text).
    ``starts`` counts the starts of its process (restarts + 1)."""

    vehicle_id: int
    agent: str
    host: str = ""
    port: int = 0
    pid: int | None = None
    returncode: int | None = None
    last_words: str = ""
    gone: bool = False
    frozen: bool = False
    starts: int = 0
    argv: list = field(default_factory=list)
    fleet: "RemoteFleet | None" = field(default=None, repr=False)

    def alive(self) -> bool:
        return self.pid is not None and self.returncode is None and not self.gone

    def signal(self, sig: int) -> bool:
        if self.fleet is None or not self.alive():
            return False
        self.fleet._send(self.agent, {"op": "signal", "id": self.vehicle_id, "sig": int(sig)})
        return True

    def stderr_tail(self, lines: int = 8) -> str:
        return self.last_words


class RemoteFleet:
    """The vehicles of a multi-host fleet, through their agents (the part of
    :class:`fleet.launcher.FleetLauncher`'s interface the supervisor uses).

    ``__enter__`` sends each agent its launch request (again every second until it
    answers, for ``launch_timeout_s``) and waits for every answer; a heartbeat request
    goes to each agent every :data:`HEARTBEAT_S`; an agent silent for ``agent_timeout_s``
    is reported lost (:meth:`drain_events`) and its vehicles are taken as gone.
    :meth:`stop_all` sends the stop requests and waits for the answers."""

    def __init__(self, session: zenoh.Session, fleet: str, plan: HostPlan,
                 mission_file: str | os.PathLike, *, speedup: float, gcs: str,
                 coordinated: bool, vehicle_credentials: Mapping[int, ZenohAuth] | None,
                 signing_key: bytes | None, launch_timeout_s: float = 60.0,
                 agent_timeout_s: float = 3.0, grace_s: float = 3.0,
                 cancel: threading.Event | None = None) -> None:
        self.session = session
        self.fleet = fleet
        self.plan = plan
        self.mission_file = Path(mission_file)
        self.speedup = speedup
        self.gcs = gcs
        self.coordinated = coordinated
        self.credentials = vehicle_credentials
        self.signing_key = signing_key
        self.launch_timeout_s = launch_timeout_s
        self.agent_timeout_s = agent_timeout_s
        self.grace_s = grace_s
        self.cancel = cancel        # set: stop waiting for the agents' launch answers
        self.vehicles = {vid: RemoteVehicle(vid, name, fleet=self)
                         for name, ids in plan.agents.items() for vid in ids}
        self._lock = threading.Lock()
        self._replies: dict[str, list] = {n: [] for n in plan.agents}
        self._heard: dict[str, float] = {}
        self._lost: set[str] = set()
        self._launched: set[str] = set()
        self._events: list[tuple[str, int | None, str]] = []
        self._reported: set[int] = set()
        self._seq = itertools.count(1)
        self._pubs = {}
        self._subs: list = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._stopped = False

    # ---------------------------------------------------------------- messages
    def _send(self, name: str, obj: dict) -> None:
        pub = self._pubs.get(name)
        if pub is not None:
            pub.put(json.dumps(obj))

    def _on_reply(self, sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) != 5 or parts[4] != "rep" or parts[3] not in self._replies:
            return
        try:
            rep = json.loads(sample.payload.to_bytes())
        except (ValueError, UnicodeDecodeError):
            return
        name = parts[3]
        now = time.monotonic()
        with self._lock:
            self._heard[name] = now
            if name in self._lost:
                self._lost.discard(name)
                self._events.append(("agent-regained", None, f"agent {name} heard again"))
            if rep.get("op") != "status":
                self._replies[name].append(rep)
            else:
                for k, (rc, tail, *starts) in (rep.get("exited") or {}).items():
                    v = self.vehicles.get(int(k))
                    # an exit of an earlier start (an answer sent before a restart) is old
                    if v is not None and v.returncode is None and \
                            (starts[0] if starts else 1) >= v.starts:
                        v.returncode, v.last_words = rc, tail or ""

    def _wait_reply(self, name: str, op: set, seq: int, timeout: float) -> dict | None:
        deadline = time.monotonic() + timeout
        ev = threading.Event()
        while time.monotonic() < deadline:
            with self._lock:
                for rep in self._replies[name]:
                    if rep.get("seq") == seq and rep.get("op") in op:
                        return rep
            ev.wait(0.02)
        return None

    def _launch_request(self, name: str) -> dict:
        ids = self.plan.agents[name]
        return {"op": "launch", "mission": self.mission_file.read_text(),
                "mission_name": self.mission_file.name, "ids": ids,
                "speedup": self.speedup, "gcs": self.gcs, "router": self.plan.router,
                "coordinated": self.coordinated,
                "credentials": ({str(v): f"{self.credentials[v].user}:"
                                         f"{self.credentials[v].password}" for v in ids}
                                if self.credentials else None),
                "signing_key": self.signing_key.hex() if self.signing_key else None}

    # ---------------------------------------------------------------- lifecycle
    def __enter__(self) -> "RemoteFleet":
        try:
            self.start_all()
        except BaseException:
            self.stop_all()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()

    def start_all(self) -> None:
        s = self.session
        self._subs = []
        for name in self.plan.agents:
            # one subscription per agent: the ACL lets an agent see its own keys only
            # (a wildcard subscription's declaration would be refused on its link)
            req, rep = agent_keys(self.fleet, name)
            self._pubs[name] = s.declare_publisher(req)
            self._subs.append(s.declare_subscriber(rep, self._on_reply))
        # heartbeats from now on: an agent that answered its launch must not time out
        # while another one is still starting its vehicles
        self._thread = threading.Thread(target=self._beat, name="fleet-agents", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + self.launch_timeout_s
        waiting = {}
        for name in self.plan.agents:
            seq = next(self._seq)
            waiting[name] = (seq, dict(self._launch_request(name), seq=seq))
        while waiting:
            if self.cancel is not None and self.cancel.is_set():
                raise LaunchError(None, "interrupted while waiting for agent(s) "
                                        + ", ".join(sorted(waiting)))
            if time.monotonic() > deadline:
                raise LaunchError(None, f"agent(s) {', '.join(sorted(waiting))} did not "
                                        f"answer the launch request within "
                                        f"{self.launch_timeout_s:.0f} s (started? "
                                        f"connected to {self.plan.router}?)")
            for name, (seq, req) in list(waiting.items()):
                self._send(name, req)
                rep = self._wait_reply(name, {"launched", "error"}, seq,
                                       1.0 / max(1, len(waiting)))
                if rep is None:
                    continue
                del waiting[name]
                if rep["op"] == "error":
                    raise LaunchError(None, f"agent {name}: {rep.get('message')}")
                for k, port in rep["endpoints"].items():
                    v = self.vehicles[int(k)]
                    v.host, v.port = rep["host"], int(port)
                    v.pid = int(rep["pids"][k])
                    v.starts = 1
                with self._lock:
                    self._heard[name] = time.monotonic()
                    self._launched.add(name)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            now = time.monotonic()
            for name in self.plan.agents:
                self._send(name, {"op": "heartbeat", "seq": next(self._seq)})
                with self._lock:
                    if name not in self._launched:
                        continue
                    heard = self._heard.get(name, now)
                    if name not in self._lost and now - heard > self.agent_timeout_s:
                        self._lost.add(name)
                        self._events.append((
                            "agent-lost", None,
                            f"agent {name} LOST: no answer for {now - heard:.1f} s; its "
                            f"vehicles {self.plan.agents[name]} are taken as gone"))
                        for vid in self.plan.agents[name]:
                            self.vehicles[vid].gone = True

    def drain_events(self) -> list[tuple[str, int | None, str]]:
        with self._lock:
            ev, self._events = self._events, []
        return ev

    def lost_agents(self) -> list[str]:
        with self._lock:
            return sorted(self._lost)

    def exited(self) -> list[tuple[int, int]]:
        """Vehicles whose process has ended since last asked: ``[(id, returncode)]``."""
        out = []
        with self._lock:
            for vid, v in self.vehicles.items():
                if v.returncode is not None and (vid, v.starts) not in self._reported:
                    self._reported.add((vid, v.starts))
                    out.append((vid, v.returncode))
        return out

    def alive_ids(self) -> list[int]:
        return [vid for vid, v in self.vehicles.items() if v.alive()]

    def pids(self) -> dict[int, int]:
        return {vid: v.pid for vid, v in self.vehicles.items() if v.pid is not None}

    def endpoints(self) -> dict[int, tuple[str, int]]:
        return {vid: (v.host, v.port) for vid, v in self.vehicles.items() if v.pid is not None}

    def restart(self, vid: int, timeout_s: float = 20.0) -> RemoteVehicle:
        """Ask the vehicle's agent to restart it (kill its process if still there, start
        it again on the same port; the request resent every second until answered, for
        ``timeout_s``), with the changes of its ``argv`` (:class:`RemoteVehicle`).
        LaunchError when its agent is lost, refuses or does not answer."""
        v = self.vehicles[vid]
        name = v.agent
        with self._lock:
            lost = name in self._lost
        if lost or self._stopped:
            raise LaunchError(vid, f"not restarted: its agent {name} is "
                                   + ("lost" if lost else "stopped"))
        req = {"op": "restart", "id": vid, "mission": None, "mission_time": None}
        if "--mission" in v.argv:
            req["mission"] = Path(v.argv[v.argv.index("--mission") + 1]).read_text()
        if "--mission-time" in v.argv:
            req["mission_time"] = float(v.argv[v.argv.index("--mission-time") + 1])
        seq = next(self._seq)
        req["seq"] = seq
        deadline = time.monotonic() + timeout_s
        while True:
            self._send(name, req)
            rep = self._wait_reply(name, {"restarted", "error"}, seq, 1.0)
            if rep is not None:
                break
            with self._lock:
                lost = name in self._lost
            if lost:
                raise LaunchError(vid, f"not restarted: its agent {name} was lost")
            if time.monotonic() > deadline:
                raise LaunchError(vid, f"agent {name} did not answer the restart request "
                                       f"within {timeout_s:.0f} s")
        if rep["op"] == "error":
            raise LaunchError(vid, f"agent {name}: {rep.get('message')}")
        with self._lock:
            v.pid, v.starts = int(rep["pid"]), int(rep["starts"])
            v.returncode, v.last_words = None, ""
            v.gone = v.frozen = False
        return v

    def stop_all(self) -> dict[int, int | None]:
        """Stop every agent's vehicles (idempotent); ``{id: exit status}`` as reported."""
        if self._stopped:
            return {}
        self._stopped = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        out: dict[int, int | None] = {}
        seqs = {}
        for name in self.plan.agents:
            if name in self._lost:
                continue
            seqs[name] = next(self._seq)
            self._send(name, {"op": "stop", "seq": seqs[name]})
        deadline = time.monotonic() + self.grace_s + 3.0
        with self._lock:
            # an agent never heard from gets its stop request but is not waited for (it
            # stops whatever it started by itself, --supervisor-timeout after this one)
            seqs = {n: q for n, q in seqs.items() if n in self._heard}
        for name, seq in seqs.items():
            rep = self._wait_reply(name, {"stopped"}, seq,
                                   max(0.0, deadline - time.monotonic()))
            for k, rc in ((rep or {}).get("returncodes") or {}).items():
                out[int(k)] = rc
                v = self.vehicles.get(int(k))
                if v is not None:
                    v.returncode = rc if rc is not None else -9
        for sub in self._subs:
            sub.undeclare()
        self._subs = []
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()
        return out

    def keep_logs(self) -> None:
        pass
