"""A coordinated SITL vehicle's link to its fleet: zenoh, the fleet clock, the channel model.

``auv-sitl --mission FILE --zenoh-connect ENDPOINT`` on a mission with ``[formation]``
is a fleet member: the onboard vehicle (:class:`autopilot.vehicle.Vehicle`) has the mode
COORDINATED (custom mode 31) with the mission's law, MISSION_START enters it, and in it
every control period runs what the in-process runner (:func:`fleet.sim.run_mission`)
runs for one vehicle, in the same order: the record due is published (every
``[channel] message_period_s``, the same staggered phase as in-process: the vehicle's
index in the mission), the records heard through zenoh are passed through the acoustic
channel model *at this receiver* (:class:`comms.channel.AcousticChannel` seeded with the
mission's seed: every link sender -> receiver draws the same fate sequence as
in-process) and handed to the vehicle, whose neighbour table admits them; the vehicle's
coordination law gives the reference, and its own law runs on its formation path frozen
at the current mission time. :class:`FleetLink` is the SITL's side of that: it owns no
vehicle state.

Mission time, the clock of the records and of the formation, is the fleet's clock: the
supervisor's formation-reference records (``fleet/<fleet>/frp``, twice per second of
simulation time: the fleet's mission time and mean path parameter) carry
``F = K (wall - W0)``, ``W0`` the instant the fleet's MISSION_START burst left, and each
control period is stamped with ``F`` at its scheduled wall instant
(:meth:`FleetLink.fleet_time`). So vehicles that handled their MISSION_START a few
milliseconds apart (hundreds of ms of simulation at K = 10 on a loaded machine) still
agree on the time, and a restarted vehicle joins the fleet's clock. Before the first FRP
record the clock is the time since the mode started plus ``--mission-time``. A
restarted vehicle numbers its records above anything its previous process can have sent
(:func:`autopilot.coordinated.start`), so that its neighbours accept them.

Differences from in-process, by construction: a record crosses zenoh in well under a
millisecond of wall time but is processed at the receiver's next control period, so it is
one control period old where the in-process runner's is fresh (the prediction at the
reference rate covers that); the vehicles' clocks start within a control period of each
other (the supervisor sends every MISSION_START in one tight loop); the channel's range
limit uses the sender's true position at send time (attached to the zenoh sample as
simulation truth, :meth:`comms.zenoh_transport.CoordTransport.publish`) and the
receiver's at the period it processes the record, one control period later than
in-process (a record without the attachment, from a foreign publisher, is in range); the
rate budget and the Gilbert-Elliott state are per link as in-process. Records that
arrive while the vehicle is not in COORDINATED are discarded (a fresh neighbour table
starts with the mode).

Zenoh: one session per vehicle (peer mode, multicast scouting off, loopback endpoints),
connected to the supervisor's listening endpoint; unicast gossip introduces the vehicles
to each other (:mod:`comms.zenoh_transport`). A vehicle subscribes to its graph
neighbours' records only (and the FRP), so zenoh routes each record to the neighbours
(and the supervisor), not to the whole fleet.
"""
from __future__ import annotations

import math
import re
import sys
import threading
import time
from typing import Any, Callable, Sequence

from autopilot.coordinated import Outgoing
from autopilot.loop import LoopState
from comms.channel import AcousticChannel, ChannelConfig
from comms.coordination import CoordRecord, RecordError, clip_aux, decode
from comms.zenoh_transport import RecordKind

__all__ = ["FleetLink", "fleet_key", "FLEET_MAX_LAG_S"]

#: Pacing: how far (wall s) a coordinated vehicle may fall behind its schedule before it
#: gives up catching up and re-anchors its clock. A lone SITL re-anchors after 0.25 s (it
#: never sprints); in a fleet a re-anchored clock stays behind the others for good, which
#: the coordination then sees as a permanent delay of K times the stall. So a vehicle of a
#: fleet catches up (runs unpaced until it is back on schedule) after stalls up to this.
FLEET_MAX_LAG_S = 10.0


def fleet_key(name: str) -> str:
    """A mission name as one zenoh key chunk (letters, digits, ``_``, ``-``)."""
    key = re.sub(r"[^A-Za-z0-9_\-]", "-", name)[:64]
    return key or "fleet"


class FleetLink:
    """The SITL's link to the fleet (see the module docstring).

    Parameters
    ----------
    vehicle_id : int
    neighbours : iterable of int
        The vehicle's graph neighbours (records from anyone else are dropped on arrival).
    link : comms.channel.LinkConfig
        The mission's channel model, applied at this receiver.
    seed : int
        The mission's seed (the channel's fate sequences).
    speedup : float
        The SITL's speed-up ``K`` (the fleet clock is ``K`` times wall time).
    mission_time0 : float
        Mission time at the mode's start until the first FRP record, s.
    clock : callable
        Wall clock, s (``time.monotonic``).
    duration_s : float
        The mission's duration: an FRP record whose time is outside ``[0, duration_s +
        60]`` is dropped (``dropped["frp_range"]``).

    Notes
    -----
    Plausibility (besides the neighbour table's own, :class:`autopilot.neighbours.
    RecordScreen`): a neighbour's record stamped more than :attr:`max_ahead_s` after this
    vehicle's fleet clock (``K * FLEET_MAX_LAG_S + 2`` s plus the link's largest delay: a
    vehicle that fell behind catches up within ``FLEET_MAX_LAG_S`` wall seconds) is
    dropped before the channel model holds it back (``dropped["future"]``): held, it would
    hold back every later record of that sender too. An FRP record whose clock offset is
    ahead of the best one so far by more than ``K * FLEET_MAX_LAG_S`` is dropped
    (``dropped["frp_future"]``): true records only ever fall behind the best (they are
    read late, never early).
    """

    def __init__(self, vehicle_id: int, neighbours, link, seed: int, *, speedup: float = 1.0,
                 mission_time0: float = 0.0,
                 clock: Callable[[], float] = time.monotonic,
                 duration_s: float = math.inf) -> None:
        self.vid = vehicle_id
        self.neighbours = frozenset(neighbours)
        self.channel = AcousticChannel(ChannelConfig(link), seed=int(seed))
        self.speedup = float(speedup)
        self.t0 = float(mission_time0)
        self._clock_fn = clock
        self.transport: Any = None
        self.sent = 0
        self.send_errors = 0
        self.decode_errors = 0
        self._lock = threading.Lock()
        self._inbox: list = []
        self._frp: tuple[float, float] | None = None     # (record time s, wall at receipt)
        self._best = -math.inf      # max of F_rec - K wall_rec over the FRP records
        self._c: float | None = None
        self._w0 = math.inf
        self._last_offer: dict[int, float] = {}
        self.duration_s = float(duration_s)
        self.max_ahead_s = (self.speedup * FLEET_MAX_LAG_S + 2.0
                            + float(getattr(link, "delay_s", 0.0))
                            + float(getattr(link, "jitter_s", 0.0)))
        self.dropped = {"future": 0, "frp_future": 0, "frp_range": 0}

    # records arrive on a zenoh thread
    def on_record(self, item) -> None:
        """The transport's callback: an FRP record sets the clock, others are queued."""
        if item.kind is RecordKind.FRP:
            t = item.record.t_ms * 1e-3
            if not 0.0 <= t <= self.duration_s + 60.0:
                self.dropped["frp_range"] += 1
                return
            K = self.speedup
            if self._best > -math.inf and (t - K * item.t_wall) - self._best > \
                    K * FLEET_MAX_LAG_S:
                self.dropped["frp_future"] += 1
                return
            self._frp = (t, item.t_wall)
            return
        with self._lock:
            self._inbox.append(item)

    def fleet_time(self, t: float, state: LoopState) -> float:
        """Mission time on the fleet's clock of the period at the vehicle's time ``t``.

        The supervisor's FRP records carry the fleet clock ``F = K (wall - W0)``. This
        period's scheduled wall instant is ``w0 + t / K`` (``w0``: the wall instant of sim
        time 0, the minimum of ``wall - t / K`` over the periods so far), so its mission
        time is ``t + c`` with ``c = (F_rec - K wall_rec) + K w0``. Transport and
        scheduling delay only lower ``F_rec - K wall_rec`` (the record was stamped before
        it was read), so its largest value over every FRP record so far is kept: the least
        delayed one of the run. (A window of the last 32 records, 1.6 s of wall time at
        K = 10, would forget it: on a machine loaded for that long every record in the
        window is late, and two vehicles' clocks then differ by K times the delays.)
        Before the first FRP record: ``mission_time0`` plus the time since the mode
        started.
        """
        K = self.speedup
        if K > 0:       # the wall instant of sim time 0 (its earliest estimate)
            self._w0 = min(self._w0, self._clock_fn() - t / K)
        frp, self._frp = self._frp, None
        if frp is not None and K > 0:
            self._best = max(self._best, frp[0] - K * frp[1])
        if self._best > -math.inf and math.isfinite(self._w0):
            self._c = self._best + K * self._w0
        if self._c is None:
            return self.t0 + (t - state.t_mode_start)
        return t + self._c

    def receive(self, t_fleet: float, xy: Sequence[float],
                coordinating: bool) -> list[tuple[Any, float]]:
        """What zenoh brought, through the channel model at this receiver, delivered by
        ``t_fleet``: ``(record, t_received)`` (none unless ``coordinating``)."""
        with self._lock:
            inbox, self._inbox = self._inbox, []
        if not coordinating:
            return []
        xi, yi = xy[0], xy[1]
        channel = self.channel
        for item in inbox:
            rec = item.record
            j = rec.sender
            if j not in self.neighbours:
                continue
            if rec.t_ms * 1e-3 - t_fleet > self.max_ahead_s:
                self.dropped["future"] += 1
                continue
            # offered at the sender's time: a record from a neighbour whose clock is ahead
            # is delivered when this vehicle's clock gets there (never from its future)
            t_send = max(rec.t_ms * 1e-3, self._last_offer.get(j, -math.inf))
            self._last_offer[j] = t_send
            # the true distance: the sender's position when it sent (attached) to this
            # vehicle's now, one control period after the in-process runner's instant
            tr = item.truth_xy
            dist = 0.0 if tr is None else math.hypot(tr[0] - xi, tr[1] - yi)
            channel.offer(t_send, j, self.vid, item.payload, dist)
        heard = []
        for d in channel.deliver(t_fleet + 1e-9):
            try:
                rec = decode(d.payload)
            except RecordError:
                self.decode_errors += 1
                continue
            heard.append((rec, max(d.t_delivered, t_fleet)))
        return heard

    def publish(self, out: Outgoing, xy: Sequence[float]) -> None:
        """Send the vehicle's record (never raises: a failed send is counted and reported
        once on stderr)."""
        try:
            rec = CoordRecord.at(out.sender, out.seq, out.t_s, out.value, clip_aux(out.aux))
            self.transport.publish(rec, truth_xy=(xy[0], xy[1]))
            self.sent += 1
        except Exception as exc:  # noqa: BLE001 - never stop the vehicle's loop
            self.send_errors += 1
            if self.send_errors == 1:
                print(f"auv-sitl: vehicle {self.vid}: record not sent: {exc}",
                      file=sys.stderr, flush=True)
