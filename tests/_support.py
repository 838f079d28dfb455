"""One copy of the helpers the end-to-end tests share (imported explicitly: ``from _support
import ...``; pytest puts tests/ on sys.path).

- ``kinematic_mission``: the TOML text of a small kinematic-unicycle mission on a line;
- ``write_mission``: that text in a file, for a fixture;
- ``gone``: whether a process has ended (no such pid, or a zombie);
- ``taken_udp_port``: a loopback UDP port held open for the ``with`` block;
- ``free_udp_port``: a loopback UDP port that was free a moment ago (nobody answers there);
- ``run_cli``: ``fleet`` in this process, its exit code, stdout and stderr;
- ``sitl_gcs``: the body of a fixture: a comms.gcs vehicle session with a SITL vehicle;
- ``heartbeat_period``: a comms.gcs link's heartbeat period once enough have been heard.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import socket
import textwrap
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path

from comms.gcs import vehicle_session

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


# --------------------------------------------------------------------------------------
# Missions
# --------------------------------------------------------------------------------------
def _toml_value(v: object) -> str:
    """A string (JSON's quoting is TOML's basic string), an int or a float (repr)."""
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return repr(v)
    raise TypeError(f"no TOML form here for {v!r}")


def _block(text: str) -> list[str]:
    text = textwrap.dedent(text).strip("\n")
    return text.splitlines() if text else []


#: A decentralized PF formation in line on a line graph (append to a kinematic_mission).
LINE_FORMATION = """
    [formation]
    law = "decentralized-pf"
    pattern = "in-line"
    spacing_m = 4.0
    [formation.gains]
    speed_m_s = 1.0
    u_min_m_s = 0.5
    u_max_m_s = 1.5
    [graph]
    topology = "line"
"""


def kinematic_mission(name: str, duration_s: float,
                      vehicles: Iterable[Sequence[object]], *, path: str = "",
                      speed_m_s: float | None = 1.0, extra: str = "") -> str:
    """The TOML text of a kinematic-unicycle mission on a straight-line path.

    ``vehicles``: ``(id, x, y)`` tuples, or ``(id, x, y, {"psi": .., "u": ..})`` for more
    start keys (in the order given). ``path``: more keys of the ``[path]`` table (TOML
    lines). ``speed_m_s``: the ``[defaults.reference]`` speed (``None``: no such table).
    ``extra``: whole sections placed before the vehicles ([formation], [graph],
    [channel], ...).

    Every mission: physics at 0.02 s, control at 25 Hz, log at 5 Hz, the kinematic plant,
    model ``unicycle-ch4`` and controller ``unicycle-pf``.
    """
    lines = ["[mission]", f"name = {_toml_value(name)}",
             f"duration_s = {_toml_value(float(duration_s))}",
             "[sim]", "physics_dt_s = 0.02", "control_rate_hz = 25", "log_rate_hz = 5",
             'plant = "kinematic"',
             "[path]", 'type = "line"', *_block(path),
             "[defaults]", 'model = "unicycle-ch4"', 'controller = "unicycle-pf"']
    if speed_m_s is not None:
        lines += ["[defaults.reference]", f"speed_m_s = {_toml_value(float(speed_m_s))}"]
    lines += _block(extra)
    for v in vehicles:
        vid, x, y, *more = v
        start: dict[str, object] = {"x": float(x), "y": float(y)}
        if more:
            (keys,) = more
            assert isinstance(keys, Mapping), v
            start.update(keys)
        inline = ", ".join(f"{k} = {_toml_value(val)}" for k, val in start.items())
        lines += ["[[vehicle]]", f"id = {int(vid)}", f"start = {{ {inline} }}"]
    return "\n".join(lines) + "\n"


def write_mission(path: Path, text: str) -> Path:
    """Write ``text`` to ``path``; the path, for a fixture to return."""
    path.write_text(text)
    return path


# --------------------------------------------------------------------------------------
# Processes and ports
# --------------------------------------------------------------------------------------
def gone(pid: int) -> bool:
    """Whether process ``pid`` has ended: no such process, or a zombie (which still
    answers kill(0): its state in /proc tells)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] == "Z"
    except OSError:
        return True


@contextlib.contextmanager
def taken_udp_port() -> Iterator[int]:
    """A UDP port on 127.0.0.1 bound (so taken) for the ``with`` block, then released."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        yield s.getsockname()[1]
    finally:
        s.close()


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free when asked (bound to port 0, then closed)."""
    with taken_udp_port() as port:
        return port


# --------------------------------------------------------------------------------------
# The fleet CLI in this process
# --------------------------------------------------------------------------------------
def run_cli(*argv: str) -> tuple[int, str, str]:
    """``fleet ARGV...`` through ``fleet.cli.main``: (exit code, stdout, stderr)."""
    from fleet import cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


# --------------------------------------------------------------------------------------
# Ground stations
# --------------------------------------------------------------------------------------
def sitl_gcs(vehicle) -> Iterator:
    """A comms.gcs session with ``vehicle`` (a started vehicle_sim.process.SitlProcess),
    once it has heard a HEARTBEAT; disarms it afterwards. The body of a fixture:
    ``yield from sitl_gcs(vehicle)``."""

    with vehicle_session(vehicle.addr, vehicle.vehicle_id, heartbeat_hz=5) as g:
        g.wait("HEARTBEAT", timeout=5)
        yield g
        g.arm(False)


def heartbeat_period(gcs, sysid: int, intervals: int, timeout_s: float) -> float:
    """Wait (at most ``timeout_s``) until the comms.gcs ground station ``gcs`` has
    measured ``intervals`` heartbeat intervals of vehicle ``sysid``; its heartbeat period
    (s) then."""
    link = gcs.vehicle(sysid)
    deadline = time.monotonic() + timeout_s
    while len(link._hb_intervals) < intervals and time.monotonic() < deadline:
        gcs.wait_message(sysid, "HEARTBEAT", 1.0)
    return link.heartbeat_period_s()
