"""A fleet across hosts (issue 14): network namespaces joined by veth pairs.

Made by the test, removed on every exit path: four namespaces (the supervisor's with the
zenoh router, hosts A and B with four survey vehicles each, an intruder's), a star of
veth pairs from the supervisor's namespace, addresses in 10.77.0.0/16 inside those
namespaces only (nothing is done to the host's own interfaces or routes). Each process
runs with ``ip netns exec NS python -m ...``; every pid the test starts is killed by pid.

The loopback tests at the end (no namespace) check the agents' access control.
"""
from __future__ import annotations

import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from comms.zenoh_transport import ZenohMode, agent_keys, make_config, write_fleet_credentials
from fleet.agent import (EXIT_SUPERVISOR_GONE, RemoteFleet, make_agent_credentials,
                         read_agent_credentials, read_hosts)
from fleet.launcher import LaunchError, free_tcp_port

from _support import kinematic_mission

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
MISSION = ROOT / "examples" / "fleet_survey8.toml"
FLEET = "fleet-survey8"
SPEEDUP = 3.0
DURATION = 100.0
T_FAULT = 70.0          # host B's link goes down at this mission time
T_COMPARE = 65.0        # formation error compared with fleet sim here (before the fault)
SUP_ADDR = "10.77.1.1"
ROUTER_PORT = 7447

INTRUDER = r"""
import json, sys, threading, time
from comms.coordination import CoordRecord, encode
from comms.zenoh_transport import CoordTransport
heard = []
tr = CoordTransport(sys.argv[1], 200, connect=[sys.argv[2]], hear_other_fleets=False,
                    on_record=lambda it: heard.append(it.record.sender))
print(json.dumps({"event": "ready"}), flush=True)
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
k = 0
while not done.wait(0.2):
    s = tr.session
    s.put(f"fleet/{sys.argv[1]}/frp", encode(CoordRecord(250, k % 65536, 2**32 - 20001, 0.0, 0.0)))
    s.put(f"fleet/{sys.argv[1]}/1/coord", encode(CoordRecord.at(1, (1000 + k) % 65536, 1.0, -500.0, 0.0)))
    s.put(f"fleet/{sys.argv[1]}/agent/a/req", json.dumps({"op": "stop", "seq": 1}))
    k += 1
print(json.dumps({"event": "final", "heard": len(heard), "sent": k,
                  "peers": len(tr.peers())}), flush=True)
tr.close()
"""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check,
                          timeout=20)


def _netns_reason() -> str | None:
    if os.geteuid() != 0:
        return "not root: network namespaces need CAP_SYS_ADMIN"
    if shutil.which("ip") is None:
        return "no ip(8) on PATH"
    probe = f"mhprobe{os.getpid()}"
    try:
        r = _ip("netns", "add", probe, check=False)
        if r.returncode != 0:
            return f"ip netns add fails here: {r.stderr.strip()}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


class _Net:
    """The namespaces and veth pairs (a star from the supervisor's namespace)."""

    def __init__(self) -> None:
        tag = f"mh{os.getpid() % 100000}"
        self.ns = {k: f"{tag}{k}" for k in ("s", "a", "b", "x")}
        self.made: list[str] = []
        self.addr = {"a": "10.77.1.2", "b": "10.77.2.2", "x": "10.77.3.2"}
        self.veth = {k: (f"{tag}{k}0", f"{tag}{k}1") for k in ("a", "b", "x")}

    def up(self) -> None:
        for ns in self.ns.values():
            _ip("netns", "add", ns)
            self.made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        s = self.ns["s"]
        for k, net in (("a", 1), ("b", 2), ("x", 3)):
            v0, v1 = self.veth[k]
            # made inside the supervisor's namespace, its peer moved straight into the host's
            _ip("-n", s, "link", "add", v0, "type", "veth", "peer", "name", v1,
                "netns", self.ns[k])
            _ip("-n", s, "addr", "add", f"10.77.{net}.1/24", "dev", v0)
            _ip("-n", s, "link", "set", v0, "up")
            _ip("-n", self.ns[k], "addr", "add", f"10.77.{net}.2/24", "dev", v1)
            _ip("-n", self.ns[k], "link", "set", v1, "up")
            _ip("-n", self.ns[k], "route", "add", "10.77.0.0/16", "via", f"10.77.{net}.1")

    def down(self) -> None:
        for ns in reversed(self.made):
            _ip("netns", "del", ns, check=False)     # its veth ends go with it
        self.made.clear()

    def remaining(self) -> list[str]:
        listed = _ip("netns", "list", check=False).stdout
        return [ns for ns in self.ns.values() if ns in listed.split()]


class _Proc:
    """A process in a namespace; stdout (JSON lines) and stderr lines collected."""

    def __init__(self, ns: str, argv: list[str], env: dict) -> None:
        self.p = subprocess.Popen(["ip", "netns", "exec", ns, *argv], cwd=str(ROOT), env=env,
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        self.out: "queue.Queue[dict]" = queue.Queue()
        self.lines: list[str] = []
        self.err: list[str] = []
        threading.Thread(target=self._read_out, daemon=True).start()
        threading.Thread(target=self._read_err, daemon=True).start()

    def _read_out(self) -> None:
        for line in self.p.stdout:
            self.lines.append(line)
            try:
                self.out.put(json.loads(line))
            except ValueError:
                pass

    def _read_err(self) -> None:
        for line in self.p.stderr:
            self.err.append(line.rstrip("\n"))

    def event(self, name: str, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {name!r} event within {timeout} s; stderr:\n"
                                     + "\n".join(self.err[-20:]))
            try:
                ev = self.out.get(timeout=left)
            except queue.Empty:
                continue
            if ev.get("event") == name:
                return ev

    def wait(self, timeout: float) -> int | None:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def kill(self) -> None:
        if self.p.poll() is None:
            try:
                os.kill(self.p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.p.wait()


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] == "Z"
    except OSError:
        return True


def _wait(cond, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    ev = threading.Event()
    while time.monotonic() < deadline:
        if cond():
            return True
        ev.wait(0.05)
    return cond()


def _fe_at(csv: Path, t: float, ids=None) -> float:
    """The fleet's formation error (max over vehicles) at mission time ``t``."""
    head = csv.read_text().splitlines()[0].split(",")
    data = np.genfromtxt(csv, delimiter=",", skip_header=1, usecols=(
        head.index("t"), head.index("id"), head.index("formation_error")))
    sel = np.isclose(data[:, 0], t)
    if ids is not None:
        sel &= np.isin(data[:, 1], ids)
    return float(np.nanmax(data[sel, 2]))


@pytest.fixture
def net():
    why = _netns_reason()
    if why is not None:
        print(f"test_multihost: skipped: {why}")
        pytest.skip(why)
    n = _Net()
    try:
        n.up()
        yield n
    finally:
        n.down()


@pytest.mark.slow
def test_a_fleet_on_two_hosts_converges_survives_a_lost_host_and_keeps_an_intruder_out(
        net, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    cred = tmp_path / "agents"
    make_agent_credentials(cred, ["a", "b"])
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(f'supervisor = "{SUP_ADDR}"\nrouter_port = {ROUTER_PORT}\n'
                     f'credentials = "agents"\n[agents]\na = [1, 2, 3, 4]\nb = [5, 6, 7, 8]\n')
    router = f"tcp/{SUP_ADDR}:{ROUTER_PORT}"
    procs: list[_Proc] = []
    vehicle_pids: list[int] = []
    try:
        agents = {}
        for k in ("a", "b"):
            agents[k] = _Proc(net.ns[k], [PY, "-m", "fleet", "agent", "--name", k, "--fleet",
                                          FLEET, "--connect", router, "--credentials",
                                          str(cred / f"agent-{k}.cred"), "--bind",
                                          net.addr[k]], env)
            procs.append(agents[k])
        out = tmp_path / "run"
        sup = _Proc(net.ns["s"], [PY, "-m", "fleet", "run", str(MISSION), "--out", str(out),
                                  "--speedup", str(SPEEDUP), "--duration", str(DURATION),
                                  "--no-plots", "--no-tlogs", "--restart", "--hosts",
                                  str(hosts)], env)
        procs.append(sup)
        for k in ("a", "b"):
            ev = agents[k].event("launched", 60)
            vehicle_pids += list(ev["pids"].values())
        for pid in vehicle_pids:
            # MAVLink signing on, the keys and the zenoh password in 0600 files, never on
            # a command line; MAVLink bound to the host's own address
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            assert b"--signing-key" in argv and b"--zenoh-credentials" in argv, argv
            assert argv[argv.index(b"--mavlink") + 1].startswith(b"udpin:10.77."), argv
        intruder = _Proc(net.ns["x"], [PY, "-c", INTRUDER, FLEET, router], env)
        procs.append(intruder)
        intruder.event("ready", 30)
        assert _wait(lambda: any("mission started" in ln for ln in sup.err), 60), sup.err
        t_start = time.monotonic()
        # host B's link goes down at mission time T_FAULT (wall = T / K after the start)
        assert not _wait(lambda: sup.p.poll() is not None,
                         T_FAULT / SPEEDUP - (time.monotonic() - t_start)), sup.err
        _ip("-n", net.ns["b"], "link", "set", net.veth["b"][1], "down")
        rc = sup.wait(DURATION / SPEEDUP + 60)
        assert rc == 0, "\n".join(sup.err[-30:])
        intruder.p.stdin.close()
        final = intruder.event("final", 20)
        rc_a, rc_b = agents["a"].wait(20), agents["b"].wait(20)
        stop_a, stop_b = agents["a"].event("stopped", 1), agents["b"].event("stopped", 1)
    finally:
        for p in procs:
            p.kill()
        for pid in vehicle_pids:        # the agents' children, should they outlive them
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
    summary = json.loads((out / "summary.json").read_text())
    events = summary["run"]["events"]
    kinds = [(e["kind"], e["vehicle"]) for e in events]
    # host B is reported: its agent lost, each of its four vehicles LOST; A's never
    assert ("agent-lost", None) in kinds, kinds
    assert {v for k, v in kinds if k == "lost"} >= {5, 6, 7, 8}, kinds
    for vid in (1, 2, 3, 4):    # a stall of the loaded machine may lose one for a moment
        assert kinds.count(("lost", vid)) == kinds.count(("regained", vid)), kinds
    # --restart: host B's vehicles are not restarted, their agent being lost
    failed = {e["vehicle"]: e["text"] for e in events if e["kind"] == "restart-failed"}
    assert sorted(failed) == [5, 6, 7, 8], failed
    assert all("its agent b " in t for t in failed.values()), failed
    t_lost = min(e["t_mission_s"] for e in events if e["kind"] == "lost"
                 and e["vehicle"] in (5, 6, 7, 8) and e["t_mission_s"] is not None)
    assert T_FAULT - 1.0 < t_lost < T_FAULT + 10.0, t_lost
    # the rest went on to the end, coordinated
    for vid in ("1", "2", "3", "4"):
        v = summary["vehicles"][vid]
        assert v["t_end_s"] == pytest.approx(DURATION, abs=0.6), (vid, v["t_end_s"])
        assert v["final_mode"] == "COORDINATED"
        assert v["messages_heard_by_supervisor"] >= 0.85 * DURATION     # 1 record / s
    # as on one host: the same formation as fleet sim of the same mission and duration
    sim = tmp_path / "sim"
    r = subprocess.run([PY, "-m", "fleet", "sim", str(MISSION), "--out", str(sim),
                        "--duration", str(DURATION), "--no-plots", "--quiet"], cwd=str(ROOT),
                       env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    fe_run = _fe_at(out / "telemetry.csv", T_COMPARE)
    fe_sim = _fe_at(sim / "telemetry.csv", T_COMPARE)
    print(f"formation error at t = {T_COMPARE:g} s: fleet run on two hosts {fe_run:.3f} m, "
          f"fleet sim {fe_sim:.3f} m")
    assert abs(fe_run - fe_sim) < 0.2, (fe_run, fe_sim)
    fe_end = _fe_at(out / "telemetry.csv", DURATION, ids=[1, 2, 3, 4])
    print(f"host A's vehicles at t = {DURATION:g} s: formation error {fe_end:.3f} m")
    assert fe_end < 0.5, fe_end
    # the intruder (no credentials) heard nothing, got nothing accepted, stopped nothing
    assert final["heard"] == 0 and final["sent"] > 50 and final["peers"] == 0, final
    heard = summary["fleet"]["coordination"]["messages_heard_by_supervisor"]
    assert heard == sum(summary["vehicles"][str(v)]["messages_heard_by_supervisor"]
                        for v in range(1, 9))           # no record of sender 250
    assert all(summary["vehicles"][str(v)]["records_implausible"] == {} for v in range(1, 9))
    # agent A stopped on the supervisor's request, agent B when it went silent; every
    # vehicle process is gone
    assert (rc_a, stop_a["why"]) == (0, "stop request"), (rc_a, stop_a)
    assert rc_b == EXIT_SUPERVISOR_GONE and stop_b["why"].startswith("no request"), stop_b
    assert len(vehicle_pids) == 8 and all(_gone(p) for p in vehicle_pids)


def _ns_pids(ns: str) -> list[int]:
    return [int(x) for x in _ip("netns", "pids", ns, check=False).stdout.split()]


@pytest.mark.slow
def test_a_launched_fleet_on_two_hosts_is_listed_restarted_and_stopped(net, tmp_path):
    """``fleet launch --hosts --restart`` (detached) on the supervisor's namespace, the
    agents on hosts A and B: ``fleet status --json`` lists the 8 vehicles with their
    hosts and agents (signed: the key from the registry's 0600 file); a vehicle killed
    on host A is restarted by its agent (restart 1) and heard again; ``fleet stop
    --shutdown`` leaves no process in the hosts' namespaces."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1",
               AUV_FLEET_RUNTIME_DIR=str(tmp_path / "rt"))
    cred = tmp_path / "agents"
    make_agent_credentials(cred, ["a", "b"])
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(f'supervisor = "{SUP_ADDR}"\nrouter_port = {ROUTER_PORT}\n'
                     f'credentials = "agents"\n[agents]\na = [1, 2, 3, 4]\nb = [5, 6, 7, 8]\n')
    router = f"tcp/{SUP_ADDR}:{ROUTER_PORT}"
    procs: list[_Proc] = []
    vehicle_pids: list[int] = []

    def fleet(*argv: str) -> subprocess.CompletedProcess:
        return subprocess.run(["ip", "netns", "exec", net.ns["s"], PY, "-m", "fleet", *argv],
                              cwd=str(ROOT), env=env, capture_output=True, text=True,
                              timeout=60)
    try:
        agents = {}
        for k in ("a", "b"):
            agents[k] = _Proc(net.ns[k], [PY, "-m", "fleet", "agent", "--name", k, "--fleet",
                                          FLEET, "--connect", router, "--credentials",
                                          str(cred / f"agent-{k}.cred"), "--bind",
                                          net.addr[k]], env)
            procs.append(agents[k])
        launch = _Proc(net.ns["s"], [PY, "-m", "fleet", "launch", str(MISSION), "--speedup",
                                     str(SPEEDUP), "--restart", "--hosts", str(hosts)], env)
        procs.append(launch)
        for k in ("a", "b"):
            vehicle_pids += list(agents[k].event("launched", 60)["pids"].values())
        assert _wait(lambda: any(ln.startswith("ready") for ln in launch.lines), 60), \
            "\n".join(launch.err[-20:])
        reg_file = tmp_path / "rt" / f"{FLEET}.json"
        reg = json.loads(reg_file.read_text())
        key_file = Path(reg["signing_key_file"])
        # the key in a 0600 file of a 0700 directory; the registry holds its path only
        assert (key_file.stat().st_mode & 0o777, key_file.parent.stat().st_mode & 0o777) \
            == (0o600, 0o700)
        assert key_file.read_text().strip() not in reg_file.read_text()
        assert reg["agents"] == {"a": [1, 2, 3, 4], "b": [5, 6, 7, 8]}
        r = fleet("status", "--json", "--timeout", "10")
        assert r.returncode == 0, r.stderr
        rows = json.loads(r.stdout)
        print("fleet status: " + ", ".join(f"{x['id']}@{x['host']}({x['agent']}) {x['link']}"
                                           for x in rows))
        assert [(x["id"], x["host"], x["agent"], x["link"]) for x in rows] == \
            [(v, net.addr["a"], "a", "ok") for v in (1, 2, 3, 4)] + \
            [(v, net.addr["b"], "b", "ok") for v in (5, 6, 7, 8)]
        assert all(x["mode"] != "?" and x["last_heard_s"] < 2.0 for x in rows), rows
        r = fleet("watch", "--count", "1", "--timeout", "10")      # the table, signed too
        table = r.stdout.strip().splitlines()
        assert r.returncode == 0 and table[0].split()[-2:] == ["host", "agent"], r.stdout
        assert [ln.split()[-2:] for ln in table[1:]] == \
            [[net.addr["a"], "a"]] * 4 + [[net.addr["b"], "b"]] * 4, r.stdout
        assert all(ln.split()[1] == "ok" for ln in table[1:]), r.stdout
        # a vehicle killed on host A: its agent restarts it at the launcher's request
        old = int(reg["vehicles"]["3"]["pid"])
        os.kill(old, signal.SIGKILL)
        restarted = agents["a"].event("restarted", 30)
        vehicle_pids.append(restarted["pid"])
        assert (restarted["id"], restarted["starts"]) == (3, 2), restarted
        assert _wait(lambda: json.loads(reg_file.read_text())["vehicles"]["3"]["restarts"]
                     == 1, 10)
        assert json.loads(reg_file.read_text())["vehicles"]["3"]["pid"] == restarted["pid"]
        r = fleet("status", "--json", "--id", "3", "--timeout", "10")
        assert r.returncode == 0, r.stderr
        (row,) = json.loads(r.stdout)
        print(f"vehicle 3 after its restart: pid {old} -> {restarted['pid']}, link "
              f"{row['link']}, heard {row['last_heard_s']:.2f} s ago")
        assert row["link"] == "ok" and row["last_heard_s"] < 2.0
        assert any(f"vehicle 3 restarted (pid {restarted['pid']}, restart 1)" in ln
                   for ln in launch.err), launch.err
        # the launcher asks the agents to stop their vehicles; nothing is left on the hosts
        r = fleet("stop", "--shutdown")
        assert r.returncode == 0, r.stdout + r.stderr
        assert r.stdout.count(": OK: holding and disarmed") == 8, r.stdout
        assert "asking agents a, b to stop their vehicles" in r.stdout, r.stdout
        assert launch.wait(10) == 0, launch.err
        rc = [agents[k].wait(10) for k in ("a", "b")]
        stops = [agents[k].event("stopped", 1) for k in ("a", "b")]
        left = {k: _ns_pids(net.ns[k]) for k in ("a", "b")}
    finally:
        for p in procs:
            p.kill()
        for pid in vehicle_pids:
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
    print(f"after fleet stop --shutdown: processes left on host A {len(left['a'])}, "
          f"host B {len(left['b'])}; agents exited {rc}")
    assert rc == [0, 0] and [s["why"] for s in stops] == ["stop request"] * 2, stops
    assert sorted(stops[0]["returncodes"]) == ["1", "2", "3", "4"]
    assert left == {"a": [], "b": []}
    assert len(vehicle_pids) == 9 and all(_gone(p) for p in vehicle_pids)
    assert not reg_file.exists()


def test_the_namespaces_are_removed_on_a_failure():
    why = _netns_reason()
    if why is not None:
        print(f"test_multihost: skipped: {why}")
        pytest.skip(why)
    n = _Net()
    with pytest.raises(subprocess.CalledProcessError):
        try:
            n.up()
            _ip("-n", n.ns["a"], "link", "set", "no-such-link", "up")
        finally:
            n.down()
    assert n.remaining() == []


# --------------------------------------------------------------------------------------
# The agents' access control, on loopback
# --------------------------------------------------------------------------------------
def test_an_agent_hears_only_its_own_requests_and_answers_only_on_its_own_key(tmp_path):
    make_agent_credentials(tmp_path / "ag", ["a", "b"])
    creds = read_agent_credentials(tmp_path / "ag", ["a", "b"])
    fc = write_fleet_credentials(str(tmp_path / "z"), FLEET, [1, 2], creds)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = zenoh.open(make_config(ZenohMode.ROUTER, listen=[ep],
                                    auth_dictionary=fc.dictionary, acl=fc.acl))
    sessions = []
    try:
        heard: dict[str, list] = {"router": [], "a": []}
        req_a, rep_a = agent_keys(FLEET, "a")
        req_b, rep_b = agent_keys(FLEET, "b")
        subs = [router.declare_subscriber(k, lambda s: heard["router"].append(str(s.key_expr)))
                for k in (rep_a, rep_b)]
        a = zenoh.open(make_config(ZenohMode.CLIENT, connect=[ep], auth=creds["a"]))
        sessions.append(a)
        subs += [a.declare_subscriber(k, lambda s: heard["a"].append(str(s.key_expr)),
                                      allowed_origin=zenoh.Locality.REMOTE)
                 for k in (req_a, req_b, f"fleet/{FLEET}/1/coord")]
        ev = threading.Event()
        ev.wait(0.5)            # declarations propagate
        for k in range(5):
            router.put(req_a, "x")
            router.put(req_b, "x")
            router.put(f"fleet/{FLEET}/1/coord", b"0" * 16)
            a.put(rep_a, "x")
            a.put(rep_b, "x")                  # another agent's reply key: refused
            a.put(f"fleet/{FLEET}/1/coord", b"0" * 16)
        assert _wait(lambda: len(heard["a"]) >= 5 and len(heard["router"]) >= 5, 5)
        ev.wait(0.5)
        assert heard["a"] == [req_a] * 5
        assert heard["router"] == [rep_a] * 5
    finally:
        for s in subs:
            s.undeclare()
        for s in sessions:
            s.close()
        router.close()


def test_the_hosts_file_is_checked(tmp_path):
    h = tmp_path / "hosts.toml"
    h.write_text('supervisor = "10.77.1.1"\nrouter_port = 7447\ncredentials = "c"\n'
                 '[agents]\na = [1, 2]\nb = [2, 3]\n')
    with pytest.raises(ValueError, match="vehicle 2 is on a and b"):
        read_hosts(h, [1, 2, 3])
    h.write_text('supervisor = "10.77.1.1"\nrouter_port = 7447\ncredentials = "c"\n'
                 '[agents]\na = [1]\n')
    with pytest.raises(ValueError, match=r"vehicles \[2\] of the mission are on no agent"):
        read_hosts(h, [1, 2])
    plan = read_hosts(h, [1])
    assert (plan.router, plan.agents, plan.credentials, plan.signing) == (
        "tcp/10.77.1.1:7447", {"a": [1]}, tmp_path / "c", True)


def _loopback_fleet(tmp_path, duration_s: float, timeout_s: str):
    """Two agents on loopback and a two-vehicle mission placed one per agent; returns
    (mission, hosts file, agents' argv, env)."""
    mission = tmp_path / "two.toml"
    mission.write_text(kinematic_mission("two-hosts", duration_s,
                                         [(1, 0.0, -2.0), (2, 0.0, 2.0)]))
    make_agent_credentials(tmp_path / "agents", ["a", "b"])
    port = free_tcp_port()
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(f'supervisor = "127.0.0.1"\nrouter_port = {port}\n'
                     'credentials = "agents"\n[agents]\na = [1]\nb = [2]\n')
    argv = [[PY, "-m", "fleet", "agent", "--name", k, "--fleet", "two-hosts", "--connect",
             f"tcp/127.0.0.1:{port}", "--credentials",
             str(tmp_path / "agents" / f"agent-{k}.cred"), "--bind", "127.0.0.1",
             "--supervisor-timeout", timeout_s] for k in ("a", "b")]
    return mission, hosts, argv, dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def test_a_remote_vehicle_killed_by_an_injected_fault_is_reported_and_the_other_goes_on(
        tmp_path):
    """On loopback: ``fleet run --hosts`` with ``--fault 8:2:kill``: the agent kills the
    vehicle by pid, reports its exit, the supervisor reports it and finishes with the
    other; both agents exit 0 on the stop request."""
    mission, hosts, argv, env = _loopback_fleet(tmp_path, 16.0, "5")
    procs = [subprocess.Popen(a, cwd=str(ROOT), env=env, stdin=subprocess.DEVNULL,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for a in argv]
    try:
        r = subprocess.run([PY, "-m", "fleet", "run", str(mission), "--out",
                            str(tmp_path / "out"), "--speedup", "4", "--no-plots",
                            "--no-tlogs", "--quiet", "--fault", "8:2:kill", "--hosts",
                            str(hosts)], cwd=str(ROOT), env=env, capture_output=True,
                           text=True, timeout=90)
        rcs = [p.wait(20) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
            p.wait()
    assert r.returncode == 0, r.stderr
    assert rcs == [0, 0]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    ev = [(e["kind"], e["vehicle"], e.get("returncode")) for e in summary["run"]["events"]]
    assert ("fault", 2, None) in ev and ("exited", 2, -9) in ev, ev
    assert summary["vehicles"]["2"]["failed"] and not summary["vehicles"]["1"]["failed"]
    assert summary["vehicles"]["1"]["t_end_s"] == pytest.approx(16.0, abs=0.3)


def test_agents_stop_their_vehicles_and_exit_when_the_supervisor_dies(tmp_path):
    """On loopback: two agents, a two-vehicle mission placed one per agent; the
    supervisor is killed (SIGKILL, by pid) after the start: each agent stops its vehicle
    and exits 3 within its 2 s timeout and the grace period."""
    mission, hosts, argv, env = _loopback_fleet(tmp_path, 60.0, "2")
    procs, pids = [], []

    def start(argv):
        p = subprocess.Popen(argv, cwd=str(ROOT), env=env, stdin=subprocess.DEVNULL,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(p)
        return p
    try:
        agents = [start(a) for a in argv]
        sup = start([PY, "-m", "fleet", "run", str(mission), "--out", str(tmp_path / "out"),
                     "--speedup", "2", "--no-plots", "--hosts", str(hosts)])
        for line in sup.stderr:
            if "mission started" in line:
                break
        assert sup.poll() is None
        for a in agents:
            for line in a.stdout:
                ev = json.loads(line)
                if ev["event"] == "launched":
                    pids += list(ev["pids"].values())
                    break
        os.kill(sup.pid, signal.SIGKILL)
        sup.wait()
        rcs = [a.wait(20) for a in agents]
        stopped = [json.loads(a.stdout.readline()) for a in agents]
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
            p.wait()
    assert rcs == [EXIT_SUPERVISOR_GONE] * 2
    assert [s["why"][:15] for s in stopped] == ["no request for "] * 2, stopped
    assert len(pids) == 2 and all(_gone(p) for p in pids)


@pytest.mark.parametrize("fault,speedup,duration", [
    ("6:2:kill", "4", 16.0),
    pytest.param("4:2:freeze", "2", 24.0, marks=pytest.mark.slow)])     # 16-20 s
def test_a_remote_vehicle_killed_is_restarted_by_its_agent_and_rejoins(tmp_path, fault,
                                                                       speedup, duration):
    """On loopback: ``fleet run --hosts --restart --fault 6:2:kill`` (its process exits)
    or ``4:2:freeze`` (SIGSTOP: it is LOST, restarted after 5 heartbeat periods, at
    least 2 s of wall time, at mission time ~10 s; it rejoined at 12.8-13.5 s in three
    runs of a loaded machine, 15.0-17.8 s from a fault at 5 s: hence speed-up 2 and a
    24 s mission): the
    supervisor asks vehicle 2's agent to restart it (from its last state, at the
    fleet's mission time, as on one host); it is heard again, started, and runs to the
    end."""
    mission, hosts, argv, env = _loopback_fleet(tmp_path, duration, "5")
    procs = [subprocess.Popen(a, cwd=str(ROOT), env=env, stdin=subprocess.DEVNULL,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for a in argv]
    try:
        r = subprocess.run([PY, "-m", "fleet", "run", str(mission), "--out",
                            str(tmp_path / "out"), "--speedup", speedup, "--no-plots",
                            "--no-tlogs", "--quiet", "--restart", "--fault", fault,
                            "--hosts", str(hosts)], cwd=str(ROOT), env=env,
                           capture_output=True, text=True, timeout=90)
        rcs = [p.wait(20) for p in procs]
        outs = [p.stdout.read() for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
            p.wait()
    assert r.returncode == 0, r.stderr
    assert rcs == [0, 0]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    ev = [(e["kind"], e["vehicle"]) for e in summary["run"]["events"]]
    print(fault, [(e["kind"], e["vehicle"], round(e["t_mission_s"] or -1, 2))
                  for e in summary["run"]["events"]])
    assert (("exited", 2) if fault.endswith("kill") else ("lost", 2)) in ev, ev
    assert ("restart", 2) in ev and ("rejoined", 2) in ev, ev
    assert ("restart-failed", 2) not in ev, ev
    # agent b restarted it once (its own record of the new process)
    restarted = [json.loads(ln) for ln in outs[1].splitlines()
                 if json.loads(ln).get("event") == "restarted"]
    assert [(x["id"], x["starts"]) for x in restarted] == [(2, 2)], outs[1]
    v2 = summary["vehicles"]["2"]
    print(f"{fault}: vehicle 2: restarts {v2['restarts']}, t_end {v2['t_end_s']} s, "
          f"failed {v2['failed']}")
    assert v2["restarts"] == 1 and not v2["failed"]
    assert v2["t_end_s"] == pytest.approx(duration, abs=0.3)
    assert summary["vehicles"]["1"]["restarts"] == 0


def test_the_agent_restarts_on_request_once_per_request_and_a_lost_agent_refuses(tmp_path):
    """On loopback, the supervisor's side of the protocol (:class:`RemoteFleet`) with two
    agents: a restart request (the mission's text, a mission time) restarts vehicle 1 on
    its port with a new pid, the old process's exit is not reported again; with agent b
    killed, a restart of its vehicle is refused as soon as the agent is reported lost."""
    mission, hosts, argv, env = _loopback_fleet(tmp_path, 600.0, "5")
    plan = read_hosts(hosts, [1, 2])
    creds = read_agent_credentials(plan.credentials, plan.agents)
    fc = write_fleet_credentials(str(tmp_path / "z"), "two-hosts", [1, 2], creds)
    router = zenoh.open(make_config(ZenohMode.ROUTER, listen=[plan.router],
                                    auth_dictionary=fc.dictionary, acl=fc.acl))
    procs = [subprocess.Popen(a, cwd=str(ROOT), env=env, stdin=subprocess.DEVNULL,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for a in argv]
    pids: list[int] = []
    try:
        rf = RemoteFleet(router, "two-hosts", plan, mission, speedup=2.0, gcs=None,
                         coordinated=False, vehicle_credentials=None, signing_key=None)
        with rf:
            v1 = rf.vehicles[1]
            pid0, port0 = v1.pid, v1.port
            pids += [pid0, rf.vehicles[2].pid]
            v1.argv = ["--mission", str(mission), "--mission-time", "12.5"]
            rf.restart(1)
            pids.append(v1.pid)
            assert (v1.starts, v1.port, v1.alive()) == (2, port0, True)
            assert v1.pid != pid0 and _wait(lambda: _gone(pid0), 5)
            cmd = Path(f"/proc/{v1.pid}/cmdline").read_bytes().split(b"\0")
            assert cmd[cmd.index(b"--mission-time") + 1] == b"12.5", cmd
            # the same request twice (a resend): one restart
            req = json.dumps({"op": "restart", "seq": 10**6, "id": 1, "mission": None,
                              "mission_time": None})
            router.put(agent_keys("two-hosts", "a")[0], req)
            router.put(agent_keys("two-hosts", "a")[0], req)
            ev = threading.Event()
            ev.wait(1.5)        # three heartbeat answers: the killed starts are no exits
            assert rf.exited() == [] and rf.alive_ids() == [1, 2]
            os.kill(procs[1].pid, signal.SIGKILL)      # agent b gone (its vehicle with it)
            t0 = time.monotonic()
            with pytest.raises(LaunchError, match="vehicle 2: not restarted: its agent b "
                                                  "(was|is) lost"):
                rf.restart(2)
            waited = time.monotonic() - t0
            print(f"restart of vehicle 2 refused {waited:.1f} s after agent b died")
            assert waited < 6.0
            assert [k for k, _, _ in rf.drain_events()] == ["agent-lost"]
        rc_a = procs[0].wait(20)
        out_a = [json.loads(ln) for ln in procs[0].stdout.read().splitlines()]
        assert rc_a == 0
    finally:
        for p in procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
            p.wait()
        for pid in pids:
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
        router.close()
    starts = [e["starts"] for e in out_a if e["event"] == "restarted"]
    assert starts == [2, 3], out_a
    pids += [e["pid"] for e in out_a if e["event"] == "restarted"]
    assert all(_gone(p) for p in pids)


def test_fleet_launch_hosts_refuses_bad_options_and_stops_waiting_on_sigterm(tmp_path):
    """``fleet launch --hosts``: missing agent credentials and ``--zenoh-open`` are
    refused (exit 2); with no agent running, SIGTERM ends the wait for their answers
    (exit 1, naming them) and the registry is removed."""
    mission, hosts, _, env = _loopback_fleet(tmp_path, 60.0, "5")
    env["AUV_FLEET_RUNTIME_DIR"] = str(tmp_path / "rt")
    base = [PY, "-m", "fleet", "launch", str(mission), "--hosts"]
    r = subprocess.run(base + [str(hosts), "--zenoh-open"], cwd=str(ROOT), env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "members only (no --zenoh-open)" in r.stderr, r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text(hosts.read_text().replace('credentials = "agents"',
                                             'credentials = "none"'))
    r = subprocess.run(base + [str(bad)], cwd=str(ROOT), env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "fleet agent --make-credentials" in r.stderr, r.stderr
    p = subprocess.Popen(base + [str(hosts)], cwd=str(ROOT), env=env, text=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        reg = tmp_path / "rt" / "two-hosts.json"
        assert _wait(reg.exists, 30)
        p.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        rc = p.wait(20)
        waited = time.monotonic() - t0
        err = p.stderr.read()
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        p.wait()
    assert rc == 1 and "interrupted while waiting for agent(s) a, b" in err, err
    assert waited < 10.0, waited         # not the 60 s launch timeout
    assert not reg.exists()
