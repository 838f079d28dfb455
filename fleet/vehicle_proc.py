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
  (:meth:`fleet.formation.Formation.path`);
- mission time, the clock of the records and of the formation, is the time since
  MISSION_START plus ``--mission-time`` (0). Every vehicle starts within a control
  period of the others (the supervisor starts them at once), so record times agree
  across processes to that. A restarted vehicle (``--sync-frp``) takes the fleet's
  clock at its MISSION_START from the supervisor's formation-reference records
  (``fleet/<fleet>/frp``: the fleet's mission time and mean path parameter, published by
  the supervisor twice per second of simulation time), and numbers its records above
  anything its previous process can have sent, so that its neighbours accept them.

Differences from in-process, by construction: a record crosses zenoh in a few
milliseconds of wall time, so it is heard about one control period later at speed-up 10
(the prediction at the reference rate covers it); the channel's range limit is not
applied (a receiver does not know the sender's true position; loss, delay, jitter and the
rate budget are); the rate budget and the Gilbert-Elliott state are per link as
in-process.

Zenoh: one session per vehicle (peer mode, multicast scouting off, loopback endpoints),
connected to the supervisor's listening endpoint; unicast gossip introduces the vehicles
to each other (:mod:`comms.zenoh_transport`).
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
import threading
from typing import Any, Sequence

__all__ = ["main", "fleet_key", "OnboardCoordination"]


def fleet_key(name: str) -> str:
    """A mission name as one zenoh key chunk (letters, digits, ``_``, ``-``)."""
    key = re.sub(r"[^A-Za-z0-9_\-]", "-", name)[:64]
    return key or "fleet"


class OnboardCoordination:
    """The coordination layer around one vehicle's :class:`fleet.sim.VehicleRun`.

    Installed by replacing ``run.control``: in COORDINATED (armed) it runs the
    coordinated step, otherwise the vehicle's ordinary loop.
    """

    def __init__(self, run, mission, transport, *, mission_time0: float = 0.0,
                 index: int = 0, sync_frp: bool = False, speedup: float = 1.0) -> None:
        from autopilot.loop import Mode
        from comms.channel import AcousticChannel, ChannelConfig
        from comms.coordination import NeighbourTable

        from .coordinated import PredictMode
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
        self.neighbour_ids = self.spec.graph.neighbours(self.vid)
        self.table = NeighbourTable(self.vid, self.neighbour_ids)
        self.predict = ch.predict
        self.REFERENCE, self.SENDER = PredictMode.REFERENCE, PredictMode.SENDER
        dt = mission.sim.control_dt_s
        period = ch.message_period_s if ch.message_period_s is not None else dt
        self.k_per = max(1, int(round(period / dt)))
        n = len(mission.vehicles)
        self.phase = int(round(index * self.k_per / n)) % self.k_per if ch.stagger else 0
        self.law = None
        self.ctrl = None
        self.cmem = None
        self.memory = None
        self.tau_dot = 0.0
        self.last = None
        self.aux = 0.0
        self.seq = 0
        self.k = 0
        self.sent = 0
        self.decode_errors = 0
        self.started_at = None
        if self.t0 > 0:
            # a restarted vehicle: its records must be newer (seq) than everything its
            # previous process sent, at most one per message period since t = 0
            self.seq = (int(self.t0 / (self.k_per * dt)) + 16) % 65536
        self._lock = threading.Lock()
        self._inbox: list = []
        self.sync_frp = sync_frp
        self.speedup = speedup
        self._frp: tuple[float, float] | None = None     # (record time s, wall at receipt)
        run.control = self.control

    # records arrive on a zenoh thread
    def on_record(self, item) -> None:
        from comms.zenoh_transport import RecordKind

        if item.kind is RecordKind.FRP:
            self._frp = (item.record.t_ms * 1e-3, item.t_wall)
            return
        with self._lock:
            self._inbox.append(item)

    def fleet_clock(self) -> float | None:
        """The fleet's mission time now from the supervisor's last FRP record (None if
        none heard): its time plus the wall time since, times the speed-up."""
        import time

        frp = self._frp
        if frp is None:
            return None
        return frp[0] + (time.monotonic() - frp[1]) * (self.speedup or 1.0)

    def _init(self, t_mission: float, meas, path) -> None:
        from autopilot.types import Reference

        spec = self.spec
        task = self.run.task
        self.ctrl = task.controllers[self.mode]
        self.law = spec.build_law(self.vid, self.ctrl)
        self.cmem = self.law.init_memory(t_mission, spec.tau0)
        g = spec.gains_obj()
        speed0 = float(g.speed_m_s) if spec.law.is_pf else 1.0
        omega0 = 1.0 if spec.law.is_pf else float(g.omega0)
        ref0 = Reference(t=t_mission, u_d=speed0, tau_d=spec.tau0, tau_d_dot=omega0)
        self.memory = self.ctrl.init_memory(meas, path, ref0, self.run.spec.tau0)
        self.tau_dot = 0.0
        self.last = None
        self.aux = 0.0
        self.k = int(round(self.t0 / self.mission.sim.control_dt_s))

    def control(self, t: float, dt: float) -> None:
        from autopilot.coordination import Neighbour, OwnState
        from comms.coordination import AUX_MAX, CoordRecord, RecordError, decode, encode, next_seq

        run = self.run
        ls = run.loop_state
        if ls.mode is not self.mode:
            self._plain_control(t, dt)
            return
        if not ls.started and self.sync_frp:
            clock = self.fleet_clock()
            if clock is not None:      # a rejoining vehicle takes the fleet's clock
                self.t0 = clock
                dtc = self.mission.sim.control_dt_s
                self.seq = (int(self.t0 / (self.k_per * dtc)) + 16) % 65536
        tm = self.t0 + (t - ls.t_mode_start)
        meas = run.world.measure()
        formation = self.spec.formation
        path = formation.path(self.vid, tm)
        if not ls.started:
            self._init(tm, meas, path)
            run.loop_state = dataclasses.replace(ls, started=True)
        law = self.law
        # 1. send when due (the in-process runner's staggered schedule)
        if self.k >= self.phase and (self.k - self.phase) % self.k_per == 0:
            aux = self.aux if math.isfinite(self.aux) else 0.0
            aux = max(-AUX_MAX, min(AUX_MAX, aux))
            rec = CoordRecord.at(self.vid, self.seq, tm, float(self.memory.tau), aux)
            try:
                self.transport.publish(rec)
                self.sent += 1
            except Exception:  # noqa: BLE001 - a closed session must not stop the vehicle
                pass
            self.seq = next_seq(self.seq)
        # 2. what zenoh brought, through the channel model at this receiver
        with self._lock:
            inbox, self._inbox = self._inbox, []
        for item in inbox:
            rec = item.record
            if rec.sender not in self.neighbour_ids:
                continue
            self.channel.offer(min(rec.t_ms * 1e-3, tm), rec.sender, self.vid, item.payload, 0.0)
        for d in self.channel.deliver(tm + 1e-9):
            try:
                rec = decode(d.payload)
            except RecordError:
                self.decode_errors += 1
                continue
            self.table.update(rec, t_recv=max(d.t_delivered, tm))
        # 3. neighbours as known now, the law, the vehicle's own law
        nbs = {}
        silence = self.spec.channel.silence_s
        for j in self.neighbour_ids:
            e = self.table.entry(j)
            if e is None:
                continue
            age = tm - e.t_s
            if age > silence:
                continue
            if self.predict is self.REFERENCE:
                val = e.value + law.reference_rate(e.value) * age
            elif self.predict is self.SENDER:
                val = e.value + e.aux * age
            else:
                val = e.value
            nbs[j] = Neighbour(tau=val, aux=e.aux, age_s=age)
        tau_before = float(self.memory.tau)
        own = OwnState(tau=tau_before, tau_dot=self.tau_dot, last=self.last)
        cout, self.cmem = law.step(tm, dt, own, nbs, path, self.cmem)
        # the controller may have been changed by a parameter set
        ctrl = run.task.controllers.get(self.mode, self.ctrl)
        out, self.memory = ctrl.step(meas, path, cout.ref, self.memory, dt)
        self.tau_dot = (float(out.path_param) - tau_before) / dt if dt > 0 else 0.0
        self.last = out
        self.aux = law.aux(out, self.tau_dot, cout.injected)
        run.loop_state = dataclasses.replace(run.loop_state, memory=self.memory)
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
                   help="mission time at MISSION_START, s (a restarted vehicle's estimate)")
    p.add_argument("--sync-frp", action="store_true",
                   help="at MISSION_START take the mission time from the supervisor's "
                        "formation-reference records (a rejoining vehicle)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run one coordinated vehicle; returns the exit status (0, 1 or 2 as auv-sitl)."""
    args = build_parser().parse_args(argv)
    from autopilot.loop import Mode
    from comms.mavlink import parse_udp
    from comms.mavlink_signing import load_key
    from vehicle_sim.__main__ import DEFAULT_PORT_BASE, build_setup
    from vehicle_sim.sitl import Sitl, SitlSettings

    from .mission import MissionError, load_mission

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
                                mission_retries=args.mission_retries)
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
                                   hear_other_fleets=False)
    except Exception as exc:  # noqa: BLE001 - zenoh refuses the endpoints
        print(f"fleet.vehicle_proc: cannot open the zenoh session: {exc}", file=sys.stderr)
        return 1
    with transport:
        coord = OnboardCoordination(setup.run, mission, transport,
                                    mission_time0=args.mission_time, index=index,
                                    sync_frp=args.sync_frp, speedup=args.speedup)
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
