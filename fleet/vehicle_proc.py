"""A coordinated SITL vehicle: ``python -m fleet.vehicle_proc`` = the SITL of
:mod:`vehicle_sim` plus the coordination law on board and its zenoh peer.

::

    python -m fleet.vehicle_proc --id N --mission FILE.toml [auv-sitl options]
        --zenoh-connect tcp/127.0.0.1:PORT [--zenoh-listen tcp/127.0.0.1:PORT]
        [--mission-time T]

Everything of ``auv-sitl`` holds (MAVLink contract, pacing, failsafes, ``docs/mavlink.md``);
what this adds, for a mission with ``[formation]``:

- the vehicle has the mode COORDINATED (custom mode 5) with the mission's own law, and
  MISSION_START enters it;
- in COORDINATED, every control period runs what the in-process runner
  (:func:`fleet.coordinated.run_coordinated`) runs for one vehicle, in the same order: its
  record is published when due (every ``[channel] message_period_s``, the same staggered
  phase as in-process: the vehicle's index in the mission), the records heard through zenoh
  are passed through the acoustic channel model *at this receiver*
  (:class:`comms.channel.AcousticChannel` seeded with the mission's seed: every link
  sender -> receiver draws the same fate sequence as in-process) and admitted by the
  :class:`comms.coordination.NeighbourTable`, the fresh neighbours are predicted forward,
  the coordination law (``autopilot.coordination``) gives the reference and the vehicle's
  own law runs on its formation path frozen at the current mission time
  (:meth:`autopilot.formation.Formation.path`);
- mission time, the clock of the records and of the formation, is the fleet's clock:
  the supervisor's formation-reference records (``fleet/<fleet>/frp``, twice per second
  of simulation time: the fleet's mission time and mean path parameter) carry
  ``F = K (wall - W0)``, ``W0`` the instant the fleet's MISSION_START burst left, and each
  control period is stamped with ``F`` at its scheduled wall instant
  (:meth:`OnboardCoordination._clock`). So vehicles that handled their MISSION_START a
  few milliseconds apart (hundreds of ms of simulation at K = 10 on a loaded machine)
  still agree on the time, and a restarted vehicle joins the fleet's clock. Before the
  first FRP record the clock is the time since MISSION_START plus ``--mission-time``. A
  restarted vehicle numbers its records above anything its previous process can have
  sent, so that its neighbours accept them.

Differences from in-process, by construction: a record crosses zenoh in well under a
millisecond of wall time but is processed at the receiver's next control period, so it is
one control period old where the in-process runner's is fresh (the prediction at the
reference rate covers that); the vehicles' clocks start within a control period of each
other (the supervisor sends every MISSION_START in one tight loop); the channel's range
limit uses the sender's true position at send time (attached to the zenoh sample as
simulation truth, :meth:`comms.zenoh_transport.CoordTransport.publish`) and the
receiver's at the period it processes the record, one control period later than
in-process (a record without the attachment, from a foreign publisher, is in range); the
rate budget and the Gilbert-Elliott state are per link as in-process.

Zenoh: one session per vehicle (peer mode, multicast scouting off, loopback endpoints),
connected to the supervisor's listening endpoint; unicast gossip introduces the vehicles
to each other (:mod:`comms.zenoh_transport`). A vehicle subscribes to its graph
neighbours' records only (and the FRP), so zenoh routes each record to the neighbours
(and the supervisor), not to the whole fleet; records from anyone else would be dropped
on arrival anyway.
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
import threading
import time
from typing import Any, Sequence

__all__ = ["main", "fleet_key", "OnboardCoordination", "FLEET_MAX_LAG_S"]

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


class OnboardCoordination:
    """The coordination layer around one vehicle's :class:`fleet.sim.VehicleRun`.

    Installed by replacing ``run.control``: in COORDINATED (armed) it runs the
    coordinated step, otherwise the vehicle's ordinary loop. The vehicle's coordination
    state is the in-process runner's own (:class:`fleet.coordinated._Coordinated`), and
    :meth:`control` is the body of :func:`fleet.coordinated.run_coordinated`'s loop for
    one vehicle, in the same order (send, deliver, coordinate, control), with zenoh in
    place of the function call. Keep the two in step: the body should become one function
    of ``fleet.coordinated`` that both call.
    """

    def __init__(self, run, mission, transport, *, mission_time0: float = 0.0,
                 index: int = 0, speedup: float = 1.0) -> None:
        from autopilot.loop import Mode
        from comms.channel import AcousticChannel, ChannelConfig

        from .coordinated import _Coordinated
        from autopilot.coordination import PredictMode
        from .sim import VehicleRun

        self.run = run
        self.mission = mission
        self.spec = mission.coordination
        self.vid = run.spec.id
        self.transport = transport
        self.t0 = float(mission_time0)
        self.mode = Mode.COORDINATED
        self._plain_control = VehicleRun.control.__get__(run)
        ch = self.spec.channel
        self.channel = AcousticChannel(ChannelConfig(ch.link), seed=int(mission.seed))
        self.PredictMode = PredictMode
        self._Coordinated = _Coordinated
        dt = mission.sim.control_dt_s
        period = ch.message_period_s if ch.message_period_s is not None else dt
        self.k_per = max(1, int(round(period / dt)))
        n = len(mission.vehicles)
        self.phase = int(round(index * self.k_per / n)) % self.k_per if ch.stagger else 0
        formation = self.spec.formation
        self.static_path = (formation.path(self.vid, 0.0)
                            if getattr(formation, "_static", False) else None)
        self.v = None            # the _Coordinated state, made at MISSION_START
        self.k = 0
        self.sent = 0
        self.send_errors = 0
        self._lock = threading.Lock()
        self._inbox: list = []
        self.speedup = speedup
        self._frp: tuple[float, float] | None = None     # (record time s, wall at receipt)
        self._best = -math.inf      # max of F_rec - K wall_rec over the FRP records
        self._c: float | None = None
        self._w0 = math.inf
        self._last_offer: dict[int, float] = {}
        run.control = self.control

    # records arrive on a zenoh thread
    def on_record(self, item) -> None:
        from comms.zenoh_transport import RecordKind

        if item.kind is RecordKind.FRP:
            self._frp = (item.record.t_ms * 1e-3, item.t_wall)
            return
        with self._lock:
            self._inbox.append(item)

    def _clock(self, t: float) -> float | None:
        """Mission time of this control period on the fleet's clock (None before the
        first FRP record).

        The supervisor's FRP records carry the fleet clock ``F = K (wall - W0)`` (``W0``:
        the instant the fleet's MISSION_START burst left). This period's scheduled wall
        instant is ``w0 + t / K`` (``w0``: the wall instant of sim time 0, the minimum of
        ``wall - t / K`` over the periods so far), so its mission time is
        ``t + c`` with ``c = (F_rec - K wall_rec) + K w0``. Transport and scheduling
        delay only lower ``F_rec - K wall_rec`` (the record was stamped before it was
        read), so its largest value over every FRP record so far is kept: the least
        delayed one of the run. (A window of the last 32 records, 1.6 s of wall time at
        K = 10, would forget it: on a machine loaded for that long every record in the
        window is late, and two vehicles' clocks then differ by K times the delays.)
        """
        frp, self._frp = self._frp, None
        K = self.speedup
        if frp is not None and K > 0:
            self._best = max(self._best, frp[0] - K * frp[1])
        if self._best > -math.inf and math.isfinite(self._w0):
            self._c = self._best + K * self._w0
        return None if self._c is None else t + self._c

    def _start(self, tm: float) -> None:
        """A fresh coordination state at mission time ``tm`` (MISSION_START)."""
        from dataclasses import replace

        run = self.run
        # the in-process state object, on this vehicle's COORDINATED controller
        task = run.task
        v = self._Coordinated.__new__(self._Coordinated)
        saved = run.task
        run.task = replace(task, controllers={**task.controllers,
                                              run.spec.mode: task.controllers[self.mode]})
        try:
            self._Coordinated.__init__(v, run, self.spec, self.mission)
        finally:
            run.task = saved
        if tm != 0.0:
            v.cmem = v.law.init_memory(tm, self.spec.tau0)
        v.init(tm, self.spec)
        dtc = self.mission.sim.control_dt_s
        if tm > 0:
            # a restarted vehicle: its records must be newer (seq) than everything its
            # previous process sent, at most one per message period since t = 0
            v.seq = (int(tm / (self.k_per * dtc)) + 16) % 65536
        self.v = v
        self.k = int(round(tm / dtc))

    def control(self, t: float, dt: float) -> None:
        from comms.coordination import CoordRecord, RecordError, decode, next_seq

        from .coordinated import _aux_clip, coordinate_and_control

        run = self.run
        ls = run.loop_state
        if self.speedup > 0:       # the wall instant of sim time 0 (its earliest estimate)
            self._w0 = min(self._w0, time.monotonic() - t / self.speedup)
        if ls.mode is not self.mode:
            self._clock(t)
            self._plain_control(t, dt)
            return
        tm_own = self._clock(t)
        if not ls.started:
            self._start(tm_own if self._c is not None else self.t0 + (t - ls.t_mode_start))
            run.loop_state = dataclasses.replace(ls, started=True)
        v = self.v
        law = v.law
        spec = self.spec
        ch = spec.channel
        tm = tm_own if self._c is not None else self.t0 + (t - run.loop_state.t_mode_start)
        # 1. send when due (the in-process runner's staggered schedule and outages)
        k = self.k
        if (k - self.phase) % self.k_per == 0 and k >= self.phase:
            if any(a <= tm < b for a, b in ch.outages):
                v.outage_skipped += 1
            else:
                try:
                    rec = CoordRecord.at(v.vid, v.seq, max(tm, 0.0), law.value(v.tau, v.cmem),
                                         _aux_clip(v.aux))
                    v.seq = next_seq(v.seq)
                    v.broadcasts += 1
                    x0, y0 = run.world.state[:2]      # truth, for the receivers' range
                    self.transport.publish(rec, truth_xy=(x0, y0))
                    self.sent += 1
                except Exception as exc:  # noqa: BLE001 - never stop the vehicle's loop
                    self.send_errors += 1
                    if self.send_errors == 1:
                        print(f"fleet.vehicle_proc: vehicle {self.vid}: record not sent: "
                              f"{exc}", file=sys.stderr, flush=True)
        # 2. what zenoh brought, through the channel model at this receiver
        with self._lock:
            inbox, self._inbox = self._inbox, []
        if inbox:
            xi, yi = run.world.state[:2]
        for item in inbox:
            rec = item.record
            j = rec.sender
            if j not in v.neighbour_ids:
                continue
            # offered at the sender's time: a record from a neighbour whose clock is ahead
            # is delivered when this vehicle's clock gets there (never from its future)
            t_send = max(rec.t_ms * 1e-3, self._last_offer.get(j, -math.inf))
            self._last_offer[j] = t_send
            # the true distance: the sender's position when it sent (attached) to this
            # vehicle's now, one control period after the in-process runner's instant
            tr = item.truth_xy
            dist = 0.0 if tr is None else math.hypot(tr[0] - xi, tr[1] - yi)
            self.channel.offer(t_send, j, self.vid, item.payload, dist)
        for d in self.channel.deliver(tm + 1e-9):
            try:
                rec = decode(d.payload)
            except RecordError:
                v.decode_errors += 1
                continue
            v.table.update(rec, t_recv=max(d.t_delivered, tm))
        # 3-4. coordinate and control (the same step as run_coordinated)
        meas = run.world.measure()
        tau_before = float(v.memory.tau)
        path = (self.static_path if self.static_path is not None else
                spec.formation.path(v.vid, tm, tau_before, law.reference_rate(tau_before)))
        ctrl = run.task.controllers.get(self.mode, v.ctrl)   # a parameter set may change it
        out, _ = coordinate_and_control(v, ctrl, meas, path, tm, dt, ch.silence_s, ch.predict)
        run.loop_state = dataclasses.replace(run.loop_state, memory=v.memory)
        run.task = dataclasses.replace(run.task, path=path)
        run.actuate(meas, self.mode.name, out, (out.tau_u, out.tau_v, out.tau_r))
        self.k += 1


def build_parser():
    from vehicle_sim.__main__ import build_parser as sitl_parser

    p = sitl_parser()
    p.prog = "python -m fleet.vehicle_proc"
    p.description = ("A coordinated SITL vehicle: auv-sitl plus the mission's coordination "
                     "law on board and a zenoh peer.")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to (the supervisor's), e.g. "
                        "tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (loopback), repeatable")
    p.add_argument("--mission-time", type=float, default=0.0, metavar="T",
                   help="mission time at MISSION_START until the first FRP record, s (a "
                        "restarted vehicle's estimate)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run one coordinated vehicle; returns the exit status (0, 1 or 2 as auv-sitl)."""
    args = build_parser().parse_args(argv)
    from autopilot.loop import Mode
    from comms.mavlink import parse_udp
    from comms.mavlink_signing import load_key
    from vehicle_sim.__main__ import DEFAULT_PORT_BASE, build_setup
    from vehicle_sim.sitl import Sitl, SitlSettings

    from vehicle_sim.mission import MissionError, load_mission

    if not args.mission:
        print("fleet.vehicle_proc: --mission is required (a mission with [formation])",
              file=sys.stderr)
        return 2
    try:
        mission = load_mission(args.mission)
        spec = mission.vehicle(args.id)
    except MissionError as exc:
        print(f"fleet.vehicle_proc: {exc}", file=sys.stderr)
        return 2
    except KeyError:
        print(f"fleet.vehicle_proc: {args.mission}: no vehicle with id {args.id}",
              file=sys.stderr)
        return 2
    if mission.coordination is None:
        print(f"fleet.vehicle_proc: {args.mission}: no [formation]: run "
              "'python -m vehicle_sim' for an uncoordinated vehicle", file=sys.stderr)
        return 2
    listen = args.mavlink or f"udpin:127.0.0.1:{DEFAULT_PORT_BASE + args.id}"
    try:
        if parse_udp(listen).kind != "udpin":
            raise ValueError(f"--mavlink {listen!r}: expected udpin:HOST:PORT")
        key = load_key(args.signing_key) if args.signing_key else None
        settings = SitlSettings(sysid=args.id, listen=listen, gcs=tuple(args.gcs),
                                speedup=args.speedup, home_deg=args.home,
                                duration_s=args.duration, signing_key=key,
                                mission_timeout_s=args.mission_timeout,
                                mission_retries=args.mission_retries,
                                max_lag_s=FLEET_MAX_LAG_S)
    except ValueError as exc:
        print(f"fleet.vehicle_proc: {exc}", file=sys.stderr)
        return 2
    setup = build_setup(mission, spec, has_path=True)
    controllers = dict(setup.controllers)
    controllers[Mode.COORDINATED] = controllers[spec.mode]
    setup = dataclasses.replace(setup, controllers=controllers, auto_mode=Mode.COORDINATED)
    from comms.zenoh_transport import CoordTransport

    index = [v.id for v in mission.vehicles].index(args.id)
    coord: OnboardCoordination | None = None

    def on_record(item: Any) -> None:
        if coord is not None:
            coord.on_record(item)

    try:
        transport = CoordTransport(fleet_key(mission.name), args.id, listen=args.zenoh_listen,
                                   connect=args.zenoh_connect, on_record=on_record,
                                   hear_other_fleets=False,
                                   senders=mission.coordination.graph.neighbours(args.id))
    except Exception as exc:  # noqa: BLE001 - zenoh refuses the endpoints
        print(f"fleet.vehicle_proc: cannot open the zenoh session: {exc}", file=sys.stderr)
        return 1
    with transport:
        coord = OnboardCoordination(setup.run, mission, transport,
                                    mission_time0=args.mission_time, index=index,
                                    speedup=args.speedup)
        try:
            sitl = Sitl(setup, settings)
        except OSError as exc:
            print(f"fleet.vehicle_proc: {exc}", file=sys.stderr)
            return 1
        sitl.install_signal_handlers()
        print(f"fleet.vehicle_proc: vehicle {args.id} on {listen}, zenoh "
              f"{args.zenoh_listen or '-'} -> {args.zenoh_connect or '-'}, speed-up "
              f"{args.speedup:g}", file=sys.stderr, flush=True)
        return sitl.run_loop()


if __name__ == "__main__":
    sys.exit(main())
