"""The COORDINATED mode: the coordination law on board, around the vehicle's own PF/PT law.

In COORDINATED the vehicle runs, every control period, what chapter 6 of the thesis
describes for one member of the fleet ("divide to conquer", sec. 6.2.1):

1. **Send** (:func:`compose`). When its message is due (every ``period_steps`` control
   periods, at the vehicle's phase, outside the outage windows) the vehicle puts out its
   coordination value (its virtual target's baseline parameter ``tau``, or the law's
   :meth:`value`), its sequence number, the time and the law's auxiliary value.
2. **Hear** (:func:`admit`). The records the link delivered are offered to the
   :class:`autopilot.neighbours.NeighbourTable`, which drops duplicate, reordered and stale
   ones.
3. **Coordinate and control** (:func:`control`). Every neighbour heard within
   ``silence_s`` is predicted forward from its sample time (at the law's common
   reference rate, at the sender's own rate carried in ``aux``, or held:
   :class:`autopilot.coordination.PredictMode`); the coordination law turns that and the
   vehicle's own state into the reference of the vehicle's own law, which runs on the
   vehicle's formation path frozen at the current time (the baseline plus the vehicle's
   offset, (6.1) and (6.16): :meth:`autopilot.formation.Formation.path`).

The send comes first and reads the state at the start of the period, so a simulator that
runs all vehicles' :func:`compose` before any :func:`control` delivers a record sent at
``t`` to the laws that run at ``t`` (the thesis's ideal communication); a vehicle process
runs the three in a row (:meth:`autopilot.vehicle.Vehicle.step`).

Everything here is pure: the time is the caller's (the fleet's mission time), records come
in as decoded objects with ``sender``, ``seq``, ``t_ms``, ``value`` and ``aux``, and what
goes out is an :class:`Outgoing` the caller encodes (:mod:`comms.coordination`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

from .coordination import (CoordinationKind, CoordinationLaw, CoordMemory, CoordOutput,
                           Neighbour, OwnState, PredictMode)
from .formation import Formation
from .frozen import fast_init
from .neighbours import NeighbourTable, Plausibility, next_seq
from .types import ControlOutput, Reference, VehicleState

__all__ = ["CoordinationConfig", "CoordState", "Outgoing", "start", "compose", "admit",
           "control"]


@dataclass(frozen=True)
class CoordinationConfig:
    """What a vehicle is told of its fleet's coordination (part of its task).

    Attributes
    ----------
    kind : CoordinationKind
    law : CoordinationLaw
        This vehicle's coordination law object (gains bound).
    neighbours : tuple of int
        Its neighbours N_i in the communication graph.
    formation : Formation
        The baseline path and the offsets of every vehicle.
    tau0 : float
        Initial parameter of the formation reference point (PT laws).
    target_tau0 : float or None
        Initial parameter of the vehicle's own virtual target (None: the law chooses).
    speed0_m_s, omega0 : float
        The reference of the first period: desired speed (PF laws) and the common
        reference rate ``v_tau`` (PT laws), per s.
    period_steps : int
        Control periods between two of the vehicle's records (>= 1).
    phase : int
        The control period, modulo ``period_steps``, at which it sends (0 <= phase <
        period_steps): the fleet's send phases are staggered over the period.
    outages : tuple of (t_start_s, t_end_s)
        Windows in which the vehicle does not transmit.
    silence_s : float
        A neighbour not heard for longer is left out (s; inf: never).
    predict : PredictMode
        How a neighbour's value is carried forward between records.
    """

    kind: CoordinationKind
    law: CoordinationLaw
    neighbours: tuple[int, ...]
    formation: Formation
    tau0: float = 0.0
    target_tau0: float | None = None
    speed0_m_s: float = 1.0
    omega0: float = 1.0
    period_steps: int = 1
    phase: int = 0
    outages: tuple[tuple[float, float], ...] = ()
    silence_s: float = 10.0
    predict: PredictMode = PredictMode.REFERENCE

    def __post_init__(self) -> None:
        if not (isinstance(self.period_steps, int) and self.period_steps >= 1):
            raise ValueError(f"period_steps: expected an integer >= 1, got {self.period_steps!r}")
        if not (isinstance(self.phase, int) and 0 <= self.phase < self.period_steps):
            raise ValueError(f"phase: expected an integer in 0..{self.period_steps - 1}, "
                             f"got {self.phase!r}")
        if not self.silence_s > 0:
            raise ValueError(f"silence_s: expected a time > 0 s (inf: never), got {self.silence_s!r}")


@fast_init
@dataclass(frozen=True, slots=True)
class Outgoing:
    """The record a vehicle sends: what :class:`comms.coordination.CoordRecord` encodes.

    ``aux`` is the law's raw value (the encoder clips it to the record's range).
    """

    sender: int
    seq: int
    t_s: float
    value: float
    aux: float


class CoordState:
    """The vehicle's coordination memory while in COORDINATED (written only here).

    Attributes
    ----------
    law, cmem : the coordination law and its memory (:class:`CoordMemory`)
    table : NeighbourTable
    memory : the vehicle's own law's memory (its virtual target: ``memory.tau``)
    path : the formation path the law ran on in the last period
    tau_dot : the target's rate over the last period, per s
    last : the last ControlOutput (None before the first period)
    cout : the last CoordOutput (None before the first period)
    aux : the law's auxiliary value of the last period (what is sent)
    seq : the next record's sequence number
    k : control periods since t = 0 on the fleet's clock (the send schedule's counter)
    broadcasts, outage_skipped : records sent, and not sent in an outage window
    nominal_time : time spent with no fresh neighbour, s
    n_fresh : fresh neighbours in the last period
    tau_t : ``tau`` at the start of the last period
    u_d : desired speed of the last period (PF laws; NaN for PT)
    ref_param : the law's reference parameter of the last period (the target itself for
        PF, the FRP copy ``tau_0`` for PT)
    """

    __slots__ = ("law", "cmem", "table", "memory", "path", "tau_dot", "last", "cout", "aux",
                 "seq", "k", "broadcasts", "outage_skipped", "nominal_time", "n_fresh",
                 "tau_t", "u_d", "ref_param", "_static_path")

    def __init__(self, law: CoordinationLaw, cmem: CoordMemory, table: NeighbourTable,
                 memory: Any, path: Any, seq: int, k: int, static_path: Any) -> None:
        self.law = law
        self.cmem = cmem
        self.table = table
        self.memory = memory
        self.path = path
        self.tau_dot = 0.0
        self.last: ControlOutput | None = None
        self.cout: CoordOutput | None = None
        self.aux = 0.0
        self.seq = seq
        self.k = k
        self.broadcasts = 0
        self.outage_skipped = 0
        self.nominal_time = 0.0
        self.n_fresh = 0
        self.tau_t = math.nan
        self.u_d = math.nan
        self.ref_param = math.nan
        self._static_path = static_path

    @property
    def tau(self) -> float:
        """The virtual target's baseline parameter now."""
        return float(self.memory.tau)


def start(cfg: CoordinationConfig, vid: int, ctrl: Any, meas: VehicleState, t: float,
          dt: float) -> CoordState:
    """A fresh coordination state for vehicle ``vid`` entering COORDINATED at mission time
    ``t`` (its own law ``ctrl`` starts on its formation path at ``t``).

    A vehicle that joins after ``t = 0`` (a restarted process) numbers its records above
    anything its previous process can have sent (at most one per message period since
    ``t = 0``), so that its neighbours accept them.
    """
    law = cfg.law
    cmem = law.init_memory(t, cfg.tau0)
    path = cfg.formation.path(vid, t)
    ref0 = Reference(t=t, u_d=cfg.speed0_m_s, tau_d=cfg.tau0, tau_d_dot=cfg.omega0)
    memory = ctrl.init_memory(meas, path, ref0, cfg.target_tau0)
    seq = (int(t / (cfg.period_steps * dt)) + 16) % 65536 if t > 0 else 0
    formation = cfg.formation
    static = formation.path(vid, 0.0) if getattr(formation, "_static", False) else None
    table = NeighbourTable(vid, cfg.neighbours, plausibility=plausibility(cfg, dt))
    return CoordState(law, cmem, table, memory, path, seq, int(round(t / dt)), static)


#: A neighbour's coordination value moves at most this many times the law's nominal rate
#: (:meth:`autopilot.coordination.CoordinationLaw.reference_rate`), over the time between
#: its records plus PLAUSIBLE_SLACK_S; records beyond are dropped as VALUE_JUMP. Measured
#: margin: 0 drops in every example of examples/ (tests/test_plausibility.py).
PLAUSIBLE_RATE_FACTOR = 10.0
PLAUSIBLE_SLACK_S = 5.0


def plausibility(cfg: CoordinationConfig, dt: float) -> Plausibility:
    """What a neighbour of this fleet can have sent (:class:`autopilot.neighbours.
    Plausibility`): its record period, and ten times the law's nominal rate of the value."""
    rate = cfg.law.reference_rate

    def max_rate(value: float) -> float:
        try:
            r = abs(float(rate(float(value))))
        except (ValueError, ZeroDivisionError, OverflowError):
            return math.inf
        return PLAUSIBLE_RATE_FACTOR * r if math.isfinite(r) and r > 0.0 else math.inf

    return Plausibility(record_period_s=cfg.period_steps * dt, max_rate=max_rate,
                        slack_s=PLAUSIBLE_SLACK_S)


def compose(cfg: CoordinationConfig, st: CoordState, vid: int, t: float) -> Outgoing | None:
    """The record due at mission time ``t`` (None: not this period, or an outage).

    It carries the state at the start of the period: the law's value of ``tau`` and the
    auxiliary value of the previous period.
    """
    k, per, phase = st.k, cfg.period_steps, cfg.phase
    if (k - phase) % per != 0 or k < phase:
        return None
    if any(a <= t < b for a, b in cfg.outages):
        st.outage_skipped += 1
        return None
    rec = Outgoing(vid, st.seq, max(t, 0.0), st.law.value(st.tau, st.cmem), st.aux)
    st.seq = next_seq(st.seq)
    st.broadcasts += 1
    return rec


def admit(st: CoordState, heard: Iterable[tuple[Any, float]]) -> None:
    """Offer delivered records ``(record, t_received_s)`` to the neighbour table."""
    update = st.table.update
    for rec, t_recv in heard:
        update(rec, t_recv=t_recv)


def control(cfg: CoordinationConfig, st: CoordState, vid: int, ctrl: Any,
            meas: VehicleState, t: float, dt: float) -> tuple[ControlOutput, CoordOutput]:
    """One period's coordination law and motion-control law at mission time ``t``.

    Returns the vehicle's ControlOutput (its law's command) and the CoordOutput (the
    reference it got); updates ``st``.
    """
    law = st.law
    tau_before = float(st.memory.tau)
    path = st._static_path
    if path is None:
        path = cfg.formation.path(vid, t, tau_before, law.reference_rate(tau_before))
    frp_before = st.cmem.tau0
    silence_s, predict = cfg.silence_s, cfg.predict
    nbs: dict[int, Neighbour] = {}
    entry = st.table.entry
    for j in cfg.neighbours:
        e = entry(j)
        if e is None:
            continue
        age = t - e.t_s
        if age > silence_s:
            continue
        if predict is PredictMode.REFERENCE:
            val = e.value + law.reference_rate(e.value) * age
        elif predict is PredictMode.SENDER:
            val = e.value + e.aux * age
        else:
            val = e.value
        nbs[j] = Neighbour(val, e.aux, age)
    st.n_fresh = len(nbs)
    st.tau_t = tau_before
    last = st.last
    own = OwnState(tau_before, st.tau_dot, last, meas.beta,
                   last.beta_dot if last is not None else 0.0, st.aux)
    cout, st.cmem = law.step(t, dt, own, nbs, path, st.cmem)
    out, st.memory = ctrl.step(meas, path, cout.ref, st.memory, dt)
    st.tau_dot = (out.path_param - tau_before) / dt if dt > 0 else 0.0
    st.last = out
    st.cout = cout
    st.aux = law.aux(out, st.tau_dot, cout.injected)
    if cout.nominal:
        st.nominal_time += dt
    st.path = path
    pf = cfg.kind.is_pf
    st.u_d = cout.ref.u_d if pf else math.nan
    st.ref_param = tau_before if pf else frp_before
    st.k += 1
    return out, cout
