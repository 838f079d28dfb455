"""A small MAVLink 2 ground-station client (pymavlink) for scripts, tests and benchmarks.

:class:`GroundStation` is a UDP client on its own socket (bound to a free loopback port
unless told otherwise) that talks to one vehicle endpoint as QGroundControl or MAVProxy
would: it sends a GCS HEARTBEAT (``MAV_TYPE_GCS``) every ``heartbeat_period_s`` of wall
time while it waits for anything (switch off with :attr:`GroundStation.heartbeats`), and
every wait has a deadline and raises :class:`TimeoutError` naming what it waited for.

It keeps the latest message of each type from the vehicle (:attr:`latest`) and every
STATUSTEXT (:attr:`statustexts`), so that a test can wait for one thing and still look at
the others.
"""
from __future__ import annotations

import collections
import math
import select
import socket
import time
from typing import Callable, Iterable, Sequence

from pymavlink.dialects.v20 import common as mavlink

from . import mavlink_codec  # noqa: F401  (registers PROTOCOL_VERSION for decoding)
from .mavlink_mission import MissionItem

__all__ = ["GroundStation", "mavlink"]


class GroundStation:
    """A ground station talking to the vehicle at ``vehicle_addr``.

    Parameters
    ----------
    vehicle_addr : (str, int)
        Where the vehicle listens.
    target_system : int
        The vehicle's system id (messages from other systems are ignored).
    sysid, compid : int
        Our ids (255 / 190, MAV_COMP_ID_MISSIONPLANNER, by default).
    bind : (str, int)
        Our socket address (default: a free port on 127.0.0.1).
    signing_key : bytes, optional
        Sign everything we send with this key (link id ``link_id``).
    heartbeat_period_s : float
        Wall-clock period of our heartbeat while waiting (0: never).
    """

    def __init__(self, vehicle_addr: tuple[str, int], target_system: int, *,
                 sysid: int = 255, compid: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
                 bind: tuple[str, int] = ("127.0.0.1", 0), signing_key: bytes | None = None,
                 link_id: int = 1, heartbeat_period_s: float = 0.5) -> None:
        self.vehicle_addr = vehicle_addr
        self.target_system = target_system
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.parser.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.heartbeat_period_s = heartbeat_period_s
        self.heartbeats = heartbeat_period_s > 0
        self._last_hb = -math.inf
        self.latest: dict[str, object] = {}
        self.statustexts: list[str] = []
        self._chunks: dict[int, dict[int, str]] = {}
        self._queue: collections.deque = collections.deque(maxlen=20000)
        self.received = 0
        self.sent_frames: list[bytes] = []
        self.keep_sent = False

    # --- lifetime ---------------------------------------------------------------------
    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> "GroundStation":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    # --- sending ----------------------------------------------------------------------
    def pack(self, msg) -> bytes:
        """The frame of ``msg`` as we would send it (advances our sequence number)."""
        if self.mav.signing.sign_outgoing:
            now = int((time.time() - 1420070400) * 1e5)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, now)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg) -> bytes:
        buf = self.pack(msg)
        self.send_raw(buf)
        return buf

    def send_raw(self, data: bytes) -> None:
        if self.keep_sent:
            self.sent_frames.append(bytes(data))
        try:
            self.sock.sendto(data, self.vehicle_addr)
        except OSError:
            pass

    def heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS,
                                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                    mavlink.MAV_STATE_ACTIVE, 3))
        self._last_hb = time.monotonic()

    # --- receiving --------------------------------------------------------------------
    def _pump(self, timeout: float) -> list:
        now = time.monotonic()
        if self.heartbeats and now - self._last_hb >= self.heartbeat_period_s:
            self.heartbeat()
        if self.heartbeats:
            timeout = min(timeout, max(0.0, self._last_hb + self.heartbeat_period_s - now))
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        out = []
        if not r:
            return out
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            msgs = self.parser.parse_buffer(data) or []
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            for m in msgs:
                if m.get_type() in ("BAD_DATA",) or m.get_srcSystem() != self.target_system:
                    continue
                self.received += 1
                t = m.get_type()
                self.latest[t] = m
                if t == "STATUSTEXT":
                    self._statustext(m)
                out.append(m)
        return out

    def _statustext(self, m) -> None:
        txt = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
        if not m.id:
            self.statustexts.append(txt)
            return
        parts = self._chunks.setdefault(m.id, {})
        parts[m.chunk_seq] = txt
        if len(txt.encode("utf-8")) < 50:        # the last chunk
            self.statustexts.append("".join(parts[i] for i in sorted(parts)))
            del self._chunks[m.id]

    def drain(self, seconds: float = 0.0) -> list:
        """Receive for ``seconds`` (at least one poll); returns what came (consumed)."""
        end = time.monotonic() + seconds
        out = list(self._queue)
        self._queue.clear()
        while True:
            out.extend(self._pump(max(0.0, end - time.monotonic())))
            if time.monotonic() >= end:
                return out

    def wait(self, types: str | Iterable[str], cond: Callable[[object], bool] | None = None,
             timeout: float = 5.0, what: str = ""):
        """The next message of one of ``types`` satisfying ``cond`` within ``timeout`` s.

        Messages are consumed in arrival order: those before the match are dropped (they
        stay in :attr:`latest`), those after it are kept for the next wait (as pymavlink's
        ``recv_match`` does).
        """
        types = {types} if isinstance(types, str) else set(types)
        end = time.monotonic() + timeout
        q = self._queue
        while True:
            while q:
                m = q.popleft()
                if m.get_type() in types and (cond is None or cond(m)):
                    return m
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {what or '/'.join(sorted(types))} from system "
                                   f"{self.target_system} within {timeout:g} s")
            q.extend(self._pump(left))

    def wait_statustext(self, pattern: str, timeout: float = 5.0, since: int = 0) -> str:
        """The first STATUSTEXT (index >= ``since``) containing ``pattern``."""
        end = time.monotonic() + timeout
        while True:
            for txt in self.statustexts[since:]:
                if pattern in txt:
                    return txt
            since = len(self.statustexts)
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no STATUSTEXT containing {pattern!r} within {timeout:g} s; "
                                   f"seen: {self.statustexts[-5:]!r}")
            self._queue.extend(self._pump(left))

    # --- protocols --------------------------------------------------------------------
    def command_long(self, command: int, *params: float, confirmation: int = 0,
                     timeout: float = 3.0):
        """Send COMMAND_LONG and return its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(self.target_system, 1, command,
                                                       confirmation, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout,
                         f"COMMAND_ACK for command {command}")

    def command_int(self, command: int, *params: float, frame: int = 0, x: int = 0, y: int = 0,
                    z: float = 0.0, timeout: float = 3.0):
        p = list(params) + [0.0] * (4 - len(params))
        self.send(mavlink.MAVLink_command_int_message(self.target_system, 1, frame, command,
                                                      0, 0, *p, x, y, z))
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout,
                         f"COMMAND_ACK for command {command}")

    def arm(self, arm: bool = True, timeout: float = 3.0):
        return self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0,
                                 timeout=timeout)

    def set_mode(self, custom_mode: int, timeout: float = 3.0):
        return self.command_long(mavlink.MAV_CMD_DO_SET_MODE,
                                 float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                 float(custom_mode), timeout=timeout)

    def param_set(self, name: str, value: float, ptype: int = mavlink.MAV_PARAM_TYPE_REAL32,
                  timeout: float = 3.0):
        """PARAM_SET; returns the echoed PARAM_VALUE."""
        self.send(mavlink.MAVLink_param_set_message(self.target_system, 1, name.encode(),
                                                    float(value), ptype))
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout,
                         f"PARAM_VALUE {name}")

    def param_get(self, name: str, timeout: float = 3.0):
        self.send(mavlink.MAVLink_param_request_read_message(self.target_system, 1,
                                                             name.encode(), -1))
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout,
                         f"PARAM_VALUE {name}")

    def param_list(self, timeout: float = 10.0) -> dict[str, object]:
        """PARAM_REQUEST_LIST; returns ``name -> PARAM_VALUE`` once all ``param_count`` came."""
        self.send(mavlink.MAVLink_param_request_list_message(self.target_system, 1))
        got: dict[int, object] = {}
        end = time.monotonic() + timeout
        count = None
        while count is None or len(got) < count:
            m = self.wait("PARAM_VALUE", None, max(0.0, end - time.monotonic()),
                          "PARAM_VALUE of a list")
            count = m.param_count
            got[m.param_index] = m
        return {m.param_id: m for m in got.values()}

    def upload_mission(self, items: Sequence[MissionItem], timeout: float = 5.0) -> int:
        """Upload ``items`` (answering MISSION_REQUEST_INT); returns the MISSION_ACK type."""
        self.send(mavlink.MAVLink_mission_count_message(self.target_system, 1, len(items), 0))
        end = time.monotonic() + timeout
        while True:
            m = self.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), None,
                          max(0.0, end - time.monotonic()), "mission upload reply")
            if m.get_type() == "MISSION_ACK":
                return m.type
            it = items[m.seq]
            self.send(it.int_message(self.target_system, 1))

    def download_mission(self, timeout: float = 5.0) -> list:
        """Download the mission as MISSION_ITEM_INT messages."""
        self.send(mavlink.MAVLink_mission_request_list_message(self.target_system, 1, 0))
        n = self.wait("MISSION_COUNT", None, timeout).count
        out = []
        for seq in range(n):
            self.send(mavlink.MAVLink_mission_request_int_message(self.target_system, 1, seq, 0))
            out.append(self.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, timeout))
        self.send(mavlink.MAVLink_mission_ack_message(self.target_system, 1,
                                                      mavlink.MAV_MISSION_ACCEPTED, 0))
        return out


def waypoint_items(points_m: Sequence[tuple[float, float]], *, start_seq: int = 0,
                   frame: int = mavlink.MAV_FRAME_LOCAL_NED) -> list[MissionItem]:
    """NAV_WAYPOINT items at local NED points (m), in the integer form (m x 1e4)."""
    return [MissionItem(start_seq + i, frame, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0,
                        0.0, 0.0, int(round(x * 1e4)), int(round(y * 1e4)), 0.0)
            for i, (x, y) in enumerate(points_m)]


__all__.append("waypoint_items")
