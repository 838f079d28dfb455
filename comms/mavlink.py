"""The vehicle's MAVLink 2 endpoint: UDP, several ground stations, the protocol handlers.

:class:`VehicleEndpoint` is what a SITL vehicle (``vehicle_sim.sitl``) talks through. It
owns one UDP socket and speaks MAVLink 2 (pymavlink, common dialect) as system ``sysid``,
component 1 (MAV_COMP_ID_AUTOPILOT1). It knows nothing of control laws: the vehicle
gives it a :class:`VehicleHandler` (commands, heartbeats of ground stations, mission
semantics, its state as a :class:`comms.mavlink_codec.VehicleSnapshot`) and a
:class:`comms.mavlink_params.ParamTable`.

Peers. The socket listens on ``udpin:HOST:PORT``; every address a valid frame came from
is a peer for ``peer_timeout_s`` (wall clock, default 5 s) after its last frame, and gets
all broadcast traffic (telemetry, STATUSTEXT, PARAM_VALUE after a set); direct replies
(COMMAND_ACK, mission protocol, PARAM_VALUE of a read or list, requested messages) go
to the requester only. ``udpout:HOST:PORT`` addresses (``--gcs``) are permanent peers,
pushed to from the start as PX4 and ArduPilot SITL do; their replies come back to the
same socket.

Input filtering, in order (each rejection is counted in ``errors_comm`` of SYS_STATUS and
in :class:`LinkCounters`; the frame is otherwise ignored):

1. a datagram is parsed on its own: bytes that are not a frame, a bad CRC or length,
   incompatible flags, a frame cut off at the end of the datagram, a datagram longer
   than :attr:`VehicleEndpoint.MAX_DATAGRAM_BYTES` -> ``bad_frame``;
2. MAVLink 1 frames -> ``mavlink1`` (this endpoint speaks MAVLink 2 only);
3. with signing on, a frame that is unsigned, badly signed, a replay, or stale ->
   ``signature`` (:mod:`comms.mavlink_signing`);
4. a frame whose ``target_system`` is neither 0 nor ``sysid``, or whose
   ``target_component`` is neither 0 nor 1 -> ``foreign_target``;
5. non-finite values where a number is needed (command parameters, parameter values,
   mission item parameters) -> ``non_finite``; the request is refused with the protocol's
   own answer (COMMAND_ACK ``MAV_RESULT_DENIED``, the old PARAM_VALUE, MISSION_ACK
   ``MAV_MISSION_INVALID_PARAMn``) and a STATUSTEXT.

Frames of message ids this dialect does not know (whose CRC cannot be checked) act on
nothing and make no peer; they are counted (``unknown_id``). Nothing that arrives can
raise out of :meth:`VehicleEndpoint.service`: a handler that fails is counted
(``handler_error``) and answered ``MAV_RESULT_FAILED``.

Limits (:mod:`comms.mavlink_limits`, :class:`comms.mavlink_limits.LinkLimits`): the frames
handled per datagram and per second of each sender, the frames of all senders but the
ground stations together, the commands per second and the bytes of direct replies per
second of each sender are bounded; what a limit refuses is counted (``rate_limited``,
``reply_limited``). On an unsigned link the direct replies to a sender never exceed 8
times the bytes of the valid frames it sent (the reply credit: a forged source address
cannot be made a reflector). A PARAM_REQUEST_LIST is answered over several control
periods, one list in progress per sender, as the requester's frames earn the credit. The peer table holds at most :attr:`VehicleEndpoint.MAX_PEERS`
addresses; a ground station (a valid HEARTBEAT of ``type = MAV_TYPE_GCS``) is never evicted
to make room for another peer.

Commands (COMMAND_LONG and COMMAND_INT). The endpoint answers SET_MESSAGE_INTERVAL,
GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES,
REQUEST_PROTOCOL_VERSION, GET_HOME_POSITION and DO_SET_MISSION_CURRENT itself and hands every other command
to the vehicle (which answers ``MAV_RESULT_UNSUPPORTED`` for what it does not know).
Retransmissions: a COMMAND_LONG with ``confirmation > 0`` that repeats a command (same
sender, command id and seven parameters) executed within ``dedupe_window_s`` (wall, 5 s)
is answered with the first execution's result and not executed again (the last
``LinkLimits.dedupe_entries`` commands are remembered, O(1) per command). COMMAND_INT has no
confirmation field, so it is always executed. The legacy SET_MODE message is executed
as MAV_CMD_DO_SET_MODE and acknowledged with ``command = 11`` (its message id), as
ArduPilot does.

Telemetry (:data:`comms.mavlink_codec.STREAMS`) is scheduled in simulation time:
:meth:`VehicleEndpoint.send_due` is called by the vehicle's loop with its sim time;
intervals are changed by MAV_CMD_SET_MESSAGE_INTERVAL (``param2``: interval in us of sim
time, 0 = default, -1 = off). The frames due in one control period leave together, in one
datagram (several if they exceed :attr:`VehicleEndpoint.MAX_TX_DATAGRAM_BYTES`), as
ArduPilot's SITL sends them: one wake-up and one system call at each end instead of one
per frame.
"""
from __future__ import annotations

import errno
import inspect
import math
import os
import select
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

from pymavlink.dialects.v20 import common as mavlink

from .mavlink_codec import (STREAM_BY_ID, STREAMS, LocalGeo, MSG_ID_PROTOCOL_VERSION,
                            VehicleSnapshot, encode_autopilot_version, encode_home_position,
                            encode_protocol_version, pack_fields, pack_frame,
                            statustext_messages)
from .mavlink_limits import Bucket, LinkLimits, RecentCommands
from .mavlink_mission import MissionItem, MissionServer
from .mavlink_params import ParamTable
from .mavlink_signing import SignatureCheck, SigningState

__all__ = [
    "COMPONENT_ID",
    "UdpAddress",
    "parse_udp",
    "CommandRequest",
    "CommandReply",
    "VehicleHandler",
    "LinkCounters",
    "LinkLimits",
    "VehicleEndpoint",
    "recv_datagrams",
]

def recv_datagrams(sock: socket.socket, handle: Callable[[bytes, Any], Any], limit: int,
                   until: Callable[[], bool] | None = None) -> int:
    """Hand the datagrams waiting on the non-blocking UDP ``sock`` to ``handle(data,
    addr)``: at most ``limit``, and no more once ``until()`` is true (checked from the
    second one on). The ICMP errors of a closed peer port (ECONNREFUSED, ECONNRESET) are
    skipped; any other error ends the batch. Returns the datagrams handled."""
    n = 0
    while n < limit:
        if until is not None and n and until():
            break
        try:
            data, addr = sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            break
        except OSError as exc:
            if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                continue
            break
        n += 1
        handle(data, addr)
    return n


#: Our component id (MAV_COMP_ID_AUTOPILOT1).
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1

_HANDLED_HERE = frozenset({
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT,
    mavlink.MAV_CMD_GET_HOME_POSITION,
})


# --------------------------------------------------------------------------------------
# Addresses
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class UdpAddress:
    """A ``udpin:HOST:PORT`` (listen) or ``udpout:HOST:PORT`` (push) address."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_udp(spec: str, default_kind: str = "udpin") -> UdpAddress:
    """Parse ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``udp:HOST:PORT`` (= udpin) or
    ``HOST:PORT`` (= ``default_kind``).

    Raises
    ------
    ValueError
        Naming the text and what was expected.
    """
    text = spec.strip()
    kind = default_kind
    for prefix in ("udpin:", "udpout:", "udp:"):
        if text.startswith(prefix):
            kind = "udpin" if prefix == "udp:" else prefix[:-1]
            text = text[len(prefix):]
            break
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"address {spec!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"address {spec!r}: port {port!r} is not an integer") from None
    if not 0 <= p <= 65535 or (kind == "udpout" and p == 0):
        raise ValueError(f"address {spec!r}: port {p} out of range 1..65535")
    return UdpAddress(kind, host, p)


# --------------------------------------------------------------------------------------
# Handler interface
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CommandRequest:
    """A command as the vehicle sees it.

    Attributes
    ----------
    command : int
        MAV_CMD.
    params : tuple of 7 float
        param1..param7; for COMMAND_INT, param5 and param6 are its integer ``x`` and
        ``y`` (unscaled) and param7 its ``z``.
    source : (int, int)
        Sender's system and component id.
    is_int : bool
        Came as COMMAND_INT (``frame`` then holds its frame).
    frame : int
    legacy_set_mode : bool
        Built from a SET_MODE message.
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source: tuple[int, int] = (0, 0)
    is_int: bool = False
    frame: int = 0
    legacy_set_mode: bool = False


@dataclass(frozen=True)
class CommandReply:
    """The vehicle's answer: a MAV_RESULT, why (STATUSTEXT when refused), and whether
    the refusal was caused by a non-finite parameter (counted as bad input)."""

    result: int
    reason: str = ""
    non_finite: bool = False
    severity: int = mavlink.MAV_SEVERITY_WARNING


class VehicleHandler(Protocol):
    """What the endpoint needs from the vehicle."""

    def snapshot(self, need_nav: bool = True) -> VehicleSnapshot:
        """The vehicle now; ``need_nav`` (optional parameter) says whether the
        NAV_CONTROLLER_OUTPUT figures are needed."""
        ...

    def on_command(self, request: CommandRequest) -> CommandReply: ...

    def on_heartbeat(self, sysid: int, compid: int, mav_type: int) -> None: ...

    def mission_install(self, items: list[MissionItem]) -> tuple[int, str]: ...

    def mission_set_current(self, seq: int) -> str | None: ...


@dataclass
class LinkCounters:
    """What the endpoint has seen and sent."""

    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_frames: int = 0
    tx_frames: int = 0
    tx_datagrams: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0
    ignored: int = 0
    duplicates: int = 0
    #: Addresses that sent a valid frame while the peer table was full of ground stations
    #: (answered, but sent no broadcast traffic).
    peers_refused: int = 0
    rejected: dict = field(default_factory=lambda: {
        "bad_frame": 0, "mavlink1": 0, "signature": 0, "foreign_target": 0,
        "non_finite": 0, "handler_error": 0, "unknown_id": 0, "rate_limited": 0,
        "reply_limited": 0})

    @property
    def errors_comm(self) -> int:
        return sum(self.rejected.values())

    def errors_count(self) -> tuple[int, int, int, int]:
        """SYS_STATUS errors_count1..4: signature, foreign target, MAVLink 1, non-finite."""
        r = self.rejected
        return (r["signature"], r["foreign_target"], r["mavlink1"], r["non_finite"])


class _Peer:
    """One peer's state: when last heard, whether it is a ground station, its budgets."""

    __slots__ = ("last", "gcs", "frames", "commands", "replies", "credit")

    def __init__(self, limits: LinkLimits, now: float, shared: bool = False) -> None:
        self.last = now
        self.gcs = False
        self.credit = 0.0       # reply bytes its valid frames have earned (unsigned links)
        if shared:      # the budget of every sender that is not a ground station
            self.frames = Bucket(limits.shared_frames_per_s, limits.shared_frames_burst, now)
        else:
            self.frames = Bucket(limits.frames_per_s, limits.frames_burst, now)
        self.commands = Bucket(limits.commands_per_s, limits.commands_burst, now)
        self.replies = Bucket(limits.reply_bytes_per_s, limits.reply_bytes_burst, now)


def _finite_int(v: float, lo: int, hi: int) -> int | None:
    if not math.isfinite(v) or v != int(v) or not lo <= v <= hi:
        return None
    return int(v)


# --------------------------------------------------------------------------------------
# The endpoint
# --------------------------------------------------------------------------------------
class VehicleEndpoint:
    """One vehicle's MAVLink 2 link (a context manager: closes its socket on exit).

    Parameters
    ----------
    sysid : int
        System id 1..250.
    handler : VehicleHandler
    params : ParamTable
    listen : str
        ``udpin:HOST:PORT`` to bind (port 0: any free port; see :attr:`port`).
    gcs : sequence of str
        ``udpout:HOST:PORT`` permanent peers.
    signing : SigningState, optional
        Sign everything sent and refuse what is not validly signed.
    geo : LocalGeo
        Home (GLOBAL_POSITION_INT, HOME_POSITION).
    peer_timeout_s, dedupe_window_s : float
        Wall-clock seconds (see the module docstring).
    mission_timeout_s, mission_retries : float, int
        Mission upload timing (:class:`comms.mavlink_mission.MissionServer`).
    stream_hz : mapping of message id to Hz, optional
        Default rates overriding :data:`comms.mavlink_codec.STREAMS` (0 = off).
    limits : LinkLimits, optional
        The budgets of :mod:`comms.mavlink_limits` (default :class:`LinkLimits()`).
    clock : callable
        Wall clock, s.
    """

    MAX_PEERS = 32
    #: Telemetry due in one control period is sent as one datagram of up to this many
    #: bytes (the UDP payload of a 1500-byte Ethernet MTU: never fragmented), or several.
    MAX_TX_DATAGRAM_BYTES = 1472
    MAX_DATAGRAMS_PER_POLL = 256
    MIN_DATAGRAMS_LATE = 16
    #: Longer datagrams are dropped unparsed (one bad frame): 16 frames of the longest
    #: MAVLink 2 frame (280 bytes) and then some; parsing 64 kB of junk costs ~10 ms.
    MAX_DATAGRAM_BYTES = 8192

    def __init__(self, sysid: int, handler: VehicleHandler, params: ParamTable, *,
                 listen: str = "udpin:127.0.0.1:14561", gcs: Sequence[str] = (),
                 signing: SigningState | None = None, geo: LocalGeo | None = None,
                 peer_timeout_s: float = 5.0, dedupe_window_s: float = 5.0,
                 mission_timeout_s: float = 1.5, mission_retries: int = 5,
                 stream_hz: dict[int, float] | None = None,
                 limits: LinkLimits | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (isinstance(sysid, int) and 1 <= sysid <= 250):
            raise ValueError(f"sysid: expected an integer in 1..250, got {sysid!r}")
        self.sysid = sysid
        self.handler = handler
        try:     # ``snapshot(need_nav=...)`` is optional for a handler
            self._snapshot_nav = "need_nav" in inspect.signature(handler.snapshot).parameters
        except (TypeError, ValueError):
            self._snapshot_nav = False
        self.params = params
        self.signing = signing
        self.geo = geo or LocalGeo()
        self.peer_timeout_s = float(peer_timeout_s)
        self.dedupe_window_s = float(dedupe_window_s)
        self.limits = limits or LinkLimits()
        self._clock = clock
        self.counters = LinkCounters()
        addr = parse_udp(listen, "udpin")
        if addr.kind != "udpin":
            raise ValueError(f"listen {listen!r}: expected a udpin: address")
        self._static: list[tuple[str, int]] = []
        for g in gcs:
            a = parse_udp(g, "udpout")
            if a.kind != "udpout":
                raise ValueError(f"gcs {g!r}: expected a udpout: address")
            self._static.append((socket.gethostbyname(a.host), a.port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((addr.host, addr.port))
        except OSError as exc:
            self.sock.close()
            raise OSError(exc.errno, f"cannot listen on {addr}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self._poller = select.poll()
        self._poller.register(self.sock, select.POLLIN)
        self._peers: dict[tuple[str, int], _Peer] = {}
        #: The budgets shared by every sender that is not a ground station (frames) and
        #: of every sender that is not a peer (commands, replies).
        self._shared = _Peer(self.limits, clock(), shared=True)
        self._lists: dict[tuple[str, int], int] = {}     # PARAM_REQUEST_LIST in progress
        self._wake_fd: int | None = None
        self._cause: tuple[str, int] | None = None     # the sender of the frame in hand
        self._tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=COMPONENT_ID)
        if signing is not None:
            signing.configure_outgoing(self._tx)
        self._rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=COMPONENT_ID)
        self._rx.robust_parsing = True
        self._recent = RecentCommands(self.dedupe_window_s, self.limits.dedupe_entries)
        self._chunk_id = 0
        rates = {s.msg_id: s.default_hz for s in STREAMS}
        rates.update(stream_hz or {})
        self.default_interval_s = {mid: (1.0 / hz if hz > 0 else None) for mid, hz in rates.items()}
        self.interval_s: dict[int, float | None] = dict(self.default_interval_s)
        self._next_due: dict[int, float] = {mid: 0.0 for mid in self.interval_s}
        self._next_any = 0.0
        self.mission = MissionServer(handler.mission_install, handler.mission_set_current,
                                     self.send_to, self.statustext,
                                     timeout_s=mission_timeout_s, retries=mission_retries,
                                     clock=clock, count=self._reject,
                                     check_item=getattr(handler, "mission_check_item", None),
                                     prepare=getattr(handler, "mission_prepare", None))
        self.statustexts_sent = 0

    # --- lifetime -----------------------------------------------------------------------
    def close(self) -> None:
        try:
            self._poller.unregister(self.sock)
        except (KeyError, ValueError, OSError):
            pass
        try:
            self.sock.close()
        except OSError:
            pass

    def __enter__(self) -> "VehicleEndpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- peers and sending ----------------------------------------------------------------
    def peers(self) -> list[tuple[str, int]]:
        """Addresses broadcast traffic goes to now."""
        self._expire_peers(self._clock())
        out = list(self._static)
        out.extend(a for a in self._peers if a not in self._static)
        return out

    def ground_stations(self) -> list[tuple[str, int]]:
        """Peers that sent a valid HEARTBEAT of ``type = MAV_TYPE_GCS``."""
        return [a for a, p in self._peers.items() if p.gcs]

    def _expire_peers(self, now: float) -> None:
        stale = [a for a, p in self._peers.items() if now - p.last > self.peer_timeout_s]
        for a in stale:
            del self._peers[a]

    def _touch_peer(self, addr: tuple[str, int], now: float) -> _Peer | None:
        """``addr`` sent a valid frame: make it (or keep it) a peer. When the table is
        full the least recently heard peer that is not a ground station makes room; when
        all are ground stations, ``addr`` is not made a peer (None)."""
        peers = self._peers
        p = peers.get(addr)
        if p is None:
            if len(peers) >= self.MAX_PEERS:
                self._expire_peers(now)
            if len(peers) >= self.MAX_PEERS:
                others = [a for a, q in peers.items() if not q.gcs]
                if not others:
                    self.counters.peers_refused += 1
                    return None
                del peers[min(others, key=lambda a: peers[a].last)]
            p = peers[addr] = _Peer(self.limits, now)
        p.last = now
        return p

    def _budget(self, addr) -> _Peer:
        """The budgets ``addr`` draws from: its own as a peer, else the shared ones."""
        p = self._peers.get(addr)
        return self._shared if p is None else p

    def _pack(self, msg) -> bytes:
        tx = self._tx
        if self.signing is not None:
            self.signing.refresh_outgoing(tx)
            buf = msg.pack(tx)
        else:       # the same bytes as msg.pack(tx), without pymavlink's overhead
            buf = pack_frame(msg, tx.seq, self.sysid, COMPONENT_ID)
        tx.seq = (tx.seq + 1) & 0xFF
        return buf

    def _sendto(self, buf: bytes, addr, frames: int = 1) -> None:
        try:
            self.sock.sendto(buf, addr)
            c = self.counters
            c.tx_frames += frames
            c.tx_datagrams += 1
            c.tx_bytes += len(buf)
        except OSError:
            self.counters.tx_errors += 1   # e.g. ECONNREFUSED from a closed peer port

    def send_to(self, msg, peer) -> None:
        """Send one message to one peer (direct reply), within the peer's reply budget
        (a reply over budget is not sent: ``reply_limited``)."""
        if not self._reply(msg, peer):
            self._reject("reply_limited")

    def _reply(self, msg, peer) -> bool:
        """Send a direct reply if the reply budget and (unsigned) the reply credit of
        ``peer`` allow; whether it was."""
        buf = self._pack(msg)
        n = len(buf)
        b = self._budget(peer)
        if (self.signing is None and b.credit < n) or not b.replies.take(n, self._clock()):
            self._tx.seq = (self._tx.seq - 1) & 0xFF     # not sent: no gap in the sequence
            return False
        if self.signing is None:
            b.credit -= n
        self._sendto(buf, peer)
        return True

    def broadcast(self, msg, peers: list | None = None) -> None:
        """Send one message to every current peer (packed once). Sent while handling a
        frame (a STATUSTEXT of a refusal, the PARAM_VALUE of a set), its bytes times
        the peers are charged to the reply budget of the frame's sender."""
        peers = self.peers() if peers is None else peers
        if not peers:
            return
        buf = self._pack(msg)
        cause = self._cause
        if cause is not None and not self._budget(cause).replies.take(
                len(buf) * len(peers), self._clock()):
            self._tx.seq = (self._tx.seq - 1) & 0xFF
            self._reject("reply_limited")
            return
        for p in peers:
            self._sendto(buf, p)

    def statustext(self, severity: int, text: str) -> None:
        """Broadcast a STATUSTEXT (split into chunks beyond 50 characters)."""
        self._chunk_id = self._chunk_id % 65535 + 1
        self.statustexts_sent += 1
        for m in statustext_messages(severity, text, self._chunk_id):
            self.broadcast(m)

    # --- telemetry ----------------------------------------------------------------------
    def send_due(self, t_sim: float) -> int:
        """Send the telemetry due at simulation time ``t_sim`` (and the next values of
        the parameter lists in progress); returns the telemetry messages sent."""
        if self._lists:
            self._pump_lists()
        if t_sim + 1e-9 < self._next_any:
            return 0
        due = []
        for mid, interval in self.interval_s.items():
            if interval is None:
                continue
            nxt = self._next_due[mid]
            if t_sim + 1e-9 >= nxt:
                due.append(mid)
                nxt += interval
                self._next_due[mid] = nxt if nxt > t_sim else t_sim + interval
        self._update_next_any()
        if not due:
            return 0
        peers = self.peers()
        if not peers:
            return 0
        if self._snapshot_nav:
            snap = self.handler.snapshot(
                need_nav=mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT in due)
        else:
            snap = self.handler.snapshot()
        # the frames of one period go out together, as few datagrams as fit
        # MAX_TX_DATAGRAM_BYTES (one, at the default rates): MAVLink over UDP is a byte
        # stream cut into datagrams, and every ground station parses several frames per
        # datagram (ArduPilot's SITL sends them so too)
        bufs = self._pack_streams(due, snap)
        limit = self.MAX_TX_DATAGRAM_BYTES
        start, size = 0, 0
        for k, b in enumerate(bufs):
            if size and size + len(b) > limit:
                self._send_joined(bufs, start, k, peers)
                start, size = k, 0
            size += len(b)
        if bufs:
            self._send_joined(bufs, start, len(bufs), peers)
        return len(bufs)

    def _pack_streams(self, due: list, snap) -> list[bytes]:
        """The frames of the streams ``due`` of ``snap``, in order: unsigned, straight from
        the encoders' fields (:func:`comms.mavlink_codec.pack_fields`, the bytes
        :meth:`_pack` gives, without building the messages)."""
        geo = self.geo
        if self.signing is not None:
            return [self._pack(m) for mid in due for m in STREAM_BY_ID[mid].encode(snap, geo)]
        tx = self._tx
        seq, sysid = tx.seq, self.sysid
        bufs = []
        for mid in due:
            for cls, args in STREAM_BY_ID[mid].fields(snap, geo):
                bufs.append(pack_fields(cls, args, seq, sysid, COMPONENT_ID))
                seq = (seq + 1) & 0xFF
        tx.seq = seq
        return bufs

    def _send_joined(self, bufs: list, i: int, j: int, peers) -> None:
        data = bufs[i] if j - i == 1 else b"".join(bufs[i:j])
        for p in peers:
            self._sendto(data, p, j - i)

    def _update_next_any(self) -> None:
        nxt = [self._next_due[m] for m, iv in self.interval_s.items() if iv is not None]
        self._next_any = min(nxt) if nxt else math.inf

    def restart_streams(self) -> None:
        """Every active stream due at the next :meth:`send_due`, then at its interval
        from there (a mission start: the ground station's log grid begins at it)."""
        for mid in self._next_due:
            self._next_due[mid] = 0.0
        self._next_any = 0.0

    def set_interval(self, msg_id: int, interval_us: float) -> str | None:
        """Change a stream's interval (us of sim time; 0 default, -1 off); reason if not."""
        if msg_id not in self.interval_s:
            return f"message {msg_id} is not a telemetry stream of this vehicle"
        if interval_us == -1:
            self.interval_s[msg_id] = None
        elif interval_us == 0:
            self.interval_s[msg_id] = self.default_interval_s[msg_id]
        elif interval_us > 0:
            self.interval_s[msg_id] = interval_us * 1e-6
        else:
            return f"interval {interval_us:g} us: expected -1, 0 or > 0"
        self._next_due[msg_id] = 0.0
        self._next_any = 0.0
        return None

    # --- receiving --------------------------------------------------------------------------
    def fileno(self) -> int:
        return self.sock.fileno()

    def set_wake_fd(self, fd: int | None) -> None:
        """A file descriptor (the read end of a non-blocking pipe, e.g. the one given to
        :func:`signal.set_wakeup_fd`) whose becoming readable ends :meth:`service` early;
        what it holds is read and discarded."""
        self._wake_fd = fd

    def service(self, deadline: float) -> float:
        """Receive and handle input until the wall-clock ``deadline`` (s). Returns the
        seconds spent waiting (idle).

        Input never holds the loop past its deadline: datagrams are handled one at a
        time while time remains; when the deadline has already passed (the loop is
        behind), at most :attr:`MIN_DATAGRAMS_LATE` are handled, so that a flood cannot
        starve the control loop (the kernel drops what does not fit its buffer).
        """
        idle = 0.0
        clock = self._clock
        if clock() >= deadline:
            self.poll_input(self.MIN_DATAGRAMS_LATE)
            self.mission.poll()
            return 0.0
        wake = self._wake_fd
        fds = [self.sock] if wake is None else [self.sock, wake]
        while True:
            now = clock()
            timeout = deadline - now
            if timeout <= 0:
                self.mission.poll()
                return idle
            try:
                r, _, _ = select.select(fds, [], [], timeout)
            except (InterruptedError, ValueError, OSError):
                r = []
            idle += clock() - now
            if wake is not None and wake in r:
                try:
                    while os.read(wake, 512):
                        pass
                except OSError:      # drained (EAGAIN) or closed
                    pass
                self.mission.poll()
                return idle
            if r:
                self.poll_input(deadline=deadline)
            else:
                self.mission.poll()
                return idle

    def poll_input(self, max_datagrams: int | None = None, deadline: float | None = None) -> int:
        """Handle the datagrams waiting now: at most ``max_datagrams``, and none after the
        wall-clock ``deadline``."""
        if not self._poller.poll(0):    # nothing waiting (most calls): one cheap syscall
            return 0                    # instead of recvfrom raising BlockingIOError
        limit = self.MAX_DATAGRAMS_PER_POLL if max_datagrams is None else max_datagrams
        clock = self._clock
        until = None if deadline is None else (lambda: clock() >= deadline)
        return recv_datagrams(self.sock, self.handle_datagram, limit, until)

    def _reject(self, kind: str) -> None:
        self.counters.rejected[kind] += 1

    def count_non_finite(self) -> None:
        """For the vehicle: a request refused for a non-finite field."""
        self._reject("non_finite")

    def _reset_parser(self) -> None:
        p = self._rx
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False

    def handle_datagram(self, data: bytes, addr) -> None:
        """Parse and handle one datagram (never raises), within the frame budgets of its
        sender (:mod:`comms.mavlink_limits`): at most ``frames_per_datagram`` frames, and
        none when the sender's bucket (or, for a sender that is not a ground station,
        the shared bucket) is empty; what is left unparsed is one ``rate_limited``."""
        c = self.counters
        c.rx_datagrams += 1
        c.rx_bytes += len(data)
        if len(data) > self.MAX_DATAGRAM_BYTES:
            self._reject("bad_frame")     # no ground station sends this much at once
            return
        now = self._clock()
        peer = self._peers.get(addr)
        shared = self._shared.frames
        allowed = float(self.limits.frames_per_datagram)
        if peer is not None:
            allowed = min(allowed, peer.frames.level(now))
        if peer is None or not peer.gcs:
            allowed = min(allowed, shared.level(now))
        n_max = int(allowed)
        if n_max < 1:
            self._reject("rate_limited")  # dropped unparsed
            return
        p = self._rx
        msgs: list = []
        try:
            m = p.parse_char(data)
            while m is not None:
                msgs.append(m)
                if len(msgs) >= n_max:
                    break
                m = p.parse_char(b"")
        except Exception:
            msgs = []
            self._reject("bad_frame")
            self._reset_parser()
            return
        finally:
            n = max(len(msgs), 1)
            if peer is not None:
                peer.frames.spend(min(n, peer.frames.tokens))
            if peer is None or not peer.gcs:
                shared.spend(min(n, shared.tokens))
        if p.buf_len() > 0:
            # the frame cap reached with bytes left, or a frame cut off at the end
            self._reject("rate_limited" if len(msgs) >= n_max else "bad_frame")
        self._reset_parser()
        self._cause = addr
        try:
            for m in msgs:
                try:
                    self._handle_frame(m, addr)
                except Exception:
                    self._reject("handler_error")
        finally:
            self._cause = None

    def _handle_frame(self, m, addr) -> None:
        if isinstance(m, mavlink.MAVLink_bad_data):
            self._reject("bad_frame")
            return
        raw = m.get_msgbuf()
        if raw[0] != mavlink.PROTOCOL_MARKER_V2:
            self._reject("mavlink1")
            return
        if self.signing is not None and self.signing.check(raw) is not SignatureCheck.OK:
            self._reject("signature")
            return
        if isinstance(m, mavlink.MAVLink_unknown):
            self._reject("unknown_id")     # its CRC cannot be checked: no peer, no action
            return
        self.counters.rx_frames += 1
        src = m.get_srcSystem()
        if src == self.sysid:
            self.counters.ignored += 1     # our own id: an echo or a clash, never a command
            return
        peer = self._touch_peer(addr, self._clock())
        b = self._shared if peer is None else peer
        credit = b.credit + len(raw) * self.limits.reply_credit_per_byte
        b.credit = credit if credit < self.limits.reply_credit_max else self.limits.reply_credit_max
        if peer is not None and not peer.gcs and m.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT \
                and m.type == mavlink.MAV_TYPE_GCS:
            peer.gcs = True
        ts = getattr(m, "target_system", None)
        if ts is not None and ts not in (0, self.sysid):
            self._reject("foreign_target")
            return
        tc = getattr(m, "target_component", None)
        if tc is not None and tc not in (0, COMPONENT_ID):
            self._reject("foreign_target")
            return
        handler = self._DISPATCH.get(m.get_type())
        if handler is None:
            self.counters.ignored += 1
            return
        handler(self, m, addr)

    # --- message handlers -------------------------------------------------------------------
    def _on_heartbeat(self, m, addr) -> None:
        self.handler.on_heartbeat(m.get_srcSystem(), m.get_srcComponent(), m.type)

    def _ack(self, command: int, result: int, m, addr) -> None:
        self.send_to(mavlink.MAVLink_command_ack_message(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()), addr)

    def _command_budget(self, addr) -> bool:
        """Whether the sender may have one more command handled now (else counted)."""
        if self._budget(addr).commands.take(1.0, self._clock()):
            return True
        self._reject("rate_limited")
        return False

    def _on_command_long(self, m, addr) -> None:
        if not self._command_budget(addr):
            return
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        req = CommandRequest(m.command, params, (m.get_srcSystem(), m.get_srcComponent()))
        key = struct.pack("<BBH7d", m.get_srcSystem(), m.get_srcComponent(), m.command,
                          *params)
        now = self._clock()
        if m.confirmation > 0:
            hit = self._recent.get(key, now)
            if hit is not None:
                self.counters.duplicates += 1
                self._ack(m.command, hit, m, addr)
                return
        result = self._execute(req, m, addr)
        self._recent.put(key, now, result)

    def _on_command_int(self, m, addr) -> None:
        if not self._command_budget(addr):
            return
        params = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        req = CommandRequest(m.command, params, (m.get_srcSystem(), m.get_srcComponent()),
                             is_int=True, frame=m.frame)
        self._execute(req, m, addr)

    def _on_set_mode(self, m, addr) -> None:
        if not self._command_budget(addr):
            return
        req = CommandRequest(mavlink.MAV_CMD_DO_SET_MODE,
                             (float(m.base_mode), float(m.custom_mode), 0.0, 0.0, 0.0, 0.0, 0.0),
                             (m.get_srcSystem(), m.get_srcComponent()), legacy_set_mode=True)
        self._execute(req, m, addr, ack_command=mavlink.MAVLINK_MSG_ID_SET_MODE)

    def _execute(self, req: CommandRequest, m, addr, ack_command: int | None = None) -> int:
        after: list = []
        try:
            if req.command in _HANDLED_HERE:
                reply = self._endpoint_command(req, after)
            else:
                reply = self.handler.on_command(req)
        except Exception as exc:
            self._reject("handler_error")
            reply = CommandReply(mavlink.MAV_RESULT_FAILED, f"internal error: {exc}")
        if reply.non_finite:
            self._reject("non_finite")
        self._ack(req.command if ack_command is None else ack_command, reply.result, m, addr)
        if reply.reason and reply.result != mavlink.MAV_RESULT_ACCEPTED:
            self.statustext(reply.severity, reply.reason)
        for msg, broadcast in after:
            if broadcast:
                self.broadcast(msg)
            else:
                self.send_to(msg, addr)
        return reply.result

    def _endpoint_command(self, req: CommandRequest, after: list) -> CommandReply:
        p = req.params
        cmd = req.command
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = _finite_int(p[0], 0, 2**24 - 1)
            if mid is None or not math.isfinite(p[1]):
                return CommandReply(mavlink.MAV_RESULT_DENIED,
                                    f"SET_MESSAGE_INTERVAL: bad message id {p[0]!r} or "
                                    f"interval {p[1]!r}",
                                    non_finite=not (math.isfinite(p[0]) and math.isfinite(p[1])))
            why = self.set_interval(mid, p[1])
            if why:
                return CommandReply(mavlink.MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL: {why}")
            return CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        if cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = _finite_int(p[0], 0, 65535)     # MESSAGE_INTERVAL.message_id is uint16
            if mid is None:
                return CommandReply(mavlink.MAV_RESULT_DENIED,
                                    f"GET_MESSAGE_INTERVAL: bad message id {p[0]!r}",
                                    non_finite=not math.isfinite(p[0]))
            if mid not in self.interval_s:
                us = 0
            else:
                iv = self.interval_s[mid]      # interval_us is int32: longer ones saturate
                us = -1 if iv is None else min(int(round(iv * 1e6)), 2**31 - 1)
            after.append((mavlink.MAVLink_message_interval_message(mid, us), False))
            return CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        if cmd in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                   mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, mavlink.MAV_CMD_GET_HOME_POSITION):
            if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
                mid = _finite_int(p[0], 0, 2**24 - 1)
                if mid is None:
                    return CommandReply(mavlink.MAV_RESULT_DENIED,
                                        f"REQUEST_MESSAGE: bad message id {p[0]!r}",
                                        non_finite=not math.isfinite(p[0]))
                broadcast = p[6] == 2
            elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                mid, broadcast = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, False
            elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
                # superseded by REQUEST_MESSAGE(HOME_POSITION) but not removed; MAVProxy
                # and QGC still poll it
                mid, broadcast = mavlink.MAVLINK_MSG_ID_HOME_POSITION, False
            else:
                mid, broadcast = MSG_ID_PROTOCOL_VERSION, False
            msgs = self.requested_messages(mid)
            if msgs is None:
                return CommandReply(mavlink.MAV_RESULT_UNSUPPORTED,
                                    f"REQUEST_MESSAGE: message {mid} not available")
            after.extend((m, broadcast) for m in msgs)
            return CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        if cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = _finite_int(p[0], 0, 65535)
            if seq is None:
                return CommandReply(mavlink.MAV_RESULT_DENIED,
                                    f"DO_SET_MISSION_CURRENT: bad sequence number {p[0]!r}",
                                    non_finite=not math.isfinite(p[0]))
            why = self.mission.set_current(seq)
            if why:
                return CommandReply(mavlink.MAV_RESULT_DENIED, f"DO_SET_MISSION_CURRENT: {why}")
            return CommandReply(mavlink.MAV_RESULT_ACCEPTED)
        raise AssertionError(cmd)  # pragma: no cover

    def requested_messages(self, msg_id: int) -> list | None:
        """The messages answering a request for ``msg_id`` (None: not available)."""
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [encode_autopilot_version(self.sysid)]
        if msg_id == MSG_ID_PROTOCOL_VERSION:
            return [encode_protocol_version()]
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return [encode_home_position(self.geo, self.handler.snapshot().time_s)]
        spec = STREAM_BY_ID.get(msg_id)
        if spec is None:
            return None
        return spec.encode(self.handler.snapshot(), self.geo)

    # parameters
    def _on_param_request_list(self, m, addr) -> None:
        """Start sending the list to ``addr``: the first values now, the rest over the
        next control periods (:meth:`send_due`); one list in progress per address."""
        if addr in self._lists:
            self.counters.duplicates += 1
            return
        if len(self._lists) >= self.MAX_PEERS:
            self._reject("rate_limited")
            return
        if len(self.params):
            self._lists[addr] = 0
            self._pump_lists((addr,))

    def _pump_lists(self, addrs=None) -> None:
        """Send the next ``param_values_per_period`` values of the lists in progress
        (of ``addrs``, default all), within each requester's reply budget and credit (a
        list whose budget or credit is spent waits for the requester's next frames; the
        list of a requester that is no longer a peer is dropped)."""
        n_params = len(self.params)
        per = self.limits.param_values_per_period
        peers = self._peers
        for addr in list(self._lists if addrs is None else addrs):
            if addr not in peers:
                del self._lists[addr]       # no longer heard: the list is dropped
                continue
            i = self._lists[addr]
            end = min(i + per, n_params)
            while i < end and self._reply(self.params.value_message(i), addr):
                i += 1
            if i >= n_params:
                del self._lists[addr]
            else:
                self._lists[addr] = i

    def _on_param_request_read(self, m, addr) -> None:
        pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        msg = self.params.read_message(pid, int(m.param_index))
        if msg is not None:
            self.send_to(msg, addr)

    def _on_param_set(self, m, addr) -> None:
        pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        if pid not in self.params:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"PARAM_SET: unknown parameter {pid!r}")
            return
        outcome = self.params.set(pid, m.param_value, m.param_type)
        if not math.isfinite(m.param_value):
            self._reject("non_finite")
        self.broadcast(self.params.value_message(self.params.index(pid)))
        if not outcome.accepted:
            self.statustext(mavlink.MAV_SEVERITY_WARNING,
                            f"Parameter refused, kept {outcome.value:g}: {outcome.reason}")

    # mission
    def _on_mission_count(self, m, addr) -> None:
        self.mission.on_count(m, addr)

    def _on_mission_item(self, m, addr) -> None:
        self.mission.on_item(m, addr)

    def _on_mission_request_list(self, m, addr) -> None:
        self.mission.on_request_list(m, addr)

    def _on_mission_request_int(self, m, addr) -> None:
        self.mission.on_request(m, addr, True)

    def _on_mission_request(self, m, addr) -> None:
        self.mission.on_request(m, addr, False)

    def _on_mission_clear_all(self, m, addr) -> None:
        self.mission.on_clear_all(m, addr)

    def _on_mission_ack(self, m, addr) -> None:
        self.mission.on_ack(m, addr)

    def _on_mission_set_current(self, m, addr) -> None:
        why = self.mission.set_current(int(m.seq))
        if why:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"MISSION_SET_CURRENT: {why}")
            return
        for msg in self.requested_messages(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT):
            self.broadcast(msg)

    _DISPATCH: dict[str, Callable] = {
        "HEARTBEAT": _on_heartbeat,
        "COMMAND_LONG": _on_command_long,
        "COMMAND_INT": _on_command_int,
        "SET_MODE": _on_set_mode,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "MISSION_COUNT": _on_mission_count,
        "MISSION_ITEM_INT": _on_mission_item,
        "MISSION_ITEM": _on_mission_item,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
        "MISSION_REQUEST_INT": _on_mission_request_int,
        "MISSION_REQUEST": _on_mission_request,
        "MISSION_CLEAR_ALL": _on_mission_clear_all,
        "MISSION_ACK": _on_mission_ack,
        "MISSION_SET_CURRENT": _on_mission_set_current,
    }
