"""fleet.launcher: SITL children start, answer, and are gone (by pid, ports freed) on every
exit path: normal exit, an exception, a frozen child, a port clash, the parent killed."""
from __future__ import annotations

import json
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

from _support import ROOT, gone, kinematic_mission, taken_udp_port, write_mission  # noqa: E402

MISSION = kinematic_mission("launcher-test", 30.0,
                            [(1, 0.0, -2.0), (2, 0.0, 0.0), (3, 0.0, 2.0)], speed_m_s=None)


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
    return write_mission(tmp_path / "m.toml", MISSION)


def test_start_answer_stop_and_ports_freed(mission_file):
    with FleetLauncher(mission_file, [1, 2, 3], speedup=5.0, base_port=None) as fl:
        eps = fl.endpoints()
        pids = fl.pids()
        assert sorted(pids) == [1, 2, 3] and len(set(eps.values())) == 3
        with GroundStation(eps, heartbeat_hz=5.0) as gcs:
            gcs.wait_heartbeats(timeout=20.0)
            assert all(gcs.vehicle(v).sysid == v for v in (1, 2, 3))
    assert all(gone(p) for p in pids.values())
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
    assert all(gone(p) for p in pids.values())
    assert all(port_free(port) for _, port in eps.values())


def test_port_in_use_names_vehicle_and_leaves_nothing(mission_file):
    with taken_udp_port() as taken:
        base = taken - 2                 # vehicle 2 would get the taken port
        fl = FleetLauncher(mission_file, [1, 2, 3], base_port=base)
        with pytest.raises(LaunchError) as ei:
            with fl:
                pass
        assert ei.value.vehicle_id == 2 and str(base + 2) in str(ei.value)
        assert "in use" in str(ei.value)
        assert all(gone(p) for p in fl.pids().values())
        assert set(fl.pids()) == {1}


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
        sys.path.insert(0, {str(ROOT)!r})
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
        assert len(pids) == 2 and not any(gone(p) for p in pids)
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        assert _wait_until(lambda: all(gone(p) for p in pids), 10.0), pids
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
