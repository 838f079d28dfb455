"""Ground-station client: one UDP socket that sees, commands and logs many vehicles.

:class:`GroundStation` is what the ``fleet`` supervisor and the ground-station CLI talk
through. It owns one UDP socket bound on loopback (any free port by default) and speaks
MAVLink 2 (pymavlink, common dialect) as system 255, component 190
(MAV_COMP_ID_MISSIONPLANNER). Each vehicle is registered with its address (by default
``127.0.0.1:(14560 + id)``, the SITL's port scheme); frames are told apart by their
source system id, so one socket serves a whole fleet. A receive thread parses every
datagram, keeps the latest state of each vehicle (:class:`VehicleLink`), feeds waiting
protocol transactions and listeners, writes each vehicle's ``.tlog`` and sends the
ground-station HEARTBEAT to every vehicle at ``heartbeat_hz`` (vehicles answer every
peer they heard from recently, so the heartbeat is also what makes telemetry flow).

Link supervision (:class:`LinkState`). A vehicle is ``UNKNOWN`` until its first
HEARTBEAT, then ``OK``; it becomes ``LOST`` when no HEARTBEAT has arrived for
``lost_periods`` (default 1.8) heartbeat periods, and ``OK`` again with the next one.
The heartbeat period is measured: the median of the last 16 intervals between the
vehicle's heartbeats (wall clock; a SITL at speed-up K sends 1 Hz of *simulation* time,
K Hz of wall time), or ``heartbeat_period_s`` when given, or 1 s before two heartbeats
have arrived; never less than ``min_heartbeat_period_s`` when given (the nominal
period: a vehicle that catches up after a freeze or a stall sends a burst of heartbeats
whose intervals would otherwise shrink the estimate to milliseconds, and the vehicle
would then be marked LOST, and heard again, at every heartbeat of its normal pace until
the burst left the median: 8 false pairs after a 5 s SIGSTOP at speed-up 5). The watchdog runs every twentieth of a period and at the instant the next
vehicle would be lost, so a vehicle that stops (killed, frozen) is marked lost
``lost_periods`` periods after its last heartbeat, plus the receive thread's scheduling
delay (a few ms; tens on a loaded machine): within two heartbeat periods. Link quality is the share of the vehicle's
frames that arrived over its last 200 frames, from the gaps in the MAVLink sequence
number (frames the vehicle addressed to another ground station count as lost here: the
figure is a lower bound when several ground stations are connected).

Protocols (https://mavlink.io/en/services/), with their timeouts and retries in
:class:`Timing`:

* command (:meth:`GroundStation.command_long`): COMMAND_LONG, then wait for the
  COMMAND_ACK of that command from that vehicle; without one, resend with
  ``confirmation`` incremented (the vehicle acknowledges a retransmission of a command
  it already executed without executing it again); ``MAV_RESULT_IN_PROGRESS`` extends
  the wait. Default 0.5 s and 3 retries (MAVSDK's figures).
* parameters (:meth:`param_list`, :meth:`param_get`, :meth:`param_set`): list with
  PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for every index still missing
  when the flow stops (no value for ``PARAM_STALL_S`` = 0.05 s: an unsigned vehicle sends
  its list only as fast as the station's own frames earn it reply credit, see
  :mod:`comms.mavlink_limits`; the reads earn theirs); read by name; set with PARAM_SET and wait for the PARAM_VALUE of
  that name: a value equal to the one asked for is an acceptance, any other value a
  refusal (the protocol echoes the old value), with the vehicle's STATUSTEXT as the
  reason. 1 s and 3 retries each.
* mission (:meth:`mission_upload`, :meth:`mission_download`, :meth:`mission_clear`):
  the spec's figures, 1.5 s default timeout, 0.25 s for mission items, 5 retries. An
  upload answers every MISSION_REQUEST(_INT) with its item and ends on the vehicle's
  MISSION_ACK; a download requests the items one by one (out-of-sequence items are
  dropped and the expected one re-requested) and ends with MISSION_ACK accepted.
* message intervals (:meth:`set_message_interval`, :meth:`request_message`).

Every failure raises :class:`GcsError` (or a subclass) whose message names the vehicle
and says why: no acknowledgement after N attempts, the MAV_RESULT and the vehicle's own
STATUSTEXT, the MAV_MISSION_RESULT, the refused parameter value.

``.tlog`` (:class:`TlogWriter`): every frame received from a vehicle and every frame sent
to it, each preceded by the reception (or sending) time as a big-endian uint64 of
microseconds since the UNIX epoch (wall clock) -- the format QGroundControl and MAVProxy
write and pymavlink's ``mavlogdump.py`` reads.

Message level (:class:`VehicleSession`, from :meth:`GroundStation.session`): the
messages of one vehicle in arrival order with ``wait``/``drain``, raw frames out
(``pack``, ``send_raw``), and the transactions above returning the vehicle's answer as
it came -- what scripts, the conformance tests and the benchmarks use. MAVLink 2
signing of everything sent: ``signing_key``. A silent station (``heartbeat_hz=0``, or
:attr:`GroundStation.heartbeats` off) lets a test make a vehicle lose its ground station.

Threads: the receive thread calls listeners (``add_listener``, ``on_link_change``)
synchronously; keep them short. Every public method is safe to call from any thread;
protocol transactions with *different* vehicles can run concurrently
(:meth:`for_each`), two transactions of the same protocol with the same vehicle at once
cannot be told apart and are not supported.
"""
from __future__ import annotations

import contextlib
import enum
import math
import os
import select
import socket
import statistics
import struct
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from pymavlink.dialects.v20 import common as mavlink

from .mavlink import recv_datagrams
from .mavlink_mission import MissionItem
from .mavlink_signing import signing_timestamp

__all__ = [
    "GCS_SYSID",
    "GCS_COMPID",
    "VEHICLE_COMPID",
    "DEFAULT_BASE_PORT",
    "default_port",
    "LinkState",
    "MavResult",
    "Timing",
    "CommandResult",
    "ParamValue",
    "GcsError",
    "CommandError",
    "ParamError",
    "MissionTransferError",
    "UnreachableError",
    "VehicleLink",
    "TlogWriter",
    "GroundStation",
    "mission_result_name",
    "result_name",
    "waypoint_items",
    "VehicleSession",
    "vehicle_session",
]

#: Our system id (the ground-station convention) and component (MAV_COMP_ID_MISSIONPLANNER).
GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER
#: The vehicles' autopilot component.
VEHICLE_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
#: Vehicle N listens on 127.0.0.1:(DEFAULT_BASE_PORT + N).
DEFAULT_BASE_PORT = 14560
#: Seconds without a PARAM_VALUE after which a list in progress is completed by reads.
PARAM_STALL_S = 0.05


def default_port(vehicle_id: int, base_port: int = DEFAULT_BASE_PORT) -> int:
    """The SITL's default MAVLink port for vehicle ``vehicle_id``."""
    return base_port + int(vehicle_id)


class LinkState(enum.Enum):
    """What the ground station knows of a vehicle's link."""

    UNKNOWN = "unknown"   #: never heard a heartbeat
    OK = "ok"             #: heartbeats arriving
    LOST = "lost"         #: no heartbeat for ``lost_periods`` heartbeat periods


class MavResult(enum.IntEnum):
    """MAV_RESULT (COMMAND_ACK.result)."""

    ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink.MAV_RESULT_FAILED
    IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
    CANCELLED = 6  # MAV_RESULT_CANCELLED (newer dialects)


def result_name(result: int | None) -> str:
    """``"DENIED"`` for 2, ``"no acknowledgement"`` for None."""
    if result is None:
        return "no acknowledgement"
    try:
        return MavResult(result).name
    except ValueError:
        return f"MAV_RESULT {result}"


def mission_result_name(result: int) -> str:
    """``"MAV_MISSION_INVALID_SEQUENCE"`` for 13, etc."""
    e = mavlink.enums["MAV_MISSION_RESULT"].get(int(result))
    return e.name if e is not None else f"MAV_MISSION_RESULT {result}"


def _cmd_name(command: int) -> str:
    e = mavlink.enums["MAV_CMD"].get(int(command))
    return e.name if e is not None else f"command {command}"


@dataclass(frozen=True)
class Timing:
    """Protocol timeouts (wall-clock seconds) and retries.

    Attributes
    ----------
    command_timeout_s, command_retries : float, int
        Wait for a COMMAND_ACK, and how many times to resend (MAVSDK: 0.5 s, 3).
    command_in_progress_timeout_s : float
        Wait after a ``MAV_RESULT_IN_PROGRESS`` acknowledgement.
    param_timeout_s, param_retries : float, int
        Wait for a PARAM_VALUE (read, set, a pause in a list) and resends.
    mission_timeout_s, mission_item_timeout_s, mission_retries : float, float, int
        The mission protocol's recommended figures: 1.5 s, 0.25 s, 5.
    statustext_grace_s : float
        After a refusal, how long to wait for the vehicle's STATUSTEXT giving the reason.
    """

    command_timeout_s: float = 0.5
    command_retries: int = 3
    command_in_progress_timeout_s: float = 5.0
    param_timeout_s: float = 1.0
    param_retries: int = 3
    mission_timeout_s: float = 1.5
    mission_item_timeout_s: float = 0.25
    mission_retries: int = 5
    statustext_grace_s: float = 0.3

    def __post_init__(self) -> None:
        for name in ("command_timeout_s", "command_in_progress_timeout_s", "param_timeout_s",
                     "mission_timeout_s", "mission_item_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Timing.{name}: expected a duration > 0 s, got {v!r}")
        for name in ("command_retries", "param_retries", "mission_retries"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"Timing.{name}: expected an integer >= 0, got {v!r}")
        v = self.statustext_grace_s
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ValueError(f"Timing.statustext_grace_s: expected a duration >= 0 s, got {v!r}")


# --------------------------------------------------------------------------------------
# Results and errors
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CommandResult:
    """The outcome of one command transaction.

    Attributes
    ----------
    sysid, command : int
    result : int or None
        MAV_RESULT of the final COMMAND_ACK; None when none arrived.
    attempts : int
        COMMAND_LONG messages sent (1 + retries used).
    elapsed_s : float
        From the first send to the final acknowledgement (or giving up).
    reason : str
        The vehicle's STATUSTEXT that followed a refusal ("" if none).
    """

    sysid: int
    command: int
    result: int | None
    attempts: int
    elapsed_s: float
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED

    def describe(self) -> str:
        """One line: ``vehicle 2: MAV_CMD_COMPONENT_ARM_DISARM DENIED: no path loaded``."""
        what = f"vehicle {self.sysid}: {_cmd_name(self.command)} {result_name(self.result)}"
        if self.result is None:
            what += f" after {self.attempts} attempt(s) in {self.elapsed_s:.2f} s"
        if self.reason:
            what += f": {self.reason}"
        return what


@dataclass(frozen=True)
class ParamValue:
    """A parameter as the vehicle reported it (PARAM_VALUE)."""

    name: str
    value: float
    ptype: int
    index: int
    count: int


class GcsError(RuntimeError):
    """A ground-station operation failed; ``sysid`` names the vehicle (None: the station)."""

    def __init__(self, sysid: int | None, message: str) -> None:
        self.sysid = sysid
        super().__init__(message if sysid is None else f"vehicle {sysid}: {message}")


class UnreachableError(GcsError):
    """A vehicle was never heard (or not within the deadline)."""


class CommandError(GcsError):
    """A command was refused or not acknowledged; ``result`` is the CommandResult."""

    def __init__(self, result: CommandResult) -> None:
        self.result = result
        GcsError.__init__(self, None, result.describe())
        self.sysid = result.sysid


class ParamError(GcsError):
    """A parameter could not be read or was refused."""


class MissionTransferError(GcsError):
    """A mission upload, download or clear failed; ``result`` is the MAV_MISSION_RESULT
    (None for a timeout)."""

    def __init__(self, sysid: int, message: str, result: int | None = None) -> None:
        self.result = result
        super().__init__(sysid, message)


# --------------------------------------------------------------------------------------
# .tlog
# --------------------------------------------------------------------------------------
class TlogWriter:
    """Append MAVLink frames to a ``.tlog`` file (timestamp + raw frame per record).

    Parameters
    ----------
    path : path
        The file (created, truncated).
    """

    _TS = struct.Struct(">Q")

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb", buffering=1 << 16)
        self._lock = threading.Lock()
        self.records = 0
        self.bytes = 0

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        """Append one frame (``t_unix_s``: wall-clock time, default now)."""
        t = time.time() if t_unix_s is None else t_unix_s
        with self._lock:
            if self._f is None:
                return
            self._f.write(self._TS.pack(int(t * 1e6)))
            self._f.write(frame)
            self.records += 1
            self.bytes += 8 + len(frame)

    def flush(self) -> None:
        with self._lock:
            if self._f is not None:
                self._f.flush()

    def close(self) -> None:
        with self._lock:
            if self._f is not None:
                self._f.close()
                self._f = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# Per-vehicle state
# --------------------------------------------------------------------------------------
_QUALITY_WINDOW = 200
_HB_INTERVALS = 16


@dataclass
class VehicleLink:
    """What the ground station knows of one vehicle (updated by the receive thread).

    Times ending in ``_wall`` are ``time.monotonic()`` seconds. ``sim_time_s`` is the
    vehicle's own clock (``time_boot_ms`` of its last timestamped message). ``named`` holds
    the last value of each NAMED_VALUE_FLOAT and NAMED_VALUE_INT by name (``PATH_TAU``,
    ``FAILSAFE``, ``STEPS``, ``LATE_STEPS``, ...).
    """

    sysid: int
    address: tuple[str, int] | None
    state: LinkState = LinkState.UNKNOWN
    first_heard_wall: float | None = None
    last_heard_wall: float | None = None
    last_heartbeat_wall: float | None = None
    heartbeats: int = 0
    custom_mode: int | None = None
    base_mode: int = 0
    system_status: int = 0
    mav_type: int | None = None
    sim_time_s: float | None = None
    rx_frames: int = 0
    rx_bytes: int = 0
    seq_lost: int = 0
    lost_count: int = 0
    lost_since_wall: float | None = None
    messages: dict[str, Any] = field(default_factory=dict)
    named: dict[str, float] = field(default_factory=dict)
    statustexts: deque = field(default_factory=lambda: deque(maxlen=64))
    statustext_count: int = 0      #: STATUSTEXTs (reassembled) received in all
    _hb_intervals: deque = field(default_factory=lambda: deque(maxlen=_HB_INTERVALS))
    _gaps: deque = field(default_factory=lambda: deque(maxlen=_QUALITY_WINDOW))
    _last_seq: int | None = None
    _chunks: dict = field(default_factory=dict)
    period_override_s: float | None = None
    period_floor_s: float = 0.0

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def heartbeat_period_s(self) -> float:
        """Configured, else measured (median of recent intervals), else 1 s; never below
        ``period_floor_s`` unless configured."""
        if self.period_override_s is not None:
            return self.period_override_s
        if len(self._hb_intervals) >= 1:
            return max(1e-3, self.period_floor_s, statistics.median(self._hb_intervals))
        return max(1.0, self.period_floor_s)

    def link_quality(self) -> float | None:
        """Share of frames received over the last ones (None before any)."""
        if not self._gaps:
            return None
        n = len(self._gaps)
        lost = sum(self._gaps)
        return n / (n + lost)

    def last_heard_ago_s(self, now: float | None = None) -> float | None:
        if self.last_heard_wall is None:
            return None
        return (time.monotonic() if now is None else now) - self.last_heard_wall

    def get(self, msg_type: str):
        """The latest message of a type (None if none yet)."""
        return self.messages.get(msg_type)


class _Waiter:
    """Messages of one vehicle that match a predicate, queued for a transaction."""

    __slots__ = ("sysid", "match", "cond", "queue")

    def __init__(self, sysid: int, match: Callable[[Any], bool], lock: threading.Lock,
                 maxlen: int | None = None) -> None:
        self.sysid = sysid
        self.match = match
        self.cond = threading.Condition(lock)
        self.queue: deque = deque(maxlen=maxlen)

    def get(self, timeout: float) -> Any | None:
        """Next matched message within ``timeout`` s (None when none came)."""
        deadline = time.monotonic() + max(0.0, timeout)
        with self.cond:
            while not self.queue:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)
            return self.queue.popleft()


def _text(v) -> str:
    if isinstance(v, (bytes, bytearray)):
        v = bytes(v).split(b"\0", 1)[0].decode("utf-8", "replace")
    return str(v).split("\0", 1)[0]


def _signing_now() -> int:
    return signing_timestamp(time.time())


def _f32(x: float) -> float:
    """``x`` rounded to float32 (what a PARAM_VALUE carries)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def waypoint_items(points_m: Sequence[tuple[float, float]], *, speed_m_s: float | None = None,
                   frame: int = mavlink.MAV_FRAME_LOCAL_NED,
                   start_seq: int = 0) -> list[MissionItem]:
    """Mission items for a path through local NED waypoints (m), optionally preceded by a
    DO_CHANGE_SPEED (m/s): MISSION_ITEM_INT form (local x/y in m x 1e4; float fields
    rounded to float32 as the wire carries them, so a download compares equal), numbered
    from ``start_seq``."""
    items: list[MissionItem] = []
    if speed_m_s is not None:
        items.append(MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                 0, 1, 1.0, _f32(float(speed_m_s)), -1.0, 0.0, 0, 0, 0.0))
    for x, y in points_m:
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"waypoint ({x!r}, {y!r}): expected finite coordinates (m)")
        items.append(MissionItem(len(items), frame, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                 0.0, 0.0, 0.0, 0.0, int(round(x * 1e4)),
                                 int(round(y * 1e4)), 0.0))
    return [MissionItem(start_seq + i, *(_astuple(it)[1:])) for i, it in enumerate(items)]


def _astuple(it: MissionItem) -> tuple:
    return (it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, it.mission_type)


# --------------------------------------------------------------------------------------
# The ground station
# --------------------------------------------------------------------------------------
class GroundStation:
    """One UDP socket speaking MAVLink 2 to many vehicles (a context manager).

    Parameters
    ----------
    vehicles : mapping of id to address, or iterable of ids, optional
        Vehicles to register now (``add_vehicle``); an address is ``(host, port)`` or
        ``"udpout:HOST:PORT"``; a bare id gets ``127.0.0.1:(base_port + id)``.
    bind : (str, int)
        Local address (default loopback, any free port).
    base_port : int
        Port scheme for bare ids.
    heartbeat_hz : float
        Rate of our HEARTBEAT to every registered vehicle, Hz of wall time (0: none, a
        silent station; :attr:`heartbeats` switches them off and on). A SITL at speed-up K
        times its ground-station-lost failsafe in simulation time: send at least K Hz.
    heartbeat_period_s : float, optional
        The vehicles' heartbeat period in wall seconds (default: measured).
    min_heartbeat_period_s : float, optional
        A floor under the measured period, wall seconds: the vehicles' nominal heartbeat
        period (1 s / K for a SITL at speed-up K; ``fleet run`` also allows for the SITL's
        0.1 s wake-ups). Default: no floor.
    lost_periods : float
        Silence, in heartbeat periods, after which a vehicle is LOST (default 1.8).
    tlog_dir : path, optional
        Write ``vehicle_<id>.tlog`` there for each vehicle.
    timing : Timing
    sysid, compid : int
        Our MAVLink identity.
    signing_key : bytes, optional
        Sign every frame we send with this 32-byte key (MAVLink 2 signing, link id
        ``link_id``).
    """

    def __init__(self, vehicles: Mapping[int, Any] | Iterable[int] = (), *,
                 bind: tuple[str, int] = ("127.0.0.1", 0), base_port: int = DEFAULT_BASE_PORT,
                 heartbeat_hz: float = 1.0, heartbeat_period_s: float | None = None,
                 lost_periods: float = 1.8, tlog_dir: str | os.PathLike | None = None,
                 timing: Timing | None = None, sysid: int = GCS_SYSID,
                 compid: int = GCS_COMPID, signing_key: bytes | None = None,
                 link_id: int = 1, min_heartbeat_period_s: float | None = None) -> None:
        if not (isinstance(heartbeat_hz, (int, float)) and math.isfinite(heartbeat_hz)
                and heartbeat_hz >= 0):
            raise ValueError(f"heartbeat_hz: expected a rate >= 0 Hz (0: none), got "
                             f"{heartbeat_hz!r}")
        if not (isinstance(lost_periods, (int, float)) and lost_periods > 0):
            raise ValueError(f"lost_periods: expected a number > 0, got {lost_periods!r}")
        if heartbeat_period_s is not None and not heartbeat_period_s > 0:
            raise ValueError(f"heartbeat_period_s: expected a duration > 0 s, got "
                             f"{heartbeat_period_s!r}")
        if min_heartbeat_period_s is not None and not (
                isinstance(min_heartbeat_period_s, (int, float))
                and math.isfinite(min_heartbeat_period_s) and min_heartbeat_period_s >= 0):
            raise ValueError(f"min_heartbeat_period_s: expected a finite duration >= 0 s, "
                             f"got {min_heartbeat_period_s!r}")
        self.sysid = sysid
        self.compid = compid
        self.base_port = base_port
        self.heartbeat_hz = float(heartbeat_hz)
        #: Whether the receive thread sends our HEARTBEAT (at ``heartbeat_hz``, 1 Hz if 0).
        self.heartbeats = heartbeat_hz > 0
        self.heartbeat_period_s = heartbeat_period_s
        self.min_heartbeat_period_s = float(min_heartbeat_period_s or 0.0)
        self.lost_periods = float(lost_periods)
        self.timing = timing or Timing()
        self.tlog_dir = Path(tlog_dir) if tlog_dir is not None else None
        self._lock = threading.Lock()
        self._tx_lock = threading.Lock()
        #: Held from packing a frame to logging it: without it a frame packed in one
        #: thread (a parameter read) could be sent and logged after the next number,
        #: packed in another (the heartbeat): a sequence going back, 255 "lost" frames
        #: in mavloss.
        self._order_lock = threading.Lock()
        self._vehicles: dict[int, VehicleLink] = {}
        self._by_addr: dict[tuple[str, int], int] = {}
        self._waiters: dict[int, list[_Waiter]] = {}
        self._listeners: list[Callable[[int, Any, float], None]] = []
        self._link_listeners: list[Callable[[int, LinkState, LinkState], None]] = []
        self._tlogs: dict[int, TlogWriter] = {}
        self._tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._link_seq: dict[int, int] = {}      # per-vehicle sequence numbers (pack)
        self._rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._rx.robust_parsing = True
        if signing_key is not None:
            self._tx.signing.secret_key = signing_key
            self._tx.signing.link_id = link_id
            self._tx.signing.sign_outgoing = True
            self._tx.signing.timestamp = _signing_now()
        self.rx_datagrams = 0
        self.rx_frames = 0
        self.rx_bad = 0
        self.rx_unknown_source = 0
        self.tx_frames = 0
        self.tx_errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        except OSError as exc:
            self.sock.close()
            raise GcsError(None, f"cannot bind the ground-station socket to {bind}: "
                                 f"{exc.strerror}") from None
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        try:
            if isinstance(vehicles, Mapping):
                for vid, addr in vehicles.items():
                    self.add_vehicle(vid, addr)
            else:
                for vid in vehicles:
                    self.add_vehicle(vid)
        except BaseException:
            self._close_fds()
            raise

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "GroundStation":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> "GroundStation":
        """Start the receive/heartbeat thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="gcs-rx", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread, close the socket and every .tlog (idempotent)."""
        self._stop.set()
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._close_fds()
        with self._lock:
            tlogs = list(self._tlogs.values())
            self._tlogs.clear()
        for t in tlogs:
            t.close()

    def _close_fds(self) -> None:
        for closer in (self.sock.close, lambda: os.close(self._wake_r),
                       lambda: os.close(self._wake_w)):
            try:
                closer()
            except OSError:
                pass

    @property
    def closed(self) -> bool:
        return self._stop.is_set()

    # ------------------------------------------------------------------ vehicles
    def add_vehicle(self, vehicle_id: int, address: Any = None) -> VehicleLink:
        """Register (or re-address) a vehicle; returns its :class:`VehicleLink`."""
        if isinstance(vehicle_id, bool) or not isinstance(vehicle_id, int) \
                or not 1 <= vehicle_id <= 250:
            raise ValueError(f"vehicle id {vehicle_id!r}: expected an integer in 1..250")
        addr = self._parse_address(vehicle_id, address)
        with self._lock:
            link = self._vehicles.get(vehicle_id)
            if link is None:
                link = VehicleLink(vehicle_id, addr, period_override_s=self.heartbeat_period_s,
                                   period_floor_s=self.min_heartbeat_period_s)
                self._vehicles[vehicle_id] = link
                self._waiters.setdefault(vehicle_id, [])
                if self.tlog_dir is not None:
                    self._tlogs[vehicle_id] = TlogWriter(self.tlog_dir /
                                                         f"vehicle_{vehicle_id}.tlog")
            else:
                if link.address in self._by_addr:
                    self._by_addr.pop(link.address, None)
                link.address = addr
            self._by_addr[addr] = vehicle_id
        return link

    def _parse_address(self, vid: int, address: Any) -> tuple[str, int]:
        if address is None:
            return ("127.0.0.1", default_port(vid, self.base_port))
        if isinstance(address, int) and not isinstance(address, bool):
            return ("127.0.0.1", address)
        if isinstance(address, str):
            text = address
            for prefix in ("udpout:", "udpin:", "udp:"):
                if text.startswith(prefix):
                    text = text[len(prefix):]
            host, sep, port = text.rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise ValueError(f"vehicle {vid} address {address!r}: expected HOST:PORT")
            return (socket.gethostbyname(host), int(port))
        host, port = address
        return (socket.gethostbyname(host), int(port))

    def vehicle(self, vehicle_id: int) -> VehicleLink:
        """The :class:`VehicleLink` of a registered vehicle (KeyError naming it if not)."""
        try:
            return self._vehicles[vehicle_id]
        except KeyError:
            raise KeyError(f"vehicle {vehicle_id} is not registered with this ground "
                           "station") from None

    @property
    def vehicle_ids(self) -> list[int]:
        return sorted(self._vehicles)

    def link_states(self) -> dict[int, LinkState]:
        with self._lock:
            return {vid: v.state for vid, v in self._vehicles.items()}

    def add_listener(self, fn: Callable[[int, Any, float], None]) -> None:
        """Call ``fn(sysid, msg, t_wall)`` for every message from a registered vehicle
        (receive thread)."""
        self._listeners.append(fn)

    def remove_listener(self, fn: Callable) -> None:
        """Stop calling ``fn`` (a message or link-change listener; no error if absent)."""
        for lst in (self._listeners, self._link_listeners):
            if fn in lst:
                lst.remove(fn)

    def on_link_change(self, fn: Callable[[int, LinkState, LinkState], None]) -> None:
        """Call ``fn(sysid, old, new)`` on every link-state transition (receive thread)."""
        self._link_listeners.append(fn)

    # ------------------------------------------------------------------ sending
    def pack(self, msg, vehicle_id: int | None = None) -> bytes:
        """The frame of ``msg`` as we send it (signed if we sign). The sequence number is
        the link's own (one counter per vehicle, so each link and its .tlog see 0, 1, 2...
        with no gap, as MAVLink counts loss per link); ``vehicle_id = None`` uses and
        advances the station-wide counter."""
        with self._tx_lock:
            if self._tx.signing.sign_outgoing:
                self._tx.signing.timestamp = max(self._tx.signing.timestamp, _signing_now())
            if vehicle_id is None:
                buf = msg.pack(self._tx)
                self._tx.seq = (self._tx.seq + 1) & 0xFF
            else:
                seq = self._link_seq.get(vehicle_id, 0)
                self._tx.seq = seq
                buf = msg.pack(self._tx)
                self._link_seq[vehicle_id] = (seq + 1) & 0xFF
        return buf

    def send(self, vehicle_id: int, msg) -> bytes:
        """Pack and send one message to a vehicle (and log it in its .tlog); the frame."""
        return self._pack_and_send(vehicle_id, self.vehicle(vehicle_id).address, msg)

    def _pack_and_send(self, vid: int, addr, msg) -> bytes:
        with self._order_lock:      # numbered, sent and logged in one order (any thread)
            buf = self.pack(msg, vid)
            self._send_raw(vid, addr, buf)
        return buf

    def send_raw(self, vehicle_id: int, data: bytes) -> None:
        """Send bytes as they are (a frame packed earlier, a replay, garbage) to a vehicle."""
        self._send_raw(vehicle_id, self.vehicle(vehicle_id).address, bytes(data))

    def _send_raw(self, vid: int, addr, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, addr)
            self.tx_frames += 1
        except OSError:
            self.tx_errors += 1
            return
        t = self._tlogs.get(vid)
        if t is not None:
            t.write(buf)

    def send_heartbeat(self) -> None:
        """Our HEARTBEAT (MAV_TYPE_GCS) to every registered vehicle."""
        msg = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                0, 0, mavlink.MAV_STATE_ACTIVE, 3)
        with self._lock:
            targets = [(vid, v.address) for vid, v in self._vehicles.items()]
        for vid, addr in targets:
            self._pack_and_send(vid, addr, msg)

    # ------------------------------------------------------------------ receive thread
    def _run(self) -> None:
        next_hb = time.monotonic()
        next_watch = next_hb
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                if self.heartbeats:
                    self.send_heartbeat()
                next_hb = now + 1.0 / (self.heartbeat_hz or 1.0)
            if now >= next_watch:
                next_watch = now + self._watchdog(now)
            timeout = max(0.0, min(next_hb, next_watch) - time.monotonic())
            try:
                r, _, _ = select.select([self.sock, self._wake_r], [], [], timeout)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            if self._wake_r in r:
                try:
                    os.read(self._wake_r, 64)
                except OSError:
                    pass
            if self.sock in r:
                self._drain()

    def _drain(self, limit: int = 512) -> int:
        return recv_datagrams(self.sock, self.handle_datagram, limit)

    def handle_datagram(self, data: bytes, addr=None, t_wall: float | None = None) -> int:
        """Parse one datagram and handle its frames (the receive thread's work; public
        for tests and benchmarks). Returns the number of valid frames."""
        self.rx_datagrams += 1
        p = self._rx
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - garbage on the wire is counted, never raised
            msgs = []
            self.rx_bad += 1
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        now = time.monotonic() if t_wall is None else t_wall
        good = 0
        for m in msgs:
            if isinstance(m, (mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown)):
                self.rx_bad += 1
                continue
            good += 1
            self._handle(m, now)
        return good

    def _handle(self, m, now: float) -> None:
        sysid = m.get_srcSystem()
        link = self._vehicles.get(sysid)
        if link is None:
            self.rx_unknown_source += 1
            return
        self.rx_frames += 1
        t = self._tlogs.get(sysid)
        if t is not None:
            t.write(m.get_msgbuf())
        mtype = m.get_type()
        transition = None
        with self._lock:
            link.rx_frames += 1
            link.rx_bytes += len(m.get_msgbuf())
            if link.first_heard_wall is None:
                link.first_heard_wall = now
            link.last_heard_wall = now
            seq = m.get_seq()
            if link._last_seq is not None:
                gap = (seq - link._last_seq - 1) & 0xFF
                gap = gap if gap < 128 else 0   # a reorder, duplicate or restart: not a loss
                link.seq_lost += gap
                link._gaps.append(gap)
            else:
                link._gaps.append(0)
            link._last_seq = seq
            link.messages[mtype] = m
            if mtype == "HEARTBEAT":
                if m.get_srcComponent() == VEHICLE_COMPID or link.heartbeats == 0:
                    if link.last_heartbeat_wall is not None:
                        link._hb_intervals.append(now - link.last_heartbeat_wall)
                    link.last_heartbeat_wall = now
                    link.heartbeats += 1
                    link.custom_mode = m.custom_mode
                    link.base_mode = m.base_mode
                    link.system_status = m.system_status
                    link.mav_type = m.type
                    if link.state is not LinkState.OK:
                        transition = (link.state, LinkState.OK)
                        link.state = LinkState.OK
                        link.lost_since_wall = None
            elif mtype == "NAMED_VALUE_FLOAT" or mtype == "NAMED_VALUE_INT":
                link.named[_text(m.name)] = m.value
            elif mtype == "STATUSTEXT":
                self._statustext(link, m, now)
            tb = getattr(m, "time_boot_ms", None)
            if tb is not None:
                link.sim_time_s = tb * 1e-3
            for w in self._waiters.get(sysid, ()):
                try:
                    ok = w.match(m)
                except Exception:  # noqa: BLE001 - a bad predicate must not stop the thread
                    ok = False
                if ok:
                    w.queue.append(m)
                    w.cond.notify_all()
        if transition is not None:
            self._notify_link(sysid, *transition)
        for fn in self._listeners:
            try:
                fn(sysid, m, now)
            except Exception:  # noqa: BLE001 - a listener's bug must not stop the link
                pass

    def _statustext(self, link: VehicleLink, m, now: float) -> None:
        text = _text(m.text)
        cid = getattr(m, "id", 0) or 0
        if cid:
            parts = link._chunks.setdefault(cid, [])
            parts.append(text)
            if len(text) >= 50 and len(parts) < 20:
                return
            text = "".join(link._chunks.pop(cid))
        link.statustexts.append((now, int(m.severity), text))
        link.statustext_count += 1

    def _notify_link(self, sysid: int, old: LinkState, new: LinkState) -> None:
        for fn in self._link_listeners:
            try:
                fn(sysid, old, new)
            except Exception:  # noqa: BLE001
                pass

    def _watchdog(self, now: float) -> float:
        """Mark silent vehicles LOST; returns the delay until the next check (s)."""
        changes = []
        tick = 0.25
        with self._lock:
            for vid, v in self._vehicles.items():
                period = v.heartbeat_period_s()
                tick = min(tick, period / 20.0)
                if v.state is LinkState.OK and v.last_heartbeat_wall is not None:
                    due = v.last_heartbeat_wall + self.lost_periods * period
                    if now > due:
                        v.state = LinkState.LOST
                        v.lost_count += 1
                        v.lost_since_wall = now
                        changes.append(vid)
                    else:       # wake right at the instant it would be lost
                        tick = min(tick, due - now + 1e-4)
        for vid in changes:
            self._notify_link(vid, LinkState.OK, LinkState.LOST)
        return max(tick, 0.002)

    # ------------------------------------------------------------------ waiting
    class _Expect:
        def __init__(self, gcs: "GroundStation", sysid: int, match: Callable[[Any], bool],
                     maxlen: int | None = None):
            self.gcs = gcs
            self.waiter = _Waiter(sysid, match, gcs._lock, maxlen)

        def __enter__(self) -> _Waiter:
            with self.gcs._lock:
                self.gcs._waiters.setdefault(self.waiter.sysid, []).append(self.waiter)
            return self.waiter

        def __exit__(self, *exc) -> None:
            with self.gcs._lock:
                lst = self.gcs._waiters.get(self.waiter.sysid, [])
                if self.waiter in lst:
                    lst.remove(self.waiter)

    def expect(self, sysid: int, match: Callable[[Any], bool],
               maxlen: int | None = None) -> "_Expect":
        """A context manager queuing the messages of ``sysid`` that ``match`` accepts from
        entry to exit (register *before* sending the request that they answer; ``maxlen``:
        keep only the newest that many)."""
        self.vehicle(sysid)
        return GroundStation._Expect(self, sysid, match, maxlen)

    def session(self, sysid: int) -> "VehicleSession":
        """A :class:`VehicleSession`: the messages of one vehicle in arrival order."""
        return VehicleSession(self, sysid)

    def wait_message(self, sysid: int, msg_type: str, timeout: float,
                     cond: Callable[[Any], bool] | None = None):
        """The next ``msg_type`` message from ``sysid`` (satisfying ``cond``) within
        ``timeout`` s, or None."""
        with self.expect(sysid, lambda m: m.get_type() == msg_type
                         and (cond is None or cond(m))) as w:
            return w.get(timeout)

    def wait_heartbeats(self, ids: Iterable[int] | None = None, timeout: float = 5.0,
                        *, wake: Callable[[], None] | None = None) -> dict[int, float]:
        """Wait until every vehicle in ``ids`` (default: all registered) has sent a
        heartbeat; returns each one's wait (s).

        Raises
        ------
        UnreachableError
            Naming the vehicles not heard within ``timeout`` s (and their addresses).
        """
        ids = list(self.vehicle_ids if ids is None else ids)
        t0 = time.monotonic()
        deadline = t0 + timeout
        heard: dict[int, float] = {}
        poll = threading.Event()
        while True:
            with self._lock:
                for vid in ids:
                    v = self._vehicles[vid]
                    if vid not in heard and v.heartbeats > 0 and v.last_heartbeat_wall is not None:
                        heard[vid] = max(0.0, v.first_heard_wall - t0) if v.first_heard_wall else 0.0
            if len(heard) == len(ids):
                return heard
            if wake is not None:
                wake()
            now = time.monotonic()
            if now >= deadline:
                missing = [vid for vid in ids if vid not in heard]
                desc = ", ".join(f"{vid} at {self._vehicles[vid].address[0]}:"
                                 f"{self._vehicles[vid].address[1]}" for vid in missing)
                err = UnreachableError(missing[0] if len(missing) == 1 else None,
                                       f"no heartbeat within {timeout:g} s from vehicle(s) "
                                       f"{desc}")
                err.missing = missing
                raise err
            poll.wait(min(0.02, deadline - now))

    def recent_statustext(self, sysid: int, since_wall: float) -> list[tuple[float, int, str]]:
        """STATUSTEXTs of ``sysid`` received at or after ``since_wall`` (monotonic s)."""
        with self._lock:
            return [s for s in self.vehicle(sysid).statustexts if s[0] >= since_wall]

    # ------------------------------------------------------------------ commands
    def command_long(self, sysid: int, command: int, params: Sequence[float] = (), *,
                     timeout_s: float | None = None, retries: int | None = None,
                     target_component: int = VEHICLE_COMPID,
                     confirmation: int = 0) -> CommandResult:
        """Send a COMMAND_LONG and wait for its COMMAND_ACK, resending as the protocol
        says (see the module docstring; ``confirmation``: that of the first send, each
        resend adds one). Never raises for a refusal: check
        :attr:`CommandResult.accepted` (or use :meth:`command`)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"command {command}: expected at most 7 parameters, got {len(params)}")
        return self._command(sysid, command, lambda attempt: mavlink.MAVLink_command_long_message(
            sysid, target_component, command, min(confirmation + attempt, 255), *p),
            timeout_s, retries)

    def command_int(self, sysid: int, command: int, params: Sequence[float] = (), *,
                    frame: int = 0, x: int = 0, y: int = 0, z: float = 0.0,
                    timeout_s: float | None = None, retries: int | None = None,
                    target_component: int = VEHICLE_COMPID) -> CommandResult:
        """Send a COMMAND_INT (``params``: param1..4; ``x``, ``y``, ``z`` in ``frame``) and
        wait for its COMMAND_ACK as :meth:`command_long` does (COMMAND_INT has no
        confirmation field: a resend is the same message)."""
        p = [float(v) for v in params] + [0.0] * (4 - len(params))
        if len(p) != 4:
            raise ValueError(f"command {command}: expected at most 4 parameters, got {len(params)}")
        return self._command(sysid, command, lambda attempt: mavlink.MAVLink_command_int_message(
            sysid, target_component, frame, command, 0, 0, *p, int(x), int(y), float(z)),
            timeout_s, retries)

    def _command(self, sysid: int, command: int, message: Callable[[int], Any],
                 timeout_s: float | None, retries: int | None) -> CommandResult:
        """The command transaction: ``message(attempt)`` sent until its COMMAND_ACK."""
        tm = self.timing
        timeout = tm.command_timeout_s if timeout_s is None else timeout_s
        retries = tm.command_retries if retries is None else retries
        t0 = time.monotonic()
        ack = lambda m: (m.get_type() == "COMMAND_ACK" and m.command == command  # noqa: E731
                         and m.target_system in (0, self.sysid))
        txt = lambda m: m.get_type() == "STATUSTEXT"  # noqa: E731
        with self.expect(sysid, ack) as w, self.expect(sysid, txt) as wt:
            attempts = 0
            for attempt in range(retries + 1):
                attempts += 1
                t_sent = time.monotonic()
                self.send(sysid, message(attempt))
                deadline = time.monotonic() + timeout
                while True:
                    m = w.get(deadline - time.monotonic())
                    if m is None:
                        break
                    if m.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + tm.command_in_progress_timeout_s
                        continue
                    reason = ""
                    if m.result != mavlink.MAV_RESULT_ACCEPTED:
                        reason = self._reason(sysid, wt, t_sent)
                    return CommandResult(sysid, command, int(m.result), attempts,
                                         time.monotonic() - t0, reason)
            return CommandResult(sysid, command, None, attempts, time.monotonic() - t0)

    def _reason(self, sysid: int, wt: _Waiter, since: float) -> str:
        """The STATUSTEXT(s) ``sysid`` sent since ``since`` (reassembled from chunks),
        waiting up to ``statustext_grace_s`` for the first."""
        deadline = time.monotonic() + self.timing.statustext_grace_s
        while True:
            texts = [s[2] for s in self.recent_statustext(sysid, since)]
            if texts:
                return "; ".join(texts)
            if wt.get(deadline - time.monotonic()) is None:
                texts = [s[2] for s in self.recent_statustext(sysid, since)]
                return "; ".join(texts)

    def command(self, sysid: int, command: int, params: Sequence[float] = (), **kw) -> CommandResult:
        """:meth:`command_long`, raising :class:`CommandError` unless ACCEPTED."""
        res = self.command_long(sysid, command, params, **kw)
        if not res.accepted:
            raise CommandError(res)
        return res

    def arm(self, sysid: int, arm: bool = True, *, force: bool = False) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM (``force``: param2 = 21196, the protocol's magic)."""
        return self.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                            (1.0 if arm else 0.0, 21196.0 if force else 0.0))

    def disarm(self, sysid: int, *, force: bool = False) -> CommandResult:
        return self.arm(sysid, False, force=force)

    def set_mode(self, sysid: int, custom_mode: int | enum.Enum) -> CommandResult:
        """MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and ``custom_mode``
        (an ``autopilot.loop.Mode`` or its number)."""
        mode = int(custom_mode.value if isinstance(custom_mode, enum.Enum) else custom_mode)
        return self.command(sysid, mavlink.MAV_CMD_DO_SET_MODE,
                            (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode)))

    def mission_start(self, sysid: int, first: int = 0, last: int = 0) -> CommandResult:
        """MAV_CMD_MISSION_START."""
        return self.command(sysid, mavlink.MAV_CMD_MISSION_START, (float(first), float(last)))

    def set_message_interval(self, sysid: int, msg_id: int, rate_hz: float | None) -> CommandResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ``rate_hz`` (of the vehicle's clock), 0 for the
        default rate, None to stop the stream."""
        if rate_hz is None:
            us = -1.0
        elif rate_hz == 0:
            us = 0.0
        elif rate_hz > 0 and math.isfinite(rate_hz):
            us = 1e6 / rate_hz
        else:
            raise ValueError(f"rate_hz: expected None, 0 or a rate > 0 Hz, got {rate_hz!r}")
        return self.command(sysid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), us))

    def request_message(self, sysid: int, msg_id: int, timeout_s: float | None = None):
        """MAV_CMD_REQUEST_MESSAGE; returns the requested message: the first of that id
        after the command's ACCEPTED acknowledgement (the vehicle sends it right behind
        the acknowledgement; an instance of a stream sent before is not the answer).
        GcsError if it did not come."""
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else None
        match = (lambda m: m.get_msgId() == msg_id or (  # noqa: E731
            m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE))
        with self.expect(sysid, match) as w:
            self.command(sysid, mavlink.MAV_CMD_REQUEST_MESSAGE, (float(msg_id),))
            acked = False
            deadline = time.monotonic() + (self.timing.command_timeout_s if timeout_s is None
                                           else timeout_s)
            while True:
                m = w.get(deadline - time.monotonic())
                if m is None:
                    break
                if m.get_type() == "COMMAND_ACK":
                    acked = acked or m.result == mavlink.MAV_RESULT_ACCEPTED
                elif acked:
                    return m
        raise GcsError(sysid, f"REQUEST_MESSAGE {name or msg_id}: accepted but the "
                              "message did not arrive")

    def for_each(self, ids: Iterable[int], fn: Callable[[int], Any], *,
                 max_workers: int = 16) -> dict[int, Any]:
        """Run ``fn(id)`` for several vehicles concurrently; returns ``{id: result}``
        where a failure's result is the exception it raised."""
        ids = list(ids)
        out: dict[int, Any] = {}
        if not ids:
            return out
        with ThreadPoolExecutor(max_workers=min(max_workers, len(ids)),
                                thread_name_prefix="gcs-op") as ex:
            futs = {vid: ex.submit(fn, vid) for vid in ids}
            for vid, f in futs.items():
                try:
                    out[vid] = f.result()
                except Exception as exc:  # noqa: BLE001 - reported per vehicle
                    out[vid] = exc
        return out

    # ------------------------------------------------------------------ parameters
    def param_list(self, sysid: int) -> dict[str, ParamValue]:
        """Every parameter of a vehicle (PARAM_REQUEST_LIST, then re-reads by index).

        Raises
        ------
        ParamError
            When nothing answers, or indices stay missing after the retries.
        """
        tm = self.timing
        got: dict[int, ParamValue] = {}
        count: int | None = None
        with self.expect(sysid, lambda m: m.get_type() == "PARAM_VALUE") as w:
            for attempt in range(tm.param_retries + 1):
                self.send(sysid, mavlink.MAVLink_param_request_list_message(sysid, VEHICLE_COMPID))
                m = w.get(tm.param_timeout_s)
                if m is not None:
                    break
            else:
                raise ParamError(sysid, f"PARAM_REQUEST_LIST: no PARAM_VALUE after "
                                        f"{tm.param_retries + 1} attempt(s)")
            stall = min(tm.param_timeout_s, PARAM_STALL_S)
            while m is not None:
                pv = self._pv(m)
                count = pv.count
                if 0 <= pv.index < pv.count:
                    got[pv.index] = pv
                if count is not None and len(got) >= count:
                    break
                m = w.get(stall)
            for attempt in range(tm.param_retries):
                missing = [i for i in range(count or 0) if i not in got]
                if not missing:
                    break
                for i in missing:
                    self.send(sysid, mavlink.MAVLink_param_request_read_message(
                        sysid, VEHICLE_COMPID, b"", i))
                while True:
                    m = w.get(tm.param_timeout_s)
                    if m is None:
                        break
                    pv = self._pv(m)
                    if 0 <= pv.index < pv.count:
                        got[pv.index] = pv
                    if len(got) >= (count or 0):
                        break
        missing = [i for i in range(count or 0) if i not in got]
        if missing:
            raise ParamError(sysid, f"parameter list incomplete: {len(missing)} of {count} "
                                    f"missing after retries (indices {missing[:10]})")
        return {pv.name: pv for _, pv in sorted(got.items())}

    @staticmethod
    def _pv(m) -> ParamValue:
        return ParamValue(_text(m.param_id), float(m.param_value), int(m.param_type),
                          int(m.param_index), int(m.param_count))

    def param_get(self, sysid: int, name: str) -> ParamValue:
        """Read one parameter by name (ParamError naming it when it never answers:
        the protocol's answer to an unknown name is silence)."""
        tm = self.timing
        with self.expect(sysid, lambda m: m.get_type() == "PARAM_VALUE"
                         and _text(m.param_id) == name) as w:
            for attempt in range(tm.param_retries + 1):
                self.send(sysid, mavlink.MAVLink_param_request_read_message(
                    sysid, VEHICLE_COMPID, name.encode("ascii"), -1))
                m = w.get(tm.param_timeout_s)
                if m is not None:
                    return self._pv(m)
        raise ParamError(sysid, f"parameter {name!r}: no PARAM_VALUE after "
                                f"{tm.param_retries + 1} attempt(s) (unknown name?)")

    def param_set(self, sysid: int, name: str, value: float, ptype: int | None = None, *,
                  strict: bool = True) -> ParamValue:
        """Set a parameter and confirm it from the echoed PARAM_VALUE.

        ``ptype`` (MAV_PARAM_TYPE) defaults to the type the vehicle reports for it (read
        first). Raises :class:`ParamError` naming the vehicle, the parameter, the value
        kept and the vehicle's reason when it was refused (unless ``strict`` is False:
        then the echoed value is returned, accepted or not) or never answered.
        """
        tm = self.timing
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ValueError(f"parameter {name}: expected a number, got {value!r}")
        if ptype is None:
            ptype = self.param_get(sysid, name).ptype
        want = _f32(float(value))
        match = lambda m: m.get_type() == "PARAM_VALUE" and _text(m.param_id) == name  # noqa: E731
        txt = lambda m: m.get_type() == "STATUSTEXT"  # noqa: E731
        with self.expect(sysid, match) as w, self.expect(sysid, txt) as wt:
            for attempt in range(tm.param_retries + 1):
                t_sent = time.monotonic()
                self.send(sysid, mavlink.MAVLink_param_set_message(
                    sysid, VEHICLE_COMPID, name.encode("ascii"), float(value), int(ptype)))
                m = w.get(tm.param_timeout_s)
                if m is None:
                    continue
                pv = self._pv(m)
                if not strict or pv.value == want or (math.isnan(want) and math.isnan(pv.value)):
                    return pv
                reason = self._reason(sysid, wt, t_sent)
                raise ParamError(sysid, f"parameter {name} = {value!r} refused, kept "
                                        f"{pv.value:g}" + (f": {reason}" if reason else ""))
        raise ParamError(sysid, f"parameter {name}: no PARAM_VALUE after "
                                f"{tm.param_retries + 1} PARAM_SET attempt(s)")

    # ------------------------------------------------------------------ missions
    def mission_upload(self, sysid: int, items: Sequence[MissionItem],
                       mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> float:
        """Upload a mission (items renumbered 0..n-1 in order); returns the seconds taken.

        Raises
        ------
        MissionTransferError
            With the vehicle's MAV_MISSION_RESULT, or after ``mission_retries`` timeouts
            (the upload is then cancelled with MISSION_ACK OPERATION_CANCELLED).
        """
        tm = self.timing
        items = [MissionItem(i, *_astuple(it)[1:12], mission_type) for i, it in enumerate(items)]
        n = len(items)
        t0 = time.monotonic()
        types = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        match = lambda m: (m.get_type() in types  # noqa: E731
                           and getattr(m, "mission_type", 0) == mission_type
                           and m.target_system in (0, self.sysid))
        with self.expect(sysid, match) as w:
            self.send(sysid, mavlink.MAVLink_mission_count_message(sysid, VEHICLE_COMPID, n,
                                                                   mission_type))
            last_sent: Any = None
            timeouts = 0
            while True:
                m = w.get(tm.mission_timeout_s)
                if m is None:
                    timeouts += 1
                    if timeouts > tm.mission_retries:
                        self.send(sysid, mavlink.MAVLink_mission_ack_message(
                            sysid, VEHICLE_COMPID, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                            mission_type))
                        raise MissionTransferError(
                            sysid, f"mission upload of {n} item(s): no answer after "
                                   f"{tm.mission_retries + 1} timeouts of "
                                   f"{tm.mission_timeout_s:g} s; cancelled")
                    if last_sent is None:
                        self.send(sysid, mavlink.MAVLink_mission_count_message(
                            sysid, VEHICLE_COMPID, n, mission_type))
                    else:
                        self.send(sysid, last_sent)
                    continue
                timeouts = 0
                mt = m.get_type()
                if mt == "MISSION_ACK":
                    if m.type == mavlink.MAV_MISSION_ACCEPTED:
                        return time.monotonic() - t0
                    raise MissionTransferError(
                        sysid, f"mission upload refused: {mission_result_name(m.type)}",
                        int(m.type))
                seq = int(m.seq)
                if not 0 <= seq < n:
                    self.send(sysid, mavlink.MAVLink_mission_ack_message(
                        sysid, VEHICLE_COMPID, mavlink.MAV_MISSION_INVALID_SEQUENCE,
                        mission_type))
                    raise MissionTransferError(
                        sysid, f"mission upload: the vehicle asked for item {seq} of {n}",
                        mavlink.MAV_MISSION_INVALID_SEQUENCE)
                it = items[seq]
                last_sent = (it.int_message(sysid, VEHICLE_COMPID) if mt == "MISSION_REQUEST_INT"
                             else it.float_message(sysid, VEHICLE_COMPID))
                self.send(sysid, last_sent)

    def mission_download(self, sysid: int,
                         mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
        """Download the vehicle's mission (MISSION_ITEM_INT form)."""
        tm = self.timing
        match = lambda m: (m.get_type() in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK")  # noqa: E731
                           and getattr(m, "mission_type", 0) == mission_type
                           and m.target_system in (0, self.sysid))
        with self.expect(sysid, match) as w:
            count = None
            for attempt in range(tm.mission_retries + 1):
                self.send(sysid, mavlink.MAVLink_mission_request_list_message(
                    sysid, VEHICLE_COMPID, mission_type))
                deadline = time.monotonic() + tm.mission_timeout_s
                while count is None:
                    m = w.get(deadline - time.monotonic())
                    if m is None:
                        break
                    if m.get_type() == "MISSION_COUNT":
                        count = int(m.count)
                    elif m.get_type() == "MISSION_ACK":
                        raise MissionTransferError(
                            sysid, f"mission download refused: {mission_result_name(m.type)}",
                            int(m.type))
                if count is not None:
                    break
            if count is None:
                raise MissionTransferError(sysid, f"mission download: no MISSION_COUNT after "
                                                  f"{tm.mission_retries + 1} attempt(s)")
            out: list[MissionItem] = []
            for seq in range(count):
                item = None
                for attempt in range(tm.mission_retries + 1):
                    self.send(sysid, mavlink.MAVLink_mission_request_int_message(
                        sysid, VEHICLE_COMPID, seq, mission_type))
                    deadline = time.monotonic() + tm.mission_item_timeout_s
                    while True:
                        m = w.get(deadline - time.monotonic())
                        if m is None:
                            break
                        if m.get_type() == "MISSION_ACK":
                            raise MissionTransferError(
                                sysid, f"mission download: item {seq}: "
                                       f"{mission_result_name(m.type)}", int(m.type))
                        if m.get_type() == "MISSION_ITEM_INT" and int(m.seq) == seq:
                            item = MissionItem.from_message(m)
                            break
                    if item is not None:
                        break
                if item is None:
                    self.send(sysid, mavlink.MAVLink_mission_ack_message(
                        sysid, VEHICLE_COMPID, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                        mission_type))
                    raise MissionTransferError(sysid, f"mission download: item {seq} of "
                                                      f"{count} not received after "
                                                      f"{tm.mission_retries + 1} request(s)")
                out.append(item)
            self.send(sysid, mavlink.MAVLink_mission_ack_message(
                sysid, VEHICLE_COMPID, mavlink.MAV_MISSION_ACCEPTED, mission_type))
            return out

    def mission_clear(self, sysid: int,
                      mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> None:
        """MISSION_CLEAR_ALL and its MISSION_ACK."""
        tm = self.timing
        match = lambda m: (m.get_type() == "MISSION_ACK"  # noqa: E731
                           and getattr(m, "mission_type", 0) == mission_type
                           and m.target_system in (0, self.sysid))
        with self.expect(sysid, match) as w:
            for attempt in range(tm.mission_retries + 1):
                self.send(sysid, mavlink.MAVLink_mission_clear_all_message(
                    sysid, VEHICLE_COMPID, mission_type))
                m = w.get(tm.mission_timeout_s)
                if m is None:
                    continue
                if m.type == mavlink.MAV_MISSION_ACCEPTED:
                    return
                raise MissionTransferError(sysid, f"mission clear refused: "
                                                  f"{mission_result_name(m.type)}", int(m.type))
        raise MissionTransferError(sysid, f"mission clear: no MISSION_ACK after "
                                          f"{tm.mission_retries + 1} attempt(s)")


# --------------------------------------------------------------------------------------
# One vehicle, message by message
# --------------------------------------------------------------------------------------
class VehicleSession:
    """The messages of one vehicle in arrival order, over a :class:`GroundStation` (a
    context manager; :meth:`GroundStation.session`).

    For scripts, conformance tests and benchmarks that look at the wire: every message
    from the vehicle is queued from the moment the session opens (the newest
    ``maxlen``), and :meth:`wait` consumes the queue in order -- the messages before the
    match are dropped (they stay in :attr:`latest`), those after it wait for the next
    call, as pymavlink's ``recv_match`` does. The transactions (:meth:`command_long`,
    :meth:`param_set`, :meth:`upload_mission`, ...) are the station's own, with the
    vehicle's answer returned as it came (a refusal is an answer, not an exception), and
    they consume the queue up to that answer. A missing answer raises
    :class:`TimeoutError` naming what was awaited.

    Parameters
    ----------
    gcs : GroundStation
        A started station with ``sysid`` registered.
    sysid : int
        The vehicle.
    maxlen : int
        Messages kept unconsumed at most (the oldest are dropped).
    """

    def __init__(self, gcs: GroundStation, sysid: int, maxlen: int = 20000) -> None:
        self.gcs = gcs
        self.sysid = sysid
        self.link = gcs.vehicle(sysid)
        #: Every STATUSTEXT of the vehicle since the session opened, reassembled, in order.
        self.statustexts: list[str] = []
        self._seen_texts = self.link.statustext_count
        self._expect = gcs.expect(sysid, lambda m: True, maxlen)
        self._w = self._expect.__enter__()
        gcs.add_listener(self._on_message)

    # --- lifetime ---------------------------------------------------------------------
    def close(self) -> None:
        self.gcs.remove_listener(self._on_message)
        self._expect.__exit__(None, None, None)

    def __enter__(self) -> "VehicleSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _on_message(self, sysid: int, m, t_wall: float) -> None:
        # the receive thread: the link has reassembled the text already
        link = self.link
        if sysid == self.sysid and link.statustext_count > self._seen_texts:
            self._seen_texts = link.statustext_count
            self.statustexts.append(link.statustexts[-1][2])

    @property
    def latest(self) -> dict[str, Any]:
        """The latest message of each type from the vehicle."""
        return self.link.messages

    @property
    def received(self) -> int:
        """Frames received from the vehicle (since the station started)."""
        return self.link.rx_frames

    @property
    def heartbeats(self) -> bool:
        """Whether the station sends its HEARTBEAT (to every vehicle it serves)."""
        return self.gcs.heartbeats

    @heartbeats.setter
    def heartbeats(self, on: bool) -> None:
        self.gcs.heartbeats = bool(on)

    # --- sending ----------------------------------------------------------------------
    def pack(self, msg) -> bytes:
        """The frame of ``msg`` as the station sends it to this vehicle (advances the
        link's sequence number)."""
        return self.gcs.pack(msg, self.sysid)

    def send(self, msg) -> bytes:
        """Send ``msg`` to the vehicle; the frame sent."""
        return self.gcs.send(self.sysid, msg)

    def send_raw(self, data: bytes) -> None:
        self.gcs.send_raw(self.sysid, data)

    def heartbeat(self) -> None:
        """One HEARTBEAT now (whether :attr:`heartbeats` is on or not)."""
        self.gcs.send_heartbeat()

    # --- receiving --------------------------------------------------------------------
    def wait(self, types: str | Iterable[str], cond: Callable[[Any], bool] | None = None,
             timeout: float = 5.0, what: str = ""):
        """The next message of one of ``types`` satisfying ``cond`` within ``timeout`` s
        (consumed with those before it); TimeoutError naming ``what`` if none came."""
        types = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout
        while True:
            m = self._w.get(deadline - time.monotonic())
            if m is None:
                raise TimeoutError(f"no {what or '/'.join(sorted(types))} from system "
                                   f"{self.sysid} within {timeout:g} s")
            if m.get_type() in types and (cond is None or cond(m)):
                return m

    def drain(self, seconds: float = 0.0) -> list:
        """Everything queued now and arriving within ``seconds`` (consumed)."""
        deadline = time.monotonic() + seconds
        out = []
        while True:
            m = self._w.get(deadline - time.monotonic())
            if m is None:
                return out
            out.append(m)

    def wait_statustext(self, pattern: str, timeout: float = 5.0, since: int = 0) -> str:
        """The first STATUSTEXT (index in :attr:`statustexts` >= ``since``) containing
        ``pattern``, within ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            for txt in self.statustexts[since:]:
                if pattern in txt:
                    return txt
            since = len(self.statustexts)
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no STATUSTEXT containing {pattern!r} within "
                                   f"{timeout:g} s; seen: {self.statustexts[-5:]!r}")
            self.gcs.wait_message(self.sysid, "STATUSTEXT", min(left, 0.1))

    def _through(self, types: str | Iterable[str], cond: Callable[[Any], bool]) -> list:
        """Consume the queue through the last queued message of ``types`` satisfying
        ``cond`` (the answer a transaction got); the matching messages, in order."""
        types = {types} if isinstance(types, str) else set(types)
        with self._w.cond:
            q = self._w.queue
            last = max((i for i, m in enumerate(q) if m.get_type() in types and cond(m)),
                       default=-1)
            taken = [q.popleft() for _ in range(last + 1)]
        return [m for m in taken if m.get_type() in types and cond(m)]

    # --- transactions -----------------------------------------------------------------
    def _ack(self, res: CommandResult, timeout: float):
        if res.result is None:
            raise TimeoutError(f"no COMMAND_ACK for command {res.command} from system "
                               f"{self.sysid} within {timeout:g} s")
        return self._through("COMMAND_ACK", lambda m: m.command == res.command)[-1]

    def command_long(self, command: int, *params: float, confirmation: int = 0,
                     timeout: float = 3.0):
        """One COMMAND_LONG (no resend); its COMMAND_ACK message."""
        return self._ack(self.gcs.command_long(self.sysid, command, params, timeout_s=timeout,
                                               retries=0, confirmation=confirmation), timeout)

    def command_int(self, command: int, *params: float, frame: int = 0, x: int = 0,
                    y: int = 0, z: float = 0.0, timeout: float = 3.0):
        """One COMMAND_INT (no resend); its COMMAND_ACK message."""
        return self._ack(self.gcs.command_int(self.sysid, command, params, frame=frame, x=x,
                                              y=y, z=z, timeout_s=timeout, retries=0), timeout)

    def arm(self, arm: bool = True, timeout: float = 3.0):
        return self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0,
                                 timeout=timeout)

    def set_mode(self, custom_mode: int, timeout: float = 3.0):
        return self.command_long(mavlink.MAV_CMD_DO_SET_MODE,
                                 float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                 float(custom_mode), timeout=timeout)

    def _param_answer(self, name: str, call: Callable[[], Any]):
        try:
            call()
        except ParamError as exc:
            raise TimeoutError(str(exc)) from None
        return self._through("PARAM_VALUE", lambda m: _text(m.param_id) == name)[-1]

    def param_get(self, name: str):
        """The PARAM_VALUE of ``name``."""
        return self._param_answer(name, lambda: self.gcs.param_get(self.sysid, name))

    def param_set(self, name: str, value: float, ptype: int = mavlink.MAV_PARAM_TYPE_REAL32):
        """PARAM_SET; the echoed PARAM_VALUE (the old value when refused)."""
        return self._param_answer(name, lambda: self.gcs.param_set(self.sysid, name, value,
                                                                   ptype, strict=False))

    def param_list(self) -> dict[str, Any]:
        """Every parameter: ``name -> PARAM_VALUE`` message."""
        try:
            names = set(self.gcs.param_list(self.sysid))
        except ParamError as exc:
            raise TimeoutError(str(exc)) from None
        got = self._through("PARAM_VALUE", lambda m: _text(m.param_id) in names)
        return {_text(m.param_id): m for m in got}

    def upload_mission(self, items: Sequence[MissionItem]) -> int:
        """Upload ``items``; the MAV_MISSION_RESULT of the vehicle's MISSION_ACK."""
        try:
            self.gcs.mission_upload(self.sysid, items)
            result = mavlink.MAV_MISSION_ACCEPTED
        except MissionTransferError as exc:
            if exc.result is None:
                raise TimeoutError(str(exc)) from None
            result = exc.result
        self._through("MISSION_ACK", lambda m: True)
        return result

    def download_mission(self) -> list[MissionItem]:
        """The vehicle's mission items."""
        try:
            items = self.gcs.mission_download(self.sysid)
        except MissionTransferError as exc:
            raise TimeoutError(str(exc)) from None
        self._through(("MISSION_COUNT", "MISSION_ITEM_INT"), lambda m: True)
        return items


@contextlib.contextmanager
def vehicle_session(address: Any, vehicle_id: int, **station: Any) -> Iterator[VehicleSession]:
    """A started :class:`GroundStation` serving the one vehicle ``vehicle_id`` at
    ``address`` (``station``: its keyword arguments, ``sysid`` being the station's own),
    and that vehicle's :class:`VehicleSession`; both closed on exit."""
    with GroundStation({vehicle_id: address}, **station) as gcs, gcs.session(vehicle_id) as s:
        yield s
