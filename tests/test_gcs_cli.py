"""The ground-station CLI against a fleet started with ``fleet launch``: status, param
get/set/diff, mode, arm, start, stop, upload, watch; every vehicle's acknowledgement is
tracked and a failure names the vehicle and why. ``fleet launch`` runs as a real process
(SIGINT stops it: every vehicle process ends, the registry is removed)."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading

import pytest

pytest.importorskip("pymavlink")

from fleet.gcs_cli import parse_mode  # noqa: E402
from fleet.launcher import port_free  # noqa: E402

from _support import ROOT, gone, kinematic_mission, run_cli, write_mission  # noqa: E402

MISSION = kinematic_mission("cli-fleet", 600.0, [(1, 0.0, -3.0), (2, 0.0, 3.0)])


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    mission = write_mission(d / "m.toml", MISSION)
    runtime = d / "runtime"
    env = dict(os.environ, PYTHONPATH=str(ROOT), AUV_FLEET_RUNTIME_DIR=str(runtime))
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "launch", str(mission),
                             "--base-port", "auto", "--speedup", "5"], cwd=str(ROOT), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out: list[str] = []
    ready = threading.Event()

    def reader():
        for line in proc.stdout:
            out.append(line)
            if line.startswith("ready"):
                ready.set()

    threading.Thread(target=reader, daemon=True).start()
    old = os.environ.get("AUV_FLEET_RUNTIME_DIR")
    os.environ["AUV_FLEET_RUNTIME_DIR"] = str(runtime)
    try:
        if not ready.wait(60):
            proc.kill()
            pytest.fail("fleet launch did not become ready:\n" + "".join(out)
                        + proc.stderr.read())
        yield {"proc": proc, "out": out, "runtime": runtime, "mission": mission}
    finally:
        if old is None:
            os.environ.pop("AUV_FLEET_RUNTIME_DIR", None)
        else:
            os.environ["AUV_FLEET_RUNTIME_DIR"] = old
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_launch_prints_endpoints_and_writes_registry(launched):
    text = "".join(launched["out"])
    assert re.search(r"^\s+1\s+v1\s+udpin:127\.0\.0\.1:\d+\s+\d+$", text, re.M), text
    assert re.search(r"^\s+2\s+v2\s+udpin:127\.0\.0\.1:\d+\s+\d+$", text, re.M), text
    reg = json.loads((launched["runtime"] / "cli-fleet.json").read_text())
    assert sorted(reg["vehicles"]) == ["1", "2"]


def test_status_one_row_per_vehicle(launched):
    code, out, err = run_cli("status", "--json")
    assert code == 0, err
    rows = json.loads(out)
    assert [r["id"] for r in rows] == [1, 2]
    for r in rows:
        assert r["link"] == "ok" and r["mode"] == "PATH_FOLLOWING" and r["armed"] is False
        assert r["link_quality"] > 0.9 and r["last_heard_s"] < 2.0
        # the vehicle's own LATE_STEPS / STEPS: idle vehicles at real time keep pace. The
        # share is over the few periods since the vehicle started (17 in one run), the
        # first of which run while the interpreter warms up: 2 of 17 were late on a loaded
        # 2-core machine, so the bound is a quarter, not a tenth
        assert 0.0 <= r["late_steps_share"] < 0.25, r
    assert rows[0]["y_m"] == pytest.approx(-3.0, abs=0.01)
    code, out, _ = run_cli("status")
    head = out.splitlines()[0].split()
    assert code == 0 and head[:3] == ["id", "link", "mode"] and head[-1] == "late"
    assert re.search(r"\d+\.\d%$", out.splitlines()[1]), out
    assert len(out.splitlines()) == 3


def test_param_get_set_diff_and_refusal(launched):
    code, out, err = run_cli("param", "get", "CRUISE_SPEED", "FS_GCS_TIMEOUT")
    assert code == 0, err
    assert "vehicle 1: CRUISE_SPEED = 1  FS_GCS_TIMEOUT = 5" in out
    code, out, err = run_cli("param", "set", "FS_GCS_TIMEOUT", "7.5", "--id", "2")
    assert code == 0 and "vehicle 2: OK: FS_GCS_TIMEOUT = 7.5" in out
    code, out, err = run_cli("param", "diff")
    assert code == 0, err
    line = next(ln for ln in out.splitlines() if ln.startswith("FS_GCS_TIMEOUT"))
    assert line.split()[1:] == ["5", "7.5"]
    code, out, err = run_cli("param", "set", "CRUISE_SPEED", "99")
    assert code == 1
    assert "vehicle 1: FAILED: parameter CRUISE_SPEED = 99.0 refused, kept 1" in out
    assert "out of range" in out and "vehicle 2: FAILED" in out
    parm = launched["mission"].parent / "ref.parm"
    parm.write_text("FS_GCS_TIMEOUT 7.5\nCRUISE_SPEED 1.0\n")
    code, out, err = run_cli("param", "diff", "--file", str(parm))
    assert code == 0 and "FS_GCS_TIMEOUT" in out and "CRUISE_SPEED" not in out
    run_cli("param", "set", "FS_GCS_TIMEOUT", "5", "--id", "2")


def test_mode_arm_start_stop(launched):
    code, out, err = run_cli("mode", "abort", "--id", "1")
    assert code == 0 and "vehicle 1: OK: mode ABORT" in out
    code, out, err = run_cli("arm", "--id", "1")
    assert code == 1
    assert "vehicle 1: FAILED: MAV_CMD_COMPONENT_ARM_DISARM DENIED" in out and "ABORT" in out
    code, out, err = run_cli("mode", "pf")
    assert code == 0 and out.count("OK: mode PATH_FOLLOWING") == 2
    code, out, err = run_cli("arm")
    assert code == 0 and out.count("OK: armed") == 2
    code, out, err = run_cli("start")
    assert code == 0 and out.count("OK: mission started") == 2
    code, out, err = run_cli("status", "--json")
    rows = json.loads(out)
    assert all(r["armed"] and r["mode"] == "PATH_FOLLOWING" for r in rows)
    code, out, err = run_cli("stop", "--disarm")
    assert code == 0 and out.count("OK: holding and disarmed") == 2
    code, out, err = run_cli("status", "--json")
    assert all(r["mode"] == "HOLD" and not r["armed"] for r in json.loads(out))


def test_upload_waypoints_and_refused_file(launched, tmp_path):
    code, out, err = run_cli("upload", "--id", "2", "--waypoints", "0,0", "20,0", "20,15",
                             "--speed", "0.8")
    assert code == 0, out + err
    assert "vehicle 2: OK: 4 mission item(s) uploaded and read back" in out
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t0\t1\t21\t0\t0\t0\t0\t0\t0\t0\t1\n")     # NAV_LAND
    code, out, err = run_cli("upload", "--id", "1", "--file", str(bad))
    assert code == 1
    assert "vehicle 1: FAILED: mission upload refused: MAV_MISSION_UNSUPPORTED" in out


def test_watch_redraws(launched):
    code, out, err = run_cli("watch", "--count", "2", "--interval", "0.1")
    assert code == 0 and out.count("id    link") == 2


def test_targets_errors():
    code, _, err = run_cli("status", "--fleet", "nope")
    assert code == 2 and "no such running fleet" in err
    code, _, err = run_cli("mode", "sideways", "--vehicles", "1")
    assert code == 2 and "mode 'sideways'" in err
    assert parse_mode("PF") == 3 and parse_mode("path-tracking") == 4 and parse_mode("9") == 9


def test_sigint_stops_the_fleet(launched):
    proc = launched["proc"]
    reg = json.loads((launched["runtime"] / "cli-fleet.json").read_text())
    pids = [v["pid"] for v in reg["vehicles"].values()]
    ports = [v["port"] for v in reg["vehicles"].values()]
    proc.send_signal(signal.SIGINT)
    assert proc.wait(30) == 0
    assert all(gone(p) for p in pids)
    assert all(port_free(p) for p in ports)
    assert not (launched["runtime"] / "cli-fleet.json").exists()
    code, _, err = run_cli("status")
    assert code == 2 and "no running fleet found" in err


def test_stop_shutdown_ends_a_launched_fleet(tmp_path, monkeypatch):
    """``fleet stop --shutdown``: HOLD and disarm each vehicle, then SIGTERM to the
    registry's ``fleet launch``, which stops every vehicle process and removes the
    registry; refused (exit 2) for targets that are not a launched fleet."""
    runtime = tmp_path / "runtime"
    monkeypatch.setenv("AUV_FLEET_RUNTIME_DIR", str(runtime))
    mission = write_mission(tmp_path / "m.toml", kinematic_mission(
        "shutdown-fleet", 600.0, [(1, 0.0, -3.0), (2, 0.0, 3.0)]))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "launch", str(mission),
                             "--base-port", "auto", "--speedup", "5"], cwd=str(ROOT), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:
            if line.startswith("ready"):
                break
        reg = json.loads((runtime / "shutdown-fleet.json").read_text())
        pids = [v["pid"] for v in reg["vehicles"].values()]
        code, _, err = run_cli("stop", "--shutdown", "--vehicles", "1")
        assert code == 2 and "--shutdown ends a fleet started by 'fleet launch'" in err
        code, out, err = run_cli("stop", "--shutdown")
        assert code == 0, out + err
        assert out.count(": OK: holding and disarmed") == 2, out
        assert f"its 'fleet launch' (pid {proc.pid}) ended, every vehicle process " \
               "stopped" in out, out
        assert proc.wait(5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert all(gone(p) for p in pids)
    assert not (runtime / "shutdown-fleet.json").exists()
