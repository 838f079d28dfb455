"""fleet.launcher: SITL children start, answer, and are gone (by pid, ports freed) on every
exit path: normal exit, an exception, a frozen child, a port clash, the parent killed."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

pytest.importorskip("pymavlink")

from comms.gcs import GroundStation  # noqa: E402
from fleet.launcher import FleetLauncher, LaunchError, port_free  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

MISSION = textwrap.dedent("""
    [mission]
    name = "launcher-test"
    duration_s = 30.0
    [sim]
    physics_dt_s = 0.02
    control_rate_hz = 25
    log_rate_hz = 5
    plant = "kinematic"
    [path]
    type = "line"
    [defaults]
    model = "unicycle-ch4"
    controller = "unicycle-pf"
    [[vehicle]]
    id = 1
    start = { x = 0.0, y = -2.0 }
    [[vehicle]]
    id = 2
    start = { x = 0.0, y = 0.0 }
    [[vehicle]]
    id = 3
    start = { x = 0.0, y = 2.0 }
""")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie still answers kill(0): check its state
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] == "Z"
    except OSError:
        return True


def _wait_until(cond, timeout: float) -> bool:
    ev = threading.Event()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        ev.wait(0.02)
    return cond()


@pytest.fixture
def mission_file(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(MISSION)
    return p


def test_start_answer_stop_and_ports_freed(mission_file):
    with FleetLauncher(mission_file, [1, 2, 3], speedup=5.0, base_port=None) as fl:
        eps = fl.endpoints()
        pids = fl.pids()
        assert sorted(pids) == [1, 2, 3] and len(set(eps.values())) == 3
        with GroundStation(eps, heartbeat_hz=5.0) as gcs:
            gcs.wait_heartbeats(timeout=20.0)
            assert all(gcs.vehicle(v).sysid == v for v in (1, 2, 3))
    assert all(_gone(p) for p in pids.values())
    assert all(port_free(port) for _, port in eps.values())


def test_exception_frozen_child_and_killed_child(mission_file):
    pids = {}
    eps = {}
    with pytest.raises(RuntimeError, match="boom"):
        with FleetLauncher(mission_file, [1, 2, 3], speedup=5.0, base_port=None,
                           grace_s=1.0) as fl:
            pids, eps = fl.pids(), fl.endpoints()
            assert fl.vehicles[2].freeze()
            fl.vehicles[3].kill()
            assert fl.exited() == [(3, -signal.SIGKILL)]
            assert fl.exited() == []          # reported once
            raise RuntimeError("boom")
    assert all(_gone(p) for p in pids.values())
    assert all(port_free(port) for _, port in eps.values())


def test_port_in_use_names_vehicle_and_leaves_nothing(mission_file):
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    base = s.getsockname()[1] - 2        # vehicle 2 would get the taken port
    try:
        fl = FleetLauncher(mission_file, [1, 2, 3], base_port=base)
        with pytest.raises(LaunchError) as ei:
            with fl:
                pass
        assert ei.value.vehicle_id == 2 and str(base + 2) in str(ei.value)
        assert "in use" in str(ei.value)
        assert all(_gone(p) for p in fl.pids().values())
        assert set(fl.pids()) == {1}
    finally:
        s.close()


def test_restart_same_port(mission_file):
    with FleetLauncher(mission_file, [1, 2], speedup=5.0, base_port=None) as fl:
        with GroundStation(fl.endpoints(), heartbeat_hz=5.0) as gcs:
            gcs.wait_heartbeats(timeout=20.0)
            old = fl.vehicles[2].pid
            fl.vehicles[2].kill()
            assert _wait_until(lambda: fl.exited() == [(2, -signal.SIGKILL)], 5.0)
            n0 = gcs.vehicle(2).heartbeats
            v = fl.restart(2)
            assert v.pid != old and v.starts == 2
            assert _wait_until(lambda: gcs.vehicle(2).heartbeats > n0, 20.0)


def test_children_die_with_a_killed_parent(mission_file, tmp_path):
    script = textwrap.dedent(f"""
        import json, sys, threading
        sys.path.insert(0, {ROOT!r})
        from fleet.launcher import FleetLauncher
        fl = FleetLauncher({str(mission_file)!r}, [1, 2], speedup=2.0, base_port=None)
        fl.__enter__()
        print(json.dumps(fl.pids()), flush=True)
        threading.Event().wait(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                              text=True)
    try:
        line = parent.stdout.readline()
        pids = [int(p) for p in json.loads(line).values()]
        assert len(pids) == 2 and not any(_gone(p) for p in pids)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        assert _wait_until(lambda: all(_gone(p) for p in pids), 10.0), pids
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
