"""Standard ground stations drive a real ``auv-sitl`` over UDP on loopback.

- MAVProxy (``mavproxy.py``, driven through its stdin, modules param, mode, wp, arm,
  cmdlong, misc): connect, list and set a float and an integer parameter, set each mode
  by name and read it back, arm and disarm, upload, download and clear a mission, start
  it, hold.
- MAVSDK-Python (the ``mavsdk`` wheel, libmavsdk in a child process:
  tests/_peer_mavsdk.py): the same, except what MAVSDK itself cannot do for an ArduPilot
  submarine (setting a mode: its hold() and start_mission()), which is an xfail naming
  MAVSDK's bug.
- pymavlink's ``mavlogdump.py`` and ``mavloss.py`` read the ``.tlog`` files of a ``fleet
  run``: 0 bad frames, 0 % loss in both directions.

The conventions these rely on are docs/mavlink.md's "Ground stations" section; the
message-level checks are tests/test_peer_conventions.py. A peer that is not installed
skips its tests with the reason (``pip install MAVProxy mavsdk``, the ``test`` extra).
Every process started here is stopped by pid on every exit path.
"""
from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from comms.gcs import mavlink
from vehicle_sim.process import SitlProcess

from _support import ROOT, kinematic_mission, run_cli, write_mission

M = mavlink
BIN = Path(sys.executable).parent
MAVPROXY = shutil.which("mavproxy.py", path=str(BIN)) or shutil.which("mavproxy.py")
#: Found, not imported: libmavsdk runs only in the driver's own process.
HAS_MAVSDK = importlib.util.find_spec("mavsdk") is not None

#: The modes a ground station names with ArduSub's table, and ours behind them.
#: (Each a change from the one before: the vehicle reports a change of mode.)
NAMED_MODES = (("POSHOLD", 16, "HOLD"), ("SURFACE", 9, "ABORT"), ("MANUAL", 19, "IDLE"),
               ("AUTO", 3, "PATH_FOLLOWING"), ("GUIDED", 4, "PATH_TRACKING"))

#: QGC WPL 110: a global-frame file (MAVProxy multiplies x/y by 1e7 in every frame, so a
#: MAV_FRAME_LOCAL_NED file only loads right with x/y in kilometres; docs/mavlink.md).
WPL = """QGC WPL 110
0\t1\t3\t16\t0\t0\t0\t0\t0.000000\t0.000000\t0.000000\t1
1\t0\t3\t16\t0\t0\t0\t0\t0.000180\t0.000000\t0.000000\t1
2\t0\t3\t16\t0\t0\t0\t0\t0.000180\t0.000180\t0.000000\t1
"""


def _stop(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """End a child we started: wait for it, then SIGKILL it by its pid."""
    if proc.poll() is None:
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class MavProxy:
    """``mavproxy.py`` as a child process, fed commands on stdin; its output collected
    line by line (a reader thread) for :meth:`expect`."""

    def __init__(self, port: int, sysid: int, cwd: Path) -> None:
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(
            [MAVPROXY, "--master", f"udpout:127.0.0.1:{port}", "--no-state",
             "--target-system", str(sysid), "--heartbeat-rate", "2",
             # no ftp module: MAVProxy tries MAVFTP before every parameter fetch
             "--default-modules", "param,mode,wp,arm,cmdlong,misc"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            cwd=cwd, text=True, bufsize=1)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.lines)

    def send(self, command: str) -> int:
        """Type ``command``; the mark of the output that follows it."""
        n = self.mark()
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return n

    def expect(self, pattern: str, since: int = 0, timeout: float = 10.0) -> re.Match:
        """The first line from ``since`` on that matches ``pattern`` (waits for it)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                while i < len(self.lines):
                    m = rx.search(self.lines[i])
                    i += 1
                    if m:
                        return m
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    tail = "\n".join(self.lines[since:][-30:])
                    raise AssertionError(f"MAVProxy: no line matching {pattern!r} in "
                                         f"{timeout:g} s; output since:\n{tail}")
                self._cond.wait(left)

    def poll(self, command: str, pattern: str, timeout: float = 10.0) -> re.Match:
        """Type ``command`` again until its answer matches ``pattern`` (a parameter set
        is confirmed by the vehicle's PARAM_VALUE a moment later; ``status MSG`` shows
        the last MSG received, which may be older than a change)."""
        deadline = time.monotonic() + timeout
        while True:
            n = self.send(command)
            try:
                return self.expect(pattern, n, timeout=1.0)
            except AssertionError:
                if time.monotonic() > deadline:
                    raise

    def param_becomes(self, name: str, pattern: str) -> None:
        self.poll(f"param show {name}", rf"^(\S+> )*{name}\s+{pattern}$")

    def text(self, since: int = 0) -> str:
        with self._cond:
            return "\n".join(self.lines[since:])

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                self.proc.stdin.close()           # EOF: MAVProxy unloads and exits
        except OSError:
            pass
        _stop(self.proc)


# --------------------------------------------------------------------------------------
# MAVProxy
# --------------------------------------------------------------------------------------
@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (pip install MAVProxy)")
def test_mavproxy_drives_the_vehicle(tmp_path):
    vid = 31
    (tmp_path / "m.txt").write_text(WPL)
    with SitlProcess(vid, speedup=2.0) as v:
        mp = MavProxy(v.port, vid, tmp_path)
        try:
            mp.expect(r"Detected vehicle 31:1", timeout=20)
            mp.expect(r"Mode MANUAL")                       # a fresh vehicle: IDLE
            # parameters: the whole list, then a float and an integer set and read back
            n = mp.send("param fetch")
            got = mp.expect(r"Received (\d+) parameters", n, timeout=20)
            assert int(got.group(1)) >= 14
            mp.param_becomes("FS_GCS_ACTION", r"0\.0")
            mp.send("param set FS_GCS_ACTION 1")            # sent as REAL32 1.0, C-cast
            mp.param_becomes("FS_GCS_ACTION", r"1\.0")
            mp.send("param set FS_GCS_TIMEOUT 7.5")
            mp.param_becomes("FS_GCS_TIMEOUT", r"7\.5")
            assert "Parameter refused" not in mp.text()
            # arming, with the checks MAVProxy reads (ARMING_CHECK = 1: all on)
            n = mp.send("arm throttle")
            mp.expect(r"^ARMED|ARMED$", n)
            mp.expect(r"Armed in IDLE", n)
            n = mp.send("disarm")
            mp.expect(r"DISARMED", n)
            assert "Arming checks disabled" not in mp.text()
            # a mission: upload, download (the same three items), then each mode by name
            n = mp.send("wp load m.txt")
            mp.expect(r"Mission accepted: 3 waypoints, 40 m", n)
            mp.expect(r"MISSION_ACK.*ACCEPTED", n)
            n = mp.send("wp list")
            mp.expect(r"Requesting 3 waypoints", n)
            mp.expect(r"^16 3 0\.0001800000 0\.0001800000 ", n)
            for name, number, ours in NAMED_MODES:
                n = mp.send(f"mode {name}")
                mp.expect(rf"Mode {ours} \(GCS\)", n)        # the vehicle's own report
                mp.expect(rf"{name}> |Mode {name}$", n)      # MAVProxy's name for it
                mp.poll("status HEARTBEAT", rf"custom_mode : {number},")
            # start: AUTO, armed; it runs (MISSION_CURRENT ACTIVE, in mission mode)
            mp.send("mode AUTO")
            n = mp.send("arm throttle")
            mp.expect(r"Armed in PATH_FOLLOWING", n)
            mp.expect(r"waypoint 1", n)
            mp.poll("status MISSION_CURRENT", r"mission_state : 3, mission_mode : 1")
            # hold: POSHOLD stops it (PAUSED, not in mission mode)
            n = mp.send("mode POSHOLD")
            mp.expect(r"Mode HOLD \(GCS\)", n)
            mp.poll("status MISSION_CURRENT", r"mission_state : 4, mission_mode : 2")
            n = mp.send("disarm")
            mp.expect(r"DISARMED", n)
            # an ArduSub mode this vehicle does not have: refused, with the reason
            n = mp.send("mode ACRO")
            mp.expect(r"DO_SET_MODE: DENIED", n)
            mp.expect(r"unknown custom mode 1 \(one of 19 16 30 3 4 31 9 32\)", n)
            # the two laws ArduSub has no name for: by number, shown as Mode(N)
            n = mp.send("mode 30")
            mp.expect(r"Mode TRAJECTORY_TRACKING \(GCS\)", n)
            mp.expect(r"Mode\(30\)", n)
            # clear
            n = mp.send("wp clear")
            mp.expect(r"Mission cleared", n)
            n = mp.send("wp list")
            mp.expect(r"Requesting 0 waypoints", n)
            # home: MAVProxy polls GET_HOME_POSITION; never refused now
            assert "GET_HOME_POSITION: UNSUPPORTED" not in mp.text()
            assert "UNSUPPORTED" not in mp.text(), mp.text()
        finally:
            mp.close()
    assert mp.proc.returncode is not None


# --------------------------------------------------------------------------------------
# MAVSDK
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mavsdk_run():
    """One MAVSDK session with a vehicle (tests/_peer_mavsdk.py): its steps by name."""
    if not HAS_MAVSDK:
        pytest.skip("MAVSDK-Python not installed (pip install mavsdk)")
    vid = 32
    with SitlProcess(vid, speedup=1.0) as v:
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + str(ROOT / "tests"))
        proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "_peer_mavsdk.py"),
                                 str(v.port), str(vid)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        finally:
            _stop(proc)
    steps = {}
    for line in out.splitlines():
        if line.startswith("{"):
            d = json.loads(line)
            steps[d.pop("step")] = d
    assert "done" in steps, f"MAVSDK driver did not finish:\n{out}\n{err[-3000:]}"
    steps["_log"] = err
    return steps


def test_mavsdk_connects_and_reads_and_writes_parameters(mavsdk_run):
    s = mavsdk_run
    assert s["connect"]["sysid"] == 32
    assert s["connect"]["autopilot"] == 2            # mavsdk Autopilot.ARDUPILOT: C-cast
    # integers read as integers (bytewise for a GENERIC autopilot: 1065353216 for 1)
    assert s["list"]["ints"]["FENCE_ENABLE"] == 1 and s["list"]["ints"]["ARMING_CHECK"] == 1
    assert s["list"]["floats"]["FENCE_RADIUS"] == 1000.0
    assert s["set_int"]["result"] == "1" and s["get_int"]["result"] == "2"   # 1 = SUCCESS
    assert s["set_float"]["result"] == "1" and s["get_float"]["result"] == "6.5"
    assert s["set_int_back"]["result"] == "1"


def test_mavsdk_health_home_and_mode_names(mavsdk_run):
    s = mavsdk_run
    h = s["health"]
    assert h["is_armable"] and h["is_home_position_ok"] and h["is_local_position_ok"]
    assert not h["is_global_position_ok"]            # no GPS claimed (none is sent)
    assert (s["home"]["lat"], s["home"]["lon"]) == (0.0, 0.0)
    # MAVSDK decodes an ArduPilot submarine's custom_mode with ArduCopter's table
    # (flight_mode.cpp): the names it shows for ours, documented in docs/mavlink.md
    assert s["modes"]["seen"] == {"16": [0, "POSCTL"], "19": [0, "UNKNOWN"],
                                  "9": [0, "LAND"], "3": [0, "MISSION"],
                                  "4": [0, "OFFBOARD"]}
    # MAVSDK asks for EXTENDED_SYS_STATE at connect (SET_MESSAGE_INTERVAL 245); it used to
    # be refused with a WARNING "message 245 is not a telemetry stream of this vehicle"
    assert "message 245" not in s["_log"] and "warning" not in s["_log"].lower(), s["_log"]


def test_mavsdk_arms_and_uploads_downloads_and_clears_a_mission(mavsdk_run):
    s = mavsdk_run
    assert s["arm"]["result"] == "1" and s["armed"]["armed"] is True
    assert s["disarm"]["result"] == "1" and s["disarmed"]["armed"] is False
    assert s["upload"]["result"] == "1"
    got = s["downloaded"]["items"]
    assert [[round(a, 7), round(b, 7)] for a, b in got] == [[0.00018, 0.0],
                                                            [0.00018, 0.00018]]
    assert s["clear"]["result"] == "1" and s["downloaded_after_clear"]["items"] == 0


@pytest.mark.xfail(strict=True, reason=(
    "MAVSDK 4.1.0 bug: it decodes an ArduPilot MAV_TYPE_SUBMARINE heartbeat (copter "
    "table) but cannot encode any mode for it: SystemImpl::make_command_ardupilot_mode "
    "has no branch for MAV_TYPE_SUBMARINE ('Cannot translate flight mode to ArduPilot "
    "mode, for MAV_TYPE: 12'), so hold(), start_mission() and set_flight_mode() fail "
    "with UNKNOWN before anything is sent"))
def test_mavsdk_starts_the_mission_and_holds(mavsdk_run):
    s = mavsdk_run
    assert "error" not in s["start_mission"], s["start_mission"]
    assert s["after_start"]["flight_mode"] == "MISSION"
    assert "error" not in s["hold"], s["hold"]
    assert s["after_hold"]["flight_mode"] in ("HOLD", "POSCTL")


def test_mavsdk_mode_failure_is_mavsdks_own(mavsdk_run):
    """What the xfail above names: the failure happens inside MAVSDK, not at the vehicle."""
    s = mavsdk_run
    assert s["start_mission"]["error"].startswith("UNKNOWN")
    assert s["hold"]["error"].startswith("UNKNOWN")
    assert s["_log"].count("Cannot translate flight mode to ArduPilot mode, for MAV_TYPE: 12") == 2


# --------------------------------------------------------------------------------------
# pymavlink's log tools on a fleet run's tlogs
# --------------------------------------------------------------------------------------
def test_mavlogdump_and_mavloss_read_fleet_run_tlogs(tmp_path):
    pytest.importorskip("zenoh")
    if not ((BIN / "mavloss.py").exists() and (BIN / "mavlogdump.py").exists()):
        pytest.skip(f"pymavlink's mavloss.py / mavlogdump.py not in {BIN}")
    mission = write_mission(tmp_path / "lines.toml",
                            kinematic_mission("two-lines", 10.0, [(1, 0.0, -2.0), (2, 0.0, 2.0)]))
    out = tmp_path / "run"
    code, _, err = run_cli("run", str(mission), "--out", str(out), "--speedup", "10",
                           "--base-port", "auto", "--quiet", "--no-plots")
    assert code == 0, err
    for vid in (1, 2):
        tlog = out / f"vehicle_{vid}.tlog"
        r = subprocess.run([sys.executable, str(BIN / "mavloss.py"), str(tlog)],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, r.stderr
        rows = {tuple(int(x) for x in ln.split()[:2]): ln.split()[2:]
                for ln in r.stdout.splitlines() if re.match(r"^\s*\d+\s+\d+\s+\d+", ln)}
        # the vehicle (id, 1) and the supervisor (255, 190): each numbered on its own
        # link, so nothing "lost" (20.8 % of the supervisor's frames with one counter)
        assert set(rows) == {(vid, 1), (255, 190)}, r.stdout
        for src, (packets, lost, pct) in rows.items():
            assert int(packets) > 0 and int(lost) == 0 and pct == "0.0%", (src, r.stdout)
        assert re.search(r"Total: \d+ packets, 0 lost 0.0%", r.stdout), r.stdout
        r = subprocess.run([sys.executable, str(BIN / "mavlogdump.py"), str(tlog)],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.splitlines()
        total = sum(int(p) for p, _, _ in rows.values())
        assert sum("BAD_DATA" in ln for ln in lines) == 0
        assert len([ln for ln in lines if ": " in ln]) == total
