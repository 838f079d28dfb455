"""The MAVLink mission protocol on the vehicle side (upload, download, clear, set current).

This module is the protocol only: sequencing, timeouts and retries, the storage of the
items exactly as received, and the MISSION_ACK results. What the items *mean* (a path
through the waypoints, a circle, a speed) is the vehicle's business: the
:class:`MissionServer` hands a complete, well-sequenced upload to the vehicle's
``install`` callback, which answers with a MAV_MISSION_RESULT and a reason; only
``MAV_MISSION_ACCEPTED`` replaces the stored mission. Everything else (an error from the
vehicle, an out-of-sequence item, a cancelled or timed-out upload) leaves the previous
mission untouched, both the stored items (what a download returns) and what the vehicle
runs.

Upload (https://mavlink.io/en/services/mission.html): MISSION_COUNT -> the vehicle asks
for each item in turn with MISSION_REQUEST_INT -> MISSION_ITEM_INT (or the float
MISSION_ITEM) -> MISSION_ACK. Vehicle-side rules:

* the request for the expected item is repeated every ``timeout_s`` (wall clock: the
  protocol runs against a ground station in real time) up to ``retries`` times; then the
  upload is abandoned with MISSION_ACK ``MAV_MISSION_OPERATION_CANCELLED`` (default
  1.5 s and 5 retries, the protocol's usual figures);
* an item with the sequence number already received is a duplicate and is ignored (the
  expected one is requested again); an item *ahead* of the expected one ends the upload
  with ``MAV_MISSION_INVALID_SEQUENCE``;
* a MISSION_ACK from the ground station during an upload cancels it (no answer);
* a MISSION_COUNT from the same ground station restarts the upload; from another one
  while an upload runs it is refused with ``MAV_MISSION_DENIED``;
* while the vehicle is getting ready (``prepare`` answers False: the first upload of a
  vehicle without a path loads the waypoint-spline module beside the loop) item 0 is
  requested only once it is ready (the ground station's repeated MISSION_COUNT meanwhile
  restarts the wait; after ``READY_WAIT_S`` the upload is cancelled); the loop never waits
  for it;
* an item the vehicle's ``check_item`` refuses (e.g. an unsupported frame) ends the
  upload at once with the vehicle's MAV_MISSION_RESULT;
* ``count`` above ``max_items`` is refused with ``MAV_MISSION_NO_SPACE``; ``count = 0``
  clears the mission (through ``install`` with no items);
* only ``MAV_MISSION_TYPE_MISSION`` is stored: uploads of fence or rally plans are refused
  with ``MAV_MISSION_UNSUPPORTED``; their downloads report 0 items; clearing them (or
  ``MAV_MISSION_TYPE_ALL``) is accepted.

MISSION_ITEM (float x/y) is accepted and stored in the integer form: global frames as
degrees x 1e7, local frames as metres x 1e4 (the MISSION_ITEM_INT convention). A download
answers MISSION_REQUEST_INT with MISSION_ITEM_INT and MISSION_REQUEST with MISSION_ITEM.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "MissionItem",
    "MissionServer",
    "GLOBAL_FRAMES",
    "LOCAL_FRAMES",
    "DEFAULT_TIMEOUT_S",
    "DEFAULT_RETRIES",
    "DEFAULT_MAX_ITEMS",
]

DEFAULT_TIMEOUT_S = 1.5
DEFAULT_RETRIES = 5
DEFAULT_MAX_ITEMS = 500
#: Longest wait for the vehicle to get ready for an upload (``prepare``), wall s: the
#: ground station's own timeouts decide before (it repeats MISSION_COUNT, or gives up).
READY_WAIT_S = 30.0

#: Frames whose x/y are latitude/longitude (x 1e7 in the integer form).
GLOBAL_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
#: Frames whose x/y are local metres (x 1e4 in the integer form).
LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_ENU,
                          mavlink.MAV_FRAME_LOCAL_OFFSET_NED})


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item in the MISSION_ITEM_INT form, as received (so it reads back
    identical)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @classmethod
    def from_message(cls, msg) -> "MissionItem":
        """From MISSION_ITEM_INT, or from MISSION_ITEM (float x/y converted).

        Raises
        ------
        ValueError
            ``"x"`` or ``"y"`` when a MISSION_ITEM's coordinate is not finite or does not
            fit the integer form.
        """
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            scale = 1e7 if msg.frame in GLOBAL_FRAMES else (1e4 if msg.frame in LOCAL_FRAMES
                                                           else None)
            if scale is not None:
                x, y = _to_int(x, scale, "x"), _to_int(y, scale, "y")
            else:
                x, y = _to_int(x, 1.0, "x"), _to_int(y, 1.0, "y")
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                   int(msg.autocontinue), float(msg.param1), float(msg.param2),
                   float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z),
                   int(getattr(msg, "mission_type", 0) or 0))

    def int_message(self, target_system: int, target_component: int):
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current, self.autocontinue, self.param1, self.param2, self.param3,
            self.param4, self.x, self.y, self.z, self.mission_type)

    def float_message(self, target_system: int, target_component: int):
        scale = 1e7 if self.frame in GLOBAL_FRAMES else (1e4 if self.frame in LOCAL_FRAMES
                                                        else 1.0)
        return mavlink.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current, self.autocontinue, self.param1, self.param2, self.param3,
            self.param4, self.x / scale, self.y / scale, self.z, self.mission_type)


def _to_int(v: float, scale: float, name: str) -> int:
    if not math.isfinite(v):
        raise ValueError(name)
    iv = int(round(v * scale))
    if not -2**31 <= iv < 2**31:
        raise ValueError(name)
    return iv


@dataclass
class _Upload:
    peer: object
    sysid: int
    compid: int
    count: int
    items: list
    started: float
    last_request: float
    tries: int = 0
    waiting: bool = False     # the vehicle is not ready yet: item 0 not requested


class MissionServer:
    """Vehicle side of the mission protocol.

    Parameters
    ----------
    install : callable ``(items) -> (MAV_MISSION_RESULT, reason)``
        Validates and takes over a complete upload (an empty list clears).
    set_current : callable ``(seq) -> reason or None``
        Makes item ``seq`` current (None: done).
    send : callable ``(message, peer)``
        Sends a direct reply to one peer.
    statustext : callable ``(severity, text)``
        Reports a refusal to every peer.
    timeout_s, retries, max_items
        Upload timing and size (see the module docstring).
    clock : callable
        Wall clock, s (``time.monotonic``).
    check_item : callable ``(item) -> (MAV_MISSION_RESULT, reason)`` or None, optional
        The vehicle's check of one item as it arrives (e.g. an unsupported frame): a
        refusal ends the upload at that item, before the rest is requested.
    prepare : callable ``() -> bool``, optional
        Called when an upload of items begins and then at every :meth:`poll` until it
        answers True: whether the vehicle can take the upload now (False: it is getting
        ready beside its loop, e.g. loading a module; item 0 is requested once it is).
    count : callable ``(kind)``, optional
        Counts a refused input: ``"non_finite"`` for an item whose coordinate is not a
        finite number (the endpoint's ``errors_count4``).
    """

    def __init__(self, install: Callable[[list[MissionItem]], tuple[int, str]],
                 set_current: Callable[[int], str | None],
                 send: Callable[[object, object], None],
                 statustext: Callable[[int, str], None], *,
                 timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES,
                 max_items: int = DEFAULT_MAX_ITEMS,
                 clock: Callable[[], float] = time.monotonic,
                 check_item: Callable[[MissionItem], tuple[int, str] | None] | None = None,
                 prepare: Callable[[], bool] | None = None,
                 count: Callable[[str], None] | None = None) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s: expected a duration > 0 s, got {timeout_s!r}")
        if not (isinstance(retries, int) and retries >= 0):
            raise ValueError(f"retries: expected an integer >= 0, got {retries!r}")
        self._install = install
        self._check_item = check_item
        self._prepare = prepare
        self._set_current = set_current
        self._send = send
        self._statustext = statustext
        self.timeout_s = float(timeout_s)
        self.retries = retries
        self.max_items = max_items
        self._clock = clock
        self._count = count
        self.items: list[MissionItem] = []
        self.upload: _Upload | None = None
        self.results: list[int] = []   # MISSION_ACK results sent for uploads (diagnostics)

    # --- helpers -------------------------------------------------------------------------
    def _ack(self, peer, sysid, compid, result: int, mission_type: int = 0) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(sysid, compid, result, mission_type),
                   peer)

    def _fail(self, result: int, reason: str) -> None:
        up = self.upload
        self.upload = None
        if up is None:
            return
        self.results.append(result)
        self._ack(up.peer, up.sysid, up.compid, result)
        self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Mission upload refused: {reason}")

    def _request(self, up: _Upload) -> None:
        seq = len(up.items)
        self._send(mavlink.MAVLink_mission_request_int_message(up.sysid, up.compid, seq, 0),
                   up.peer)
        up.last_request = self._clock()

    # --- upload ----------------------------------------------------------------------------
    def on_count(self, msg, peer) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        up = self.upload
        if up is not None and (up.peer != peer or up.sysid != sysid):
            self._ack(peer, sysid, compid, mavlink.MAV_MISSION_DENIED, mtype)
            self._statustext(mavlink.MAV_SEVERITY_WARNING,
                             "Mission upload refused: another upload is in progress")
            return
        self.upload = None
        if mtype != mavlink.MAV_MISSION_TYPE_MISSION:
            self.results.append(mavlink.MAV_MISSION_UNSUPPORTED)
            self._ack(peer, sysid, compid, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            self._statustext(mavlink.MAV_SEVERITY_WARNING,
                             f"Mission upload refused: mission type {mtype} not supported "
                             "(only flight plans)")
            return
        count = int(msg.count)
        if count > self.max_items:
            self.results.append(mavlink.MAV_MISSION_NO_SPACE)
            self._ack(peer, sysid, compid, mavlink.MAV_MISSION_NO_SPACE)
            self._statustext(mavlink.MAV_SEVERITY_WARNING,
                             f"Mission upload refused: {count} items, at most {self.max_items}")
            return
        now = self._clock()
        self.upload = _Upload(peer, sysid, compid, count, [], now, now)
        if count == 0:
            self._finish()
        elif self._prepare is not None and not self._prepare():
            self.upload.waiting = True          # poll() requests item 0 when ready
        else:
            self._request(self.upload)

    def on_item(self, msg, peer) -> None:
        up = self.upload
        if up is None or up.peer != peer or up.sysid != msg.get_srcSystem() or up.waiting:
            return
        seq = int(msg.seq)
        expected = len(up.items)
        if seq < expected:
            self._request(up)            # a duplicate: ask again for the one we need
            return
        if seq > expected:
            self._fail(mavlink.MAV_MISSION_INVALID_SEQUENCE,
                       f"item {seq} received while item {expected} was expected")
            return
        if int(getattr(msg, "mission_type", 0) or 0) != mavlink.MAV_MISSION_TYPE_MISSION:
            self._fail(mavlink.MAV_MISSION_INVALID,
                       f"item {seq}: mission type {msg.mission_type} in a flight-plan upload")
            return
        try:
            item = MissionItem.from_message(msg)
        except ValueError as exc:
            res = (mavlink.MAV_MISSION_INVALID_PARAM5_X if str(exc) == "x"
                   else mavlink.MAV_MISSION_INVALID_PARAM6_Y)
            v = getattr(msg, str(exc), None)
            if self._count is not None and isinstance(v, float) and not math.isfinite(v):
                self._count("non_finite")
            self._fail(res, f"item {seq}: {exc} is not a finite coordinate")
            return
        if self._check_item is not None:
            bad = self._check_item(item)
            if bad is not None:          # refused at this item, not after the last one
                self._fail(*bad)
                return
        up.items.append(item)
        up.tries = 0
        if len(up.items) == up.count:
            self._finish()
        else:
            self._request(up)

    def _finish(self) -> None:
        up = self.upload
        try:
            result, reason = self._install(list(up.items))
        except Exception as exc:  # the vehicle must not lose its link over a bad mission
            result, reason = mavlink.MAV_MISSION_ERROR, f"internal error: {exc}"
        self.upload = None
        self.results.append(result)
        if result == mavlink.MAV_MISSION_ACCEPTED:
            self.items = [replace(it, current=0) for it in up.items]
        self._ack(up.peer, up.sysid, up.compid, result)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Mission upload refused: {reason}")

    def on_ack(self, msg, peer) -> None:
        up = self.upload
        if up is not None and up.peer == peer and up.sysid == msg.get_srcSystem():
            self.upload = None
            self.results.append(mavlink.MAV_MISSION_OPERATION_CANCELLED)
            self._statustext(mavlink.MAV_SEVERITY_WARNING,
                             f"Mission upload cancelled by the ground station after "
                             f"{len(up.items)} of {up.count} items; previous mission kept")

    def poll(self) -> None:
        """Repeat an unanswered request, or give the upload up (call often)."""
        up = self.upload
        if up is None:
            return
        now = self._clock()
        if up.waiting:
            if self._prepare():
                up.waiting = False
                self._request(up)
            elif now - up.started > READY_WAIT_S:
                self._fail(mavlink.MAV_MISSION_OPERATION_CANCELLED,
                           f"the vehicle was not ready for an upload in {READY_WAIT_S:g} s; "
                           "previous mission kept")
            return
        if now - up.last_request < self.timeout_s:
            return
        if up.tries >= self.retries:
            self._fail(mavlink.MAV_MISSION_OPERATION_CANCELLED,
                       f"timed out waiting for item {len(up.items)} of {up.count} "
                       f"after {self.retries} retries; previous mission kept")
            return
        up.tries += 1
        self._request(up)

    # --- download, clear, current ----------------------------------------------------------
    def on_request_list(self, msg, peer) -> None:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        n = len(self.items) if mtype == mavlink.MAV_MISSION_TYPE_MISSION else 0
        self._send(mavlink.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), n, mtype), peer)

    def on_request(self, msg, peer, int_form: bool) -> None:
        seq = int(msg.seq)
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype != mavlink.MAV_MISSION_TYPE_MISSION or not 0 <= seq < len(self.items):
            self._ack(peer, sysid, compid, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        item = self.items[seq]
        out = item.int_message(sysid, compid) if int_form else item.float_message(sysid, compid)
        self._send(out, peer)

    def on_clear_all(self, msg, peer) -> None:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_ALL):
            result, reason = self._install([])
            if result == mavlink.MAV_MISSION_ACCEPTED:
                self.items = []
            else:
                self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Mission clear refused: {reason}")
        else:
            result = mavlink.MAV_MISSION_ACCEPTED
        self._ack(peer, sysid, compid, result, mtype)

    def set_current(self, seq: int) -> str | None:
        """Make item ``seq`` current (the vehicle decides); a reason when refused."""
        if not 0 <= seq < len(self.items):
            return f"no mission item {seq} (mission has {len(self.items)} items)"
        return self._set_current(seq)
