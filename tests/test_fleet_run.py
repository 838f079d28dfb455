"""``fleet run`` end to end: SITL processes over MAVLink and zenoh against ``fleet sim``.

Acceptance (issue 5): the three-AUV pipeline at speed-up 10 converges to the formation and
agrees with ``fleet sim`` (final formation error within 0.2 m); a killed or frozen vehicle
is marked lost within two heartbeat periods while the others keep formation among
themselves; with --restart it rejoins; Ctrl-C leaves no process and no port behind; a bad
mission or an unreachable vehicle gives a clear error and a non-zero exit.

Every run uses free ports (``--base-port auto``); every process is stopped on every exit
path (the supervisor's own guarantee, checked here by pid); waits have deadlines.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("zenoh")

from fleet.launcher import port_free  # noqa: E402

from _support import (EXAMPLES, LINE_FORMATION, ROOT, free_udp_port, gone, kinematic_mission,  # noqa: E402
                      run_cli, taken_udp_port, write_mission)

UNICYCLES = kinematic_mission(
    "uni-coord", 50.0, [(1, 0.0, -4.0), (2, -5.0, 0.0), (3, 5.0, 4.0)], extra=LINE_FORMATION)


def _summary(d: Path) -> dict:
    return json.loads((d / "summary.json").read_text())


def _events(summary: dict, kind: str) -> list[dict]:
    return [e for e in summary["run"]["events"] if e["kind"] == kind]


def _all_pids(summary: dict) -> list[int]:
    return [p for v in summary["vehicles"].values() for p in v.get("pids", [])]


@pytest.fixture
def unicycles(tmp_path):
    return write_mission(tmp_path / "uni.toml", UNICYCLES)


# --------------------------------------------------------------------------------------
# The acceptance case: three INFANTE AUVs on the pipeline
# --------------------------------------------------------------------------------------
def test_pipeline_fleet_run_agrees_with_fleet_sim(tmp_path):
    mission = EXAMPLES / "fleet_pipeline.toml"
    run_dir, sim_dir = tmp_path / "run", tmp_path / "sim"
    code, out, err = run_cli("run", str(mission), "--out", str(run_dir), "--speedup", "10",
                             "--base-port", "auto", "--duration", "130", "--no-plots")
    assert code == 0, err
    code, _, err = run_cli("sim", str(mission), "--out", str(sim_dir), "--duration", "130",
                           "--no-plots", "--quiet")
    assert code == 0, err
    run, sim = _summary(run_dir), _summary(sim_dir)
    fe_run = run["fleet"]["coordination"]["final_formation_error_m"]
    fe_sim = sim["fleet"]["coordination"]["final_formation_error_m"]
    # measured at t = 130 s: run 0.02-0.07 m over four runs, sim 0.015 m (records cross
    # processes one control period late; over the full 300 s with both pattern changes
    # the two agree within 0.01 m from t = 160 s on)
    # with one record / 2 s (the example's acoustic-grade link) the fleet is still closing
    # in at 130 s: measured 0.065 m on an idle machine, 0.151 m with three busy loops on
    # the two cores; fleet sim 0.071 m
    assert fe_run < 0.25, fe_run
    assert abs(fe_run - fe_sim) < 0.2, (fe_run, fe_sim)
    assert run["fleet"]["all_converged"] and sim["fleet"]["all_converged"]
    t_run = run["fleet"]["coordination"]["time_formation_error_below_0.5_m_s"]
    t_sim = sim["fleet"]["coordination"]["time_formation_error_below_0.5_m_s"]
    # one record per vehicle every 2 s: across processes the records' phase within the
    # period differs from the in-process run's, which moves this crossing time (measured
    # 104.0 and 99.0 s for fleet run against 105.1 s for fleet sim)
    assert abs(t_run - t_sim) < 10.0, (t_run, t_sim)
    assert run["run"]["runner"] == "sitl" and run["run"]["speedup"] == 10.0
    # coordination records crossed zenoh: 16 bytes each, one per vehicle every 2 s of
    # simulation time (the example's [channel] message_period_s): 8 B/s per vehicle
    assert run["fleet"]["coordination"]["mean_bytes_per_s_per_vehicle"] <= 8.5
    for vid in ("1", "2", "3"):
        v = run["vehicles"][vid]
        assert 0.9 * 130 / 2 < v["messages_heard_by_supervisor"] < 1.1 * 130 / 2 + 2
        assert v["bytes_heard_by_supervisor"] == 16 * v["messages_heard_by_supervisor"]
        assert v["final_mode"] == "COORDINATED"
        assert v["params_uploaded"] >= 10         # PF_* and CO_* gains, CRUISE_SPEED
    # the same telemetry contract as fleet sim, on the same log grid
    head_run = (run_dir / "telemetry.csv").read_text().splitlines()[0].split(",")
    head_sim = (sim_dir / "telemetry.csv").read_text().splitlines()[0].split(",")
    assert head_run[:18] == head_sim[:18]
    # a .tlog per vehicle that pymavlink reads
    from pymavlink import mavutil

    for vid in (1, 2, 3):
        conn = mavutil.mavlink_connection(str(run_dir / f"vehicle_{vid}.tlog"))
        n_hb = 0
        while True:
            m = conn.recv_match(type="HEARTBEAT")
            if m is None:
                break
            n_hb += m.get_srcSystem() == vid
        conn.close()
        assert n_hb >= 130, n_hb           # 1 Hz of simulation time
    assert all(gone(p) for p in _all_pids(run))


INDEPENDENT = kinematic_mission("three-lines", 20.0,
                                [(1, 0.0, -2.0), (2, 0.0, 0.5), (3, 0.0, 2.0)])


def test_independent_vehicles_match_fleet_sim_sample_by_sample(tmp_path):
    mission = write_mission(tmp_path / "lines.toml", INDEPENDENT)
    code, _, err = run_cli("run", str(mission), "--out", str(tmp_path / "run"), "--speedup",
                           "10", "--base-port", "auto", "--quiet")
    assert code == 0, err
    code, _, err = run_cli("sim", str(mission), "--out", str(tmp_path / "sim"), "--quiet")
    assert code == 0, err
    a = np.genfromtxt(tmp_path / "run" / "telemetry.csv", delimiter=",", names=True,
                      dtype=None, encoding="utf-8")
    b = np.genfromtxt(tmp_path / "sim" / "telemetry.csv", delimiter=",", names=True,
                      dtype=None, encoding="utf-8")
    n = 0
    for vid in (1, 2, 3):
        ra, rb = a[a["id"] == vid], b[b["id"] == vid]
        tb = {round(float(t), 6): i for i, t in enumerate(rb["t"])}
        for i, t in enumerate(ra["t"]):
            j = tb.get(round(float(t), 6))
            if j is None or not np.isfinite(ra["path_param"][i]):
                continue
            n += 1
            # measured: equal to 1e-6 m when the vehicle handled its MISSION_START and
            # the SYSTEM_TIME request in one window; one control period (0.04 m) if not
            for k in ("x", "y", "path_param"):
                assert abs(ra[k][i] - rb[k][j]) < 0.045, (vid, t, k, ra[k][i], rb[k][j])
            assert abs(ra["ye"][i] - rb["ye"][j]) < 0.01, (vid, t)
    assert n >= 3 * 95
    s = _summary(tmp_path / "run")
    assert sorted(p.name for p in (tmp_path / "run" / "plots").glob("*.png"))
    for vid in ("1", "2", "3"):
        assert s["vehicles"][vid]["converged"] and s["vehicles"][vid]["params_uploaded"] > 0


def test_pace_quantum_of_the_mission_no_false_lost_at_speedup_5(tmp_path):
    """``[sim] pace_quantum_s = 0.5`` at speed-up 5: each vehicle runs 2.5 s of simulation
    a wake, so its 1 Hz heartbeats come two or three at a time; the supervisor's
    heartbeat-period floor is the mission's quantum (fleet.speedup.heartbeat_floor_s), so
    no vehicle is marked lost, and the fleet still coordinates."""
    text = UNICYCLES.replace('plant = "kinematic"\n',
                             'plant = "kinematic"\npace_quantum_s = 0.5\n')
    assert text != UNICYCLES
    mission = write_mission(tmp_path / "slow-wake.toml", text)
    out = tmp_path / "run"
    code, _, err = run_cli("run", str(mission), "--out", str(out), "--speedup", "5",
                           "--base-port", "auto", "--duration", "30", "--no-plots", "--quiet")
    assert code == 0, err
    s = _summary(out)
    assert _events(s, "lost") == [], _events(s, "lost")
    for vid in ("1", "2", "3"):
        assert s["vehicles"][vid]["final_mode"] == "COORDINATED"
        assert s["vehicles"][vid]["messages_heard_by_supervisor"] >= 25   # 1 Hz, 30 s
    tel = np.genfromtxt(out / "telemetry.csv", delimiter=",", names=True, dtype=None,
                        encoding="utf-8")
    assert np.max(tel["formation_error"][tel["t"] == tel["t"].max()]) < 0.5
    assert all(gone(p) for p in _all_pids(s))


# --------------------------------------------------------------------------------------
# Faults
# --------------------------------------------------------------------------------------
# The two fault tests run at speed-up 5: a heartbeat period is then 200 ms of wall time and
# "lost within two periods" leaves the receive thread 40 ms of scheduling slack after the
# 1.8-period threshold (at 10x it was 20 ms, and CI once measured 2.07 periods).
def test_killed_vehicle_lost_within_two_periods_others_keep_formation(tmp_path, unicycles):
    out = tmp_path / "run"
    code, _, err = run_cli("run", str(unicycles), "--out", str(out), "--speedup", "5",
                           "--base-port", "auto", "--fault", "15:3:kill", "--no-plots",
                           "--quiet")
    assert code == 0, err
    s = _summary(out)
    lost = [e for e in _events(s, "lost") if e["vehicle"] == 3]
    assert len(lost) == 1 and not [e for e in _events(s, "regained") if e["vehicle"] == 3]
    assert lost[0]["silence_s"] <= 2.0 * lost[0]["period_s"], lost[0]
    assert _events(s, "exited")[0]["vehicle"] == 3
    assert s["vehicles"]["3"]["t_end_s"] < 17.0
    # vehicles 1 and 2 (still connected in the line graph) keep the formation
    tel = np.genfromtxt(out / "telemetry.csv", delimiter=",", names=True, dtype=None,
                        encoding="utf-8")
    # the last log tick both survivors reported (a vehicle lagging the fleet clock on a
    # loaded machine can miss the very last one), which must be at the end of the run
    t_common = min(tel["t"][tel["id"] == 1].max(), tel["t"][tel["id"] == 2].max())
    assert t_common >= tel["t"].max() - 0.5, (t_common, tel["t"].max())
    last = tel[(tel["t"] == t_common) & (tel["id"] != 3)]
    assert sorted(last["id"].tolist()) == [1, 2]
    assert np.max(last["formation_error"]) < 0.1, last["formation_error"]
    assert abs(last["path_param"][0] - last["path_param"][1]) < 0.1
    assert all(gone(p) for p in _all_pids(s))


def test_restarted_vehicle_rejoins_the_formation(tmp_path, unicycles):
    out = tmp_path / "run"
    code, _, err = run_cli("run", str(unicycles), "--out", str(out), "--speedup", "10",
                           "--base-port", "auto", "--fault", "10:2:kill", "--restart",
                           "--duration", "90", "--no-plots", "--quiet")
    assert code == 0, err
    s = _summary(out)
    assert s["vehicles"]["2"]["restarts"] == 1
    assert len(_events(s, "rejoined")) == 1
    assert s["vehicles"]["2"]["final_mode"] == "COORDINATED"
    # measured 0.0005-0.007 m at t = 90 s over three runs (the restarted vehicle starts
    # from its last state about 6 s of mission time after the kill: its process needs
    # about 0.6 s of wall time to start at speed-up 10; it joins the fleet's clock from
    # the supervisor's FRP records)
    assert s["fleet"]["coordination"]["final_formation_error_m"] < 0.1
    pids = s["vehicles"]["2"]["pids"]
    assert len(pids) == 2 and all(gone(p) for p in _all_pids(s))


def test_frozen_vehicle_lost_and_the_run_ends_cleanly(tmp_path, unicycles):
    out = tmp_path / "run"
    code, _, err = run_cli("run", str(unicycles), "--out", str(out), "--speedup", "5",
                           "--base-port", "auto", "--fault", "8:1:freeze", "--duration", "20",
                           "--no-plots", "--quiet")
    assert code == 0, err
    s = _summary(out)
    lost = [e for e in _events(s, "lost") if e["vehicle"] == 1]
    assert len(lost) == 1 and not [e for e in _events(s, "regained") if e["vehicle"] == 1]
    assert lost[0]["silence_s"] <= 2.0 * lost[0]["period_s"], lost[0]
    # frozen (SIGSTOP) when the fleet clock passed 8 s: its last sample is at most the
    # paced loop's lead (0.1 s of wall = 0.5 s of mission at 5x) and a log period after
    # the mission time it had reported then (on a starved machine the supervisor's tick
    # itself can come late: seen 13.2 s under busy loops on both cores)
    fault = _events(s, "fault")[0]
    assert fault["vehicle"] == 1 and fault["t_mission_s"] >= 6.0, fault
    assert s["vehicles"]["1"]["t_end_s"] <= fault["t_mission_s"] + 1.5, fault
    assert s["vehicles"]["1"]["t_end_s"] < 15.0
    assert s["vehicles"]["2"]["t_end_s"] >= 20.0 - 1e-6
    assert all(gone(p) for p in _all_pids(s))         # the frozen one was killed too


# --------------------------------------------------------------------------------------
# Ctrl-C, bad input
# --------------------------------------------------------------------------------------
def test_ctrl_c_leaves_no_process_and_no_port(tmp_path, unicycles):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "run", str(unicycles), "--out",
                             str(out), "--speedup", "2", "--base-port", "auto", "--duration",
                             "600"], cwd=str(ROOT), env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    started = threading.Event()

    def reader():
        for line in proc.stderr:
            lines.append(line)
            if "mission started" in line:
                started.set()

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    try:
        assert started.wait(60), "".join(lines)
        ready = next(line for line in lines if "answering" in line)
        ports = [int(p) for p in __import__("re").findall(r"@127\.0\.0\.1:(\d+)", ready)]
        pids = [int(p) for p in __import__("re").findall(r"pid (\d+)", ready)]
        assert len(ports) == 3 and len(pids) == 3
        proc.send_signal(signal.SIGINT)
        code = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    th.join(5)
    assert code == 130, "".join(lines)
    assert "interrupted" in "".join(lines)
    assert all(gone(p) for p in pids), pids
    assert all(port_free(p) for p in ports), ports
    assert not out.exists()


def test_bad_mission_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(UNICYCLES.replace('topology = "line"', 'topology = "mesh"'))
    code, _, err = run_cli("run", str(bad), "--out", str(tmp_path / "o"), "--base-port",
                           "auto")
    assert code == 2
    assert "graph.topology" in err and "mesh" in err
    assert not (tmp_path / "o").exists()


def test_port_taken_names_the_vehicle(tmp_path, unicycles):
    with taken_udp_port() as taken:
        base = taken - 2
        code, _, err = run_cli("run", str(unicycles), "--out", str(tmp_path / "o"),
                               "--base-port", str(base), "--speedup", "5")
    assert code == 1
    assert "vehicle 2" in err and str(base + 2) in err and "in use" in err
    assert not (tmp_path / "o").exists()


def test_unreachable_vehicle_is_named():
    p = free_udp_port()
    code, out, err = run_cli("status", "--vehicles", f"9=127.0.0.1:{p}", "--timeout", "0.5")
    assert code == 1
    assert f"vehicle 9: UNREACHABLE" in err and f"127.0.0.1:{p}" in err
