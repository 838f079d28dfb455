"""Fault injection on the supervisor side (issue 11): real processes on loopback.

- The supervisor SIGKILLed at start-up, once the vehicles answer and while supervising,
  twice with a SIGSTOPped vehicle: 0 orphans, 0 bound ports, and each run directory left
  behind is reclaimed by the next run (``SIGKILL_TRIALS`` trials here; 20 in
  ``bench/bench_orphans.py``).
- A vehicle whose launcher is gone leaves by itself (the parent watch), and one whose
  launcher died before it could arm the parent-death signal leaves at once.
- Freeze and thaw: a fleet member SIGSTOPped for 5 s and continued sprints to catch up;
  its burst of heartbeats does not make the ground station report it LOST again (one LOST
  during the freeze, one "heard again", nothing before or after); the same with
  synthetic heartbeats, where the estimate without the floor gives the false pairs.
- Validation: ``--speedup`` out of range refused by the parser, ``duration_s`` and
  ``speed_m_s`` by the mission validator, each naming the field and the limit.
- Ctrl-C while the outputs are written: nothing half-written, one line, exit 130.
- A second ``fleet launch`` of a running fleet is refused naming it; the registry of a
  killed ``fleet launch`` is reclaimed.

Every process started here is stopped on every exit path (fixtures, try/finally; by pid);
waits poll with deadlines.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("zenoh")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from comms.gcs import GroundStation, LinkState  # noqa: E402
from fleet import gcs_cli, report  # noqa: E402
from fleet.cli import main as fleet_main  # noqa: E402
from fleet.launcher import port_free  # noqa: E402
from fleet.owner import OWNER_FILE, keep_tempdir, owned_tempdir, reclaim_tempdirs  # noqa: E402
from fleet.speedup import SPEEDUP_RANGE, heartbeat_floor_s  # noqa: E402
from fleet.supervisor import RUN_DIR_PREFIX, RunOptions  # noqa: E402
from vehicle_sim.parent_watch import PARENT_ENV, POLL_S  # noqa: E402
from vehicle_sim.process import SitlProcess  # noqa: E402

from _fault_support import run_dirs, sigkill_trial  # noqa: E402
from _support import (LINE_FORMATION, ROOT, free_udp_port, gone, kinematic_mission, run_cli,  # noqa: E402
                      write_mission)

#: SIGKILLs of ``fleet run`` in CI (bench/bench_orphans.py runs 20): (phase, SIGSTOP one).
SIGKILL_TRIALS = (("startup", False), ("ready", True), ("supervising", True),
                  ("supervising", False))

LONE = kinematic_mission("fault-lone", 30.0, [(1, 0.0, -3.0), (2, 0.0, 3.0)])
COORD = kinematic_mission("fault-coord", 600.0, [(1, 0.0, -4.0), (2, -5.0, 0.0)], extra=LINE_FORMATION)


def _wait_until(cond, timeout: float) -> bool:
    tick = threading.Event()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        tick.wait(0.02)
    return cond()


@pytest.fixture
def tmpdir_isolated(tmp_path, monkeypatch):
    """This process's and its children's temporary directory: ``tmp_path/tmp``."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setenv("TMPDIR", str(d))
    monkeypatch.setattr("tempfile.tempdir", str(d))
    return d


# --------------------------------------------------------------------------------------
# 2. Orphans after the supervisor dies
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_sigkill_of_fleet_run_leaves_no_orphan_no_port_and_its_run_dir_is_reclaimed(
        tmp_path, tmpdir_isolated):
    mission = write_mission(tmp_path / "lone.toml", LONE)
    trials = []
    for k, (phase, stop) in enumerate(SIGKILL_TRIALS):
        t = sigkill_trial(mission, tmp_path / f"out{k}", tmpdir_isolated, phase,
                          stop_vehicle=stop)
        trials.append(t)
        assert len(t.vehicle_pids) == 2 and len(t.ports) == 2, t
        assert (t.orphans, t.bound_ports) == ([], []), t
        # each run reclaims the directory its killed predecessor left: one at a time
        dirs = run_dirs(tmpdir_isolated)
        assert len(dirs) == 1 and (dirs[0] / OWNER_FILE).is_file(), (k, dirs)
    assert sum(len(t.orphans) for t in trials) == 0
    assert sum(len(t.bound_ports) for t in trials) == 0
    assert sum(t.stopped_vehicle is not None for t in trials) == 2
    assert all(t.gone_after_s is not None and t.gone_after_s < 5.0 for t in trials)
    # the last one's directory goes with the next run (here: the reclaim it calls)
    left = run_dirs(tmpdir_isolated)
    assert reclaim_tempdirs(RUN_DIR_PREFIX, dir=tmpdir_isolated) == left
    assert run_dirs(tmpdir_isolated) == []


def test_reclaim_keeps_live_owners_kept_dirs_and_unowned_dirs(tmp_path):
    mine = owned_tempdir("x-", dir=tmp_path)
    kept = owned_tempdir("x-", dir=tmp_path)
    keep_tempdir(kept)
    dead = owned_tempdir("x-", dir=tmp_path)
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    rec = json.loads((dead / OWNER_FILE).read_text())
    rec["pid"] = int(child.stdout)              # a process that has ended
    (dead / OWNER_FILE).write_text(json.dumps(rec))
    reused = owned_tempdir("x-", dir=tmp_path)  # our pid, another start time: a reused pid
    rec = json.loads((reused / OWNER_FILE).read_text())
    rec["start"] = (rec["start"] or 0) + 1
    (reused / OWNER_FILE).write_text(json.dumps(rec))
    bare = tmp_path / "x-bare"
    bare.mkdir()
    assert sorted(reclaim_tempdirs("x-", dir=tmp_path)) == sorted([dead, reused])
    assert mine.is_dir() and kept.is_dir() and bare.is_dir()


def test_vehicle_leaves_when_its_launcher_is_gone(tmp_path):
    """Without the kernel's signal (a launcher that does not set it): the vehicle's own
    watch sees its parent change and stops itself."""
    script = tmp_path / "launcher.py"
    script.write_text(
        "import os, subprocess, sys\n"
        f"env = dict(os.environ, {PARENT_ENV}=str(os.getpid()))\n"
        "p = subprocess.Popen([sys.executable, '-m', 'vehicle_sim', '--id', '7', '--mavlink',\n"
        "                      'udpin:127.0.0.1:' + sys.argv[1], '--speedup', '1'],\n"
        "                     env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,\n"
        "                     text=True)\n"
        "for line in p.stderr:\n"
        "    if 'auv-sitl: vehicle 7' in line:\n"
        "        break\n"
        "print(p.pid, flush=True)\n"
        "os._exit(0)\n")
    port = free_udp_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, str(script), str(port)], capture_output=True,
                         text=True, env=env, cwd=str(ROOT), timeout=60)
    vehicle = int(out.stdout.split()[0])
    try:
        t0 = time.monotonic()
        assert _wait_until(lambda: gone(vehicle), POLL_S + 5.0), "the vehicle outlived its launcher"
        assert time.monotonic() - t0 < POLL_S + 5.0
        assert _wait_until(lambda: port_free(port), 2.0)
    finally:
        if not gone(vehicle):
            os.kill(vehicle, signal.SIGKILL)


def test_vehicle_whose_launcher_died_before_it_started_leaves_at_once(tmp_path):
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT), **{PARENT_ENV: ended.stdout.strip()})
    p = subprocess.Popen([sys.executable, "-m", "vehicle_sim", "--id", "8", "--mavlink",
                          f"udpin:127.0.0.1:{free_udp_port()}"], env=env, cwd=str(ROOT),
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert p.wait(60) == -signal.SIGKILL
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


# --------------------------------------------------------------------------------------
# 6. False LOST after a freeze
# --------------------------------------------------------------------------------------
def _heartbeat_frames():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=mavlink.MAV_COMP_ID_AUTOPILOT1)
    msg = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE,
                                            mavlink.MAV_AUTOPILOT_GENERIC, 0, 0,
                                            mavlink.MAV_STATE_ACTIVE, 3)
    while True:
        yield msg.pack(mav)


def _lost_events(floor_s: float | None) -> list[LinkState]:
    """Synthetic heartbeats of a vehicle at speed-up 5 (0.2 s): 16 at pace, a 5 s freeze,
    the catch-up burst of 25 heartbeats 3 ms apart, 20 at pace; the watchdog every 5 ms."""
    period = 0.2
    times = [k * period for k in range(16)]
    t = times[-1] + 5.0
    times += [t + 0.003 * k for k in range(25)]
    t = times[-1]
    times += [t + period * (k + 1) for k in range(20)]
    gcs = GroundStation({1: ("127.0.0.1", 9)}, heartbeat_hz=0, min_heartbeat_period_s=floor_s)
    events: list[LinkState] = []
    gcs.on_link_change(lambda sysid, old, new: events.append(new))
    frames = _heartbeat_frames()
    try:
        now = 0.0
        for th in times:
            while now < th:
                gcs._watchdog(now)
                now += 0.005
            gcs.handle_datagram(next(frames), t_wall=th)
        end = times[-1] + 0.05
        while now < end:
            gcs._watchdog(now)
            now += 0.005
    finally:
        gcs.close()
    return events


def test_catch_up_burst_after_a_freeze_gives_no_false_lost_synthetic():
    assert heartbeat_floor_s(5.0) == pytest.approx(0.2)
    assert heartbeat_floor_s(40.0) == pytest.approx(0.1)    # the SITL's 0.1 s wake-ups
    assert heartbeat_floor_s(40.0, 0.5) == pytest.approx(0.5)   # [sim] pace_quantum_s
    assert heartbeat_floor_s(1.0, 0.5) == pytest.approx(1.0)
    assert _lost_events(heartbeat_floor_s(5.0)) == [LinkState.OK, LinkState.LOST, LinkState.OK]
    # without the floor the burst shrinks the estimate: false LOST / heard-again pairs
    unfloored = _lost_events(None)
    assert unfloored.count(LinkState.LOST) >= 5, unfloored


def test_frozen_fleet_member_lost_once_and_no_false_lost_after_thaw(tmp_path):
    """A real auv-sitl fleet member (it catches up after a stall: max lag 10 s) at
    speed-up 4, frozen for 5 s: LOST once during the freeze, heard again, nothing else."""
    speedup = 4.0
    mission = write_mission(tmp_path / "coord.toml", COORD)
    with GroundStation(heartbeat_hz=speedup,
                       min_heartbeat_period_s=heartbeat_floor_s(speedup)) as gcs:
        with SitlProcess(1, "--mission", str(mission), "--zenoh-listen", "tcp/127.0.0.1:0",
                         "--gcs", f"udpout:127.0.0.1:{gcs.address[1]}",
                         speedup=speedup) as veh:
            gcs.add_vehicle(1, veh.addr)
            events: list[tuple[LinkState, float]] = []
            gcs.on_link_change(lambda sysid, old, new: events.append((new, time.monotonic())))
            beats: list[float] = []
            gcs.add_listener(lambda sysid, m, t: beats.append(t)
                             if m.get_type() == "HEARTBEAT" else None)
            gcs.wait_heartbeats([1], timeout=30.0)
            link = gcs.vehicle(1)
            assert _wait_until(lambda: link.heartbeats >= 12, 10.0)     # 3 s at pace
            os.kill(veh.proc.pid, signal.SIGSTOP)
            t_stop = time.monotonic()
            try:
                assert _wait_until(lambda: link.state is LinkState.LOST, 3.0)
                threading.Event().wait(max(0.0, 5.0 - (time.monotonic() - t_stop)))
            finally:
                os.kill(veh.proc.pid, signal.SIGCONT)
            assert _wait_until(lambda: link.state is LinkState.OK, 5.0)
            n0 = link.heartbeats
            # the burst (20 heartbeats) and then 4 s at pace: 16 more intervals
            assert _wait_until(lambda: link.heartbeats >= n0 + 36, 15.0), link.heartbeats
            kinds = [e for e, _ in events]
            assert kinds == [LinkState.OK, LinkState.LOST, LinkState.OK], events
            assert link.lost_count == 1
            after = [b for b in beats if b > t_stop]
            gaps = [b - a for a, b in zip(after, after[1:])]
            assert sum(g < 0.05 for g in gaps) >= 10, gaps  # the catch-up burst did happen
            assert link.heartbeat_period_s() >= heartbeat_floor_s(speedup)


@pytest.mark.slow
def test_fleet_run_freeze_and_thaw_reports_one_lost_and_one_regained(tmp_path):
    """The supervisor's own report: vehicle 2 of a coordinated pair SIGSTOPped at t = 5 s
    and continued at t = 30 s (5 s of wall time at speed-up 5; it then sprints 25 s of
    simulation): one LOST, one "heard again", nothing for vehicle 1."""
    mission = write_mission(tmp_path / "coord.toml",
                            COORD.replace("duration_s = 600.0", "duration_s = 45.0"))
    out = tmp_path / "run"
    code, _, err = run_cli("run", str(mission), "--out", str(out), "--speedup", "5",
                           "--base-port", "auto", "--no-plots", "--no-tlogs",
                           "--fault", "5:2:freeze", "--fault", "30:2:thaw")
    assert code == 0, err
    events = json.loads((out / "summary.json").read_text())["run"]["events"]
    kinds = [(e["kind"], e["vehicle"]) for e in events
             if e["kind"] in ("lost", "regained", "fault")]
    assert kinds == [("fault", 2), ("lost", 2), ("fault", 2), ("regained", 2)], kinds
    lost = next(e for e in events if e["kind"] == "lost")
    assert lost["period_s"] == pytest.approx(0.2, rel=0.05)
    assert lost["silence_s"] <= 2.0 * lost["period_s"], lost


# --------------------------------------------------------------------------------------
# 7. Validation
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", ["1e9", "0", "-3", "0.01", "inf", "nan"])
def test_speedup_out_of_range_refused_by_the_parser(value, tmp_path, capsys):
    mission = write_mission(tmp_path / "lone.toml", LONE)
    for cmd in (["run", str(mission), "--out", str(tmp_path / "o")], ["launch", str(mission)]):
        with pytest.raises(SystemExit) as ei:
            fleet_main(cmd + ["--speedup", value])
        assert ei.value.code == 2
        err = capsys.readouterr().err
        assert (f"fleet {cmd[0]}: error: argument --speedup: {value}: expected a speed-up "
                f"from {SPEEDUP_RANGE[0]:g} to {SPEEDUP_RANGE[1]:g} (simulation seconds per "
                "wall second)") in err, err
    assert not (tmp_path / "o").exists()


def test_run_options_speedup_range():
    with pytest.raises(ValueError) as ei:
        RunOptions(speedup=1e9)
    assert str(ei.value) == ("--speedup 1000000000.0: expected a speed-up from 0.1 to 100 "
                             "(simulation seconds per wall second)")
    assert RunOptions(speedup=100.0).speedup == 100.0 and RunOptions(speedup=0.1).speedup == 0.1


def test_duration_and_speed_bounds_named_by_the_validator(tmp_path):
    cases = [
        (LONE.replace("duration_s = 30.0", "duration_s = 1e12"),
         "mission.duration_s = 1000000000000.0: out of range; expected a number in "
         "(0, 86400] (s)"),
        (LONE.replace("speed_m_s = 1.0", "speed_m_s = -0.8"),
         "defaults.reference.speed_m_s = -0.8: out of range; expected a number >= 0 (m/s)"),
        (LONE.replace("speed_m_s = 1.0", "speed_profile = [[0, 1.0], [5, -0.2]]"),
         "defaults.reference.speed_profile[1] = [5.0, -0.2]: negative speed; expected "
         "speed >= 0 m/s"),
    ]
    for k, (text, message) in enumerate(cases):
        m = write_mission(tmp_path / f"m{k}.toml", text)
        code, out, err = run_cli("validate", str(m))
        assert code == 2 and err.strip() == f"fleet validate: error: {m}: {message}", err
    m = write_mission(tmp_path / "ok.toml", LONE)
    code, _, err = run_cli("run", str(m), "--out", str(tmp_path / "o"), "--duration", "1e12")
    assert code == 2 and "mission.duration_s = 1000000000000.0: invalid override; expected a " \
        "number in (0, 86400] (s)" in err, err
    assert not (tmp_path / "o").exists()


def _interrupt_inside(monkeypatch, module, name):
    """Make ``module.name`` send this process a SIGINT (a Ctrl-C) and then do its work."""
    real = getattr(module, name)
    calls = []

    def hooked(*a, **kw):
        calls.append(name)
        os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **kw)

    hooked.__wrapped__ = real
    monkeypatch.setattr(module, name, hooked)
    return calls


def _no_leftovers(parent: Path, out: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{out.name}."))


def test_ctrl_c_while_fleet_run_writes_leaves_nothing_half_written(tmp_path, tmpdir_isolated,
                                                                   monkeypatch):
    mission = write_mission(tmp_path / "lone.toml",
                            LONE.replace("duration_s = 30.0", "duration_s = 4.0"))
    out = tmp_path / "run"
    calls = _interrupt_inside(monkeypatch, report, "write_telemetry_csv")
    code, _, err = run_cli("run", str(mission), "--out", str(out), "--speedup", "10",
                           "--base-port", "auto", "--no-plots")
    assert calls == ["write_telemetry_csv"]
    assert code == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert err.strip().splitlines()[-1] == (
        "fleet run: error: interrupted (Ctrl-C) while writing the outputs: every vehicle "
        f"process was stopped; nothing was written to {out}")
    assert not out.exists() and _no_leftovers(tmp_path, out) == []
    assert run_dirs(tmpdir_isolated) == []
    # a Ctrl-C during the final swap is held: the outputs are whole, then exit 130
    monkeypatch.setattr(report, "write_telemetry_csv", report.write_telemetry_csv.__wrapped__)
    calls = _interrupt_inside(monkeypatch, gcs_cli, "_swap_into_place")
    code, _, err = run_cli("run", str(mission), "--out", str(out), "--speedup", "10",
                           "--base-port", "auto", "--no-plots")
    assert calls == ["_swap_into_place"] and code == 130, err
    assert err.strip().splitlines()[-1] == (
        f"fleet run: error: interrupted (Ctrl-C) after the outputs were written to {out}")
    assert sorted(p.name for p in out.iterdir()) == [
        "mission.toml", "summary.json", "telemetry.csv", "vehicle_1.tlog", "vehicle_2.tlog"]
    assert _no_leftovers(tmp_path, out) == [] and run_dirs(tmpdir_isolated) == []


def test_ctrl_c_while_fleet_sim_writes(tmp_path, monkeypatch):
    mission = write_mission(tmp_path / "lone.toml",
                            LONE.replace("duration_s = 30.0", "duration_s = 2.0"))
    out = tmp_path / "sim"
    _interrupt_inside(monkeypatch, report, "write_telemetry_csv")
    code, _, err = run_cli("sim", str(mission), "--out", str(out), "--no-plots", "--quiet")
    assert code == 130 and "Traceback" not in err
    assert err.strip() == f"fleet sim: error: interrupted (Ctrl-C): nothing was written to {out}"
    assert not out.exists() and _no_leftovers(tmp_path, out) == []


@contextlib.contextmanager
def _fleet_launch(mission: Path, runtime: Path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), AUV_FLEET_RUNTIME_DIR=str(runtime))
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "launch", str(mission),
                             "--base-port", "auto", "--speedup", "2"], cwd=str(ROOT), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ready = threading.Event()
    lines: list[str] = []

    def reader():
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("ready"):
                ready.set()

    threading.Thread(target=reader, daemon=True).start()
    try:
        assert ready.wait(60), "fleet launch did not become ready:\n" + "".join(lines)
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_second_launch_of_a_running_fleet_refused_and_a_dead_launch_reclaimed(
        tmp_path, monkeypatch):
    runtime = tmp_path / "runtime"
    monkeypatch.setenv("AUV_FLEET_RUNTIME_DIR", str(runtime))
    mission = write_mission(tmp_path / "lone.toml",
                            LONE.replace("duration_s = 30.0", "duration_s = 600.0"))
    reg_file = runtime / "fault-lone.json"
    with _fleet_launch(mission, runtime) as first:
        reg = json.loads(reg_file.read_text())
        assert reg["pid"] == first.pid and reg["state"] == "running"
        assert isinstance(reg["pid_start"], int)
        pids = [v["pid"] for v in reg["vehicles"].values()]
        ports = [v["port"] for v in reg["vehicles"].values()]
        code, out, err = run_cli("launch", str(mission), "--base-port", "auto")
        assert code == 1, err
        where = ", ".join(f"{vid} at {reg['vehicles'][vid]['endpoint']}" for vid in ("1", "2"))
        assert err.strip() == (
            f"fleet launch: error: fleet 'fault-lone' is already running: 'fleet launch' pid "
            f"{first.pid} ({mission}), vehicles {where} (registry {reg_file}); stop it first "
            f"(Ctrl-C in its terminal, or kill {first.pid}), or give this mission another "
            "[mission] name")
        assert json.loads(reg_file.read_text()) == reg        # the first fleet's, untouched
        code, out, err = run_cli("status", "--timeout", "10", "--json")
        assert code == 0 and [r["id"] for r in json.loads(out)] == [1, 2], out + err
        first.kill()                       # kill -9 of fleet launch: the vehicles go with it
        first.wait()
        assert _wait_until(lambda: all(gone(p) for p in pids), 5.0)
        assert _wait_until(lambda: all(port_free(p) for p in ports), 2.0)
        assert reg_file.is_file()          # left by the killed launch ...
        code, _, err = run_cli("status")
        assert code == 2 and "no running fleet found" in err
        assert not reg_file.exists()       # ... and reclaimed by the next command


@pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="needs pidfds (Linux 5.3+)")
def test_parent_watch_sleeps_until_the_launcher_exits(tmp_path):
    """The watch thread does not wake up while its launcher lives (it sleeps on a pidfd),
    and still sees the launcher go."""
    script = tmp_path / "child.py"
    script.write_text(
        "import os, sys, threading, time\n"
        "from vehicle_sim.parent_watch import watch_parent\n"
        "th = watch_parent()\n"
        "time.sleep(0.5)\n"
        "def wakes():\n"
        "    with open(f'/proc/self/task/{th.native_id}/status') as f:\n"
        "        return int(f.read().split('voluntary_ctxt_switches:')[1].split()[0])\n"
        "a = wakes(); time.sleep(2.0); b = wakes()\n"
        "print(b - a, flush=True)\n"
        "time.sleep(60)\n")
    launcher = tmp_path / "launcher.py"
    launcher.write_text(
        "import os, subprocess, sys\n"
        f"env = dict(os.environ, {PARENT_ENV}=str(os.getpid()))\n"
        "p = subprocess.Popen([sys.executable, sys.argv[1]], env=env, stdout=subprocess.PIPE,\n"
        "                     text=True)\n"
        "print(p.pid, p.stdout.readline().strip(), flush=True)\n"
        "os._exit(0)\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, str(launcher), str(script)], capture_output=True,
                         text=True, env=env, cwd=str(ROOT), timeout=60)
    child, wakes = (int(w) for w in out.stdout.split())
    try:
        assert wakes == 0                        # polling every POLL_S: 3-4 in these 2 s
        assert _wait_until(lambda: gone(child), 5.0), "the child outlived its launcher"
    finally:
        if not gone(child):
            os.kill(child, signal.SIGKILL)
