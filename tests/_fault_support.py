"""Fault injection on ``fleet run`` (shared by tests/test_fault_fleet.py and
bench/bench_orphans.py): SIGKILL the supervisor at a chosen phase, optionally with one of
its vehicles stopped (SIGSTOP), and count what it left: vehicle processes still running
(orphans), vehicle UDP ports still bound, and its temporary run directories.

A vehicle is recognised as the killed supervisor's by its environment
(``AUV_FLEET_PARENT_PID``, :mod:`vehicle_sim.parent_watch`), so a vehicle started a moment
before the kill is counted even if it was never announced.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from fleet.launcher import port_free
from fleet.supervisor import RUN_DIR_PREFIX
from vehicle_sim.parent_watch import PARENT_ENV

ROOT = Path(__file__).resolve().parent.parent
#: ``fleet run``'s "ready" event: ``1@127.0.0.1:PORT (pid N)`` per vehicle.
_READY = re.compile(r"(\d+)@127\.0\.0\.1:(\d+) \(pid (\d+)\)")
PHASES = ("startup", "ready", "supervising")


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def launched_by(parent_pid: int) -> list[int]:
    """Live processes whose environment names ``parent_pid`` as their launcher."""
    tag = f"{PARENT_ENV}={parent_pid}".encode()
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/environ", "rb") as fh:
                env = fh.read().split(b"\0")
        except OSError:
            continue
        if tag in env and _alive(int(d)):
            out.append(int(d))
    return out


def mavlink_port(pid: int) -> int | None:
    """The UDP port a vehicle process was told to listen on (its ``--mavlink``)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            argv = fh.read().decode(errors="replace").split("\0")
    except OSError:
        return None
    if "--mavlink" in argv:
        return int(argv[argv.index("--mavlink") + 1].rsplit(":", 1)[1])
    return None


@dataclass
class Trial:
    """What one SIGKILL of ``fleet run`` left behind."""

    phase: str
    stopped_vehicle: int | None
    vehicle_pids: list[int] = field(default_factory=list)
    ports: list[int] = field(default_factory=list)
    orphans: list[int] = field(default_factory=list)
    bound_ports: list[int] = field(default_factory=list)
    gone_after_s: float | None = None
    stderr: str = ""


def sigkill_trial(mission: Path, out: Path, tmpdir: Path, phase: str, *,
                  stop_vehicle: bool = False, n_vehicles: int = 2, speedup: float = 5.0,
                  timeout_s: float = 60.0, settle_s: float = 10.0) -> Trial:
    """Start ``fleet run MISSION`` (temporary files under ``tmpdir``), SIGKILL it at
    ``phase`` (``startup``: its vehicles exist; ``ready``: they answer; ``supervising``:
    the mission started), with the first vehicle SIGSTOPped just before when
    ``stop_vehicle``; then wait up to ``settle_s`` for its vehicles to end and their
    ports to be released."""
    if phase not in PHASES:
        raise ValueError(f"phase {phase!r}: expected one of {PHASES}")
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmpdir))
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "run", str(mission), "--out",
                             str(out), "--base-port", "auto", "--speedup", repr(speedup),
                             "--no-plots", "--no-tlogs"],
                            cwd=str(ROOT), env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    seen = {"ready": threading.Event(), "supervising": threading.Event()}

    def reader():
        for line in proc.stderr:
            lines.append(line)
            if "answering:" in line:
                seen["ready"].set()
            elif "mission started" in line:
                seen["supervising"].set()

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    trial = Trial(phase, None)
    pids: list[int] = []
    try:
        deadline = time.monotonic() + timeout_s
        tick = threading.Event()
        while time.monotonic() < deadline and proc.poll() is None:
            pids = launched_by(proc.pid)
            if phase == "startup" and len(pids) >= n_vehicles:
                break
            if phase != "startup" and seen[phase].is_set():
                break
            tick.wait(0.01)
        else:
            raise AssertionError(f"fleet run never reached {phase!r} (exit "
                                 f"{proc.poll()}):\n" + "".join(lines))
        pids = sorted(set(launched_by(proc.pid)))
        trial.vehicle_pids = pids
        trial.ports = [p for p in (mavlink_port(pid) for pid in pids) if p is not None]
        if stop_vehicle and pids:
            os.kill(pids[0], signal.SIGSTOP)
            trial.stopped_vehicle = pids[0]
        proc.kill()
        proc.wait()
        t0 = time.monotonic()
        end = t0 + settle_s
        while time.monotonic() < end:
            left = launched_by(proc.pid)
            if not left and all(port_free(p) for p in trial.ports):
                trial.gone_after_s = time.monotonic() - t0
                break
            tick.wait(0.01)
        trial.orphans = launched_by(proc.pid)
        trial.bound_ports = [p for p in trial.ports if not port_free(p)]
        return trial
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in launched_by(proc.pid):       # never leave one (ours by its environment)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        th.join(2.0)
        trial.stderr = "".join(lines)


def run_dirs(tmpdir: Path) -> list[Path]:
    """The ``fleet run`` temporary run directories under ``tmpdir``."""
    return sorted(tmpdir.glob(RUN_DIR_PREFIX + "*"))
