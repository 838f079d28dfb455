"""Coordination laws that run on board (thesis ch. 6): from the vehicle's own virtual
target and its neighbours' received values to the reference of the vehicle's own law.

Every vehicle runs its own path-following (PF) or path-tracking (PT) law on its own path
(the baseline plus its formation offset, 6.1/6.16). Coordination only changes the
*reference* that law receives, so path convergence (in space) and coordination (in
time) stay decoupled, as in the thesis ("divide to conquer", sec. 6.2.1):

- for PF laws the desired speed ``u_d`` (and ``u_d_dot``), (6.8), (6.9), ... (6.15);
- for PT laws the target parameter ``tau_d`` and the feed-forward rate ``tau_d_dot``
  (the common rate ``v_tau`` of the thesis), (6.33), (6.39), (6.47), (6.48).

The coordination variable is the baseline parameter ``tau`` of each vehicle's virtual
target (what crosses the link, 16 bytes with ``comms.coordination``). Vehicles are in
formation when their targets have the same ``tau``: every vehicle's path is parameterized
by the baseline's ``tau`` (6.16), so the curvature correction of (6.3)
(``s_d2 = s_1 + dy int c_c1 s_dot_1 dt``) is built into the parameterization.

The laws
--------
:class:`LeaderFollowerPF` (6.8), (6.9), (6.10). The leader runs its PF law at ``u_dL``; a follower
at::

    u_dF = kappa_F (u_dL + (2/pi) k_u atan(k_s Delta_s)),
    Delta_s = ubar_0(tau_F) (tau_L - tau_F)                     (6.8)

``Delta_s`` is the baseline arc length between the two targets (to first order in the
difference; exact at the equilibrium). The triangle's along-track offset ``l_i`` of the
thesis's remark is part of the follower's path here (an ``along`` offset), so
``Delta_s = 0`` is the formation. ``u_dF_dot`` is (6.9) with ``Delta_s_dot`` from the
leader's rate (carried in the record's ``aux``) and the follower's own.

:class:`DecentralizedPF` (6.11), (6.14), (6.15), with the path-scale normalization::

    u_d_i = kappa_i(tau_i) [u_d0 - ((u_max - u_min)/(2 pi)) atan(k_c sum_{j in N_i} (tau_i - tau_j))]

``(u_max + u_min)/2 = u_d0`` (6.14) is enforced. ``u_d0``, ``u_min``, ``u_max`` are speeds
*on the baseline*; ``kappa_i = ubar_i(tau)/ubar_0(tau)`` is the ratio of metres of the
vehicle's path to metres of the baseline per unit tau (``1 + dy c_c`` of (6.3) for a lateral
offset; ``R_i/R_0`` for concentric circles, which is the thesis's normalization
``s_hat = s/R``, ``u_hat = u/R`` of sec. 6.3.1.1). At consensus ``tau_i = tau_j`` every vehicle
moves at ``kappa_i u_d0`` and the targets stay abreast. ``k_c`` (per unit tau) scales
the atan's argument; the thesis's (6.15) is ``k_c = 1`` with tau in metres (pipeline) or
radians (circles).

:class:`FRPFormationPT` (6.33): the formation reference point's parameter ``tau_0``
is integrated on board with the global formation feedback::

    tau0_dot = omega_0 (1 - k_f tanh(sum_i Pe_i^T W Pe_i))      (6.33)

and the vehicle's PT law gets ``tau_d = tau_0``, ``tau_d_dot = tau0_dot``; its static
update ``tau_i_dot = tau0_dot - k_v tanh(Phi_Ei)`` with ``Phi_Ei = ... + k_tau (tau_i -
tau_0)`` is then eq. 6.34 exactly. Each vehicle broadcasts ``e_i = Pe_i^T W Pe_i`` in
``aux``; the sum is over itself and every vehicle it hears (Assumption 6.2.2: the graph
must be complete). Each vehicle integrates its own copy of ``tau_0``: with the same data
the copies are equal, but loss and delay give each copy different data (its own error is
fresh, the others' are old), and nothing in (6.33) pulls the copies back together
(measured on the 3-unicycle triangle: a record every 2 s leaves a disagreement of 0.36,
with 30 % loss and 1 s delay 1.8). Beyond the thesis, the record's value carries the
sender's copy (:meth:`FRPFormationPT.value`; no other vehicle's target parameter is
needed by 6.34) and each copy moves toward the mean of those it hears,
``+ k_sync mean_j (tau0_j - tau0_i)``, which is zero when the copies agree (so ideal
communication gives 6.33 exactly) and makes them agree otherwise.

FRP deadlock. Proposition 6.2.3's proof ends with "the path is persistent exciting such
that lim tau0_dot != 0": the lateral error of a unicycle leaves ``V`` only through
``ye ubar tau0_dot sin(delta)`` (eq. 6.32). (6.33) with ``k_f >= 1`` lets ``tau0_dot`` fall to 0
while ``E = sum_i Pe_i^T W Pe_i`` is large (``1 - tanh(E) < 2 exp(-2E)``), and then every
point with ``xe = 0``, ``th_e = delta``, ``Phi_Ei = 0`` and ``ye != 0`` is an equilibrium: a
vehicle beside or ahead of its target (``u >= 0``) waits for a target that waits for the
FRP, which waits for the error to fall (measured on the triangle of sec. 6.3.2.1 with
``k_f = 1``, ``W = I``: every ``u`` falls to 0, ``tau0`` stops at 0.05 and the largest
error stays 5.2). :attr:`FRPGains.rate_floor` keeps ``tau0_dot >= rate_floor omega_0``
(default 0.5), which restores the proof's condition; ``rate_floor = 0`` is (6.33) as
printed, and the mission validator refuses it with ``k_f >= 1``
(:meth:`FRPGains.deadlock_reason`).

:class:`IndividualFormationPT` (6.39): the formation feedback acts on every
vehicle's target instead of on the FRP. (6.39) as printed, ``tau_i_dot = tau0_dot - k_v
sum_j Phi_Ej``, gives *every* vehicle the same correction, so ``d/dt (tau_i - tau_j) = 0``:
initial differences between the targets' parameters never decay, and eq. 6.38 only drives
the *sum* of the ``Phi_Ej`` to zero (measured: the 3-unicycle case of sec. 6.3.2.1 with
``tau(0) = (0, 2, 0)`` keeps a disagreement of 1.99 for ever; tests/test_coordination_pt.py).
The law here adds each vehicle's own gradient eq. 6.31 to the global sum, saturated as the
other PT updates (4.28, 5.50, 6.34)::

    tau_i_dot = omega_0 - k_v tanh(Phi_Ei + S),   S = sum_j Phi_Ej (all vehicles, i included)

``V`` of eq. 6.28 then decreases: ``sum_i Phi_Ei tanh(Phi_Ei + S) = sum_i Phi_Ei (tanh(Phi_Ei
+ S) - tanh S) + S tanh S >= 0`` (each term, tanh being increasing), with equality only
at ``Phi_Ei = 0`` for all i, so every target converges, and the global term still slows
the whole formation when one vehicle lags. ``own_feedback = false`` gives (6.39) alone
(saturated). ``tau0_dot = omega_0`` (the feedback is in ``tau_i`` itself). Each vehicle
broadcasts its own ``Phi_Ei`` in ``aux``; ``S`` is its own last ``Phi_Ei`` plus the
received ones, injected through ``tau_d`` (below).

:class:`DecentralizedPT` (6.47), (6.48): with the Laplacian term in the target's gradient::

    Phi_i = phi_i + k_c sum_{j in N_i} (tau_i - tau_j),   tau_d_dot = v_tau0 = omega_0

With a vehicle law whose target update is **filtered** (``UnicyclePT`` with
``TauLaw.FILTERED``: ``tau_dot = tau_d_dot + w``, ``w_dot = -lambda_f (w + mu Phi_e)``),
this is the second-order law (6.48) exactly, ``k1_i = lambda_f``, ``k2_i = mu``:
``tau_i_dot = tau~_i_dot + v_tau0``, ``tau~_i_ddot = -k1 [tau~_i_dot + k2 (sum_j (tau_i -
tau_j) + phi_i)]``. With a **static** update (``UnicyclePT`` ``TauLaw.STATIC`` or
``AUVPathTracking``, which has only the static law) it is the first-order law
``tau_i_dot = v_tau0 - k_v tanh(phi_i + k_c sum_j (tau_i - tau_j))``, for which
``V = sum_i V_i + (k_c/2) T^T L T`` has ``V_dot <= 0`` by the argument of eqs. 6.29 to 6.32 with
``k_tau (tau_i - tau_0)`` replaced by ``k_c (L T)_i`` (``T^T L 1 = 0``, as in 6.46).
That is how the AUV case "casts into the same strategy" (sec. 6.2): the AUV's PT law
(5.50) has the same ``Phi_e`` structure with ``lambda k_tau`` in place of ``k_tau``.

How the PT laws are driven without changing them. The vehicle's law computes
``Phi_e = phi + k_tau_eff (tau - tau_d)`` (``k_tau_eff = k_tau`` for the unicycle,
``lambda k_tau`` for the AUV, :func:`tau_weight`). To make its last term equal a wanted
coordination term ``C``, the coordination law hands it ``tau_d = tau - C / k_tau_eff``
(``tau`` the vehicle's own current target parameter). The kinematic laws use ``tau_d``
nowhere else (their feed-forward is ``tau_d_dot``), so the update is exactly the one
above. What is not exact: the backstepping stages differentiate ``Phi_e`` assuming
``d tau_d/dt = tau_d_dot``; with the injected ``tau_d`` that derivative is off by the rate
of the coordination term, which only enters the dynamic stage's feed-forward
(``alphadot``); the kinematic-plant cases of the thesis do not see it.

Loss, delay and silence. The laws take the neighbours' values *as the receiver knows
them now* (the fleet layer predicts them forward from their sample time, see
``comms.coordination.NeighbourTable.predict``) and only those still fresh: a neighbour
not heard within the silence timeout is simply absent (a missing edge). With no
neighbour left, every law reduces to the vehicle's nominal motion (``u_d = kappa u_d0``;
``tau_d = tau`` so ``Phi_e = phi``; the FRP copy integrates with the vehicle's own error
only), and it rejoins when records return. :attr:`CoordOutput.nominal` says so.

All laws are pure: scalar ``math``, no clock, no I/O; memory is explicit
(:class:`CoordMemory`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Mapping, Protocol, runtime_checkable

from .frozen import fast_init
from .paths import Path
from .types import ControlOutput, Reference

__all__ = [
    "SpeedReference",
    "CoordinationKind",
    "CoordinationLaw",
    "Neighbour",
    "OwnState",
    "CoordOutput",
    "CoordMemory",
    "LeaderFollowerPFGains",
    "LeaderFollowerPF",
    "DecentralizedPFGains",
    "DecentralizedPF",
    "FRPGains",
    "FRPFormationPT",
    "IndividualPTGains",
    "IndividualFormationPT",
    "DecentralizedPTGains",
    "DecentralizedPT",
    "tau_weight",
    "path_scale",
    "formation_error_weight",
    "PredictMode",
    "LAW_GAINS",
    "AUX_IS_RATE",
]

_TWO_OVER_PI = 2.0 / math.pi


class SpeedReference(Enum):
    """What the PF coordination laws' desired speed means (module doc, "Side-slip")."""

    #: The speed along the path, ``vt``; the law hands ``u_d = vt_d cos(beta)`` to the
    #: vehicle's surge loop (beta measured). The virtual target moves at ``vt cos psi_e``
    #: (5.16), so this is what keeps the targets abreast when side-slip differs between
    #: vehicles (different curvatures).
    TOTAL = "total"
    #: The surge speed ``u`` itself, as (6.8), (6.9), ... (6.15) write it: exact for a unicycle and
    #: for AUVs with equal side-slip ("homogeneous AUVs", sec. 6.1.2.2).
    SURGE = "surge"


class CoordinationKind(Enum):
    """The coordination laws of chapter 6 (``[formation] law`` in a mission file)."""

    LEADER_FOLLOWER_PF = "leader-follower-pf"  #: (6.8), (6.9), (6.10)
    DECENTRALIZED_PF = "decentralized-pf"      #: (6.11), (6.14), (6.15)
    FRP_PT = "frp-pt"                          #: (6.33)
    INDIVIDUAL_PT = "individual-pt"            #: (6.39), saturated
    DECENTRALIZED_PT = "decentralized-pt"      #: (6.47), (6.48)

    @property
    def is_pf(self) -> bool:
        return self in (CoordinationKind.LEADER_FOLLOWER_PF, CoordinationKind.DECENTRALIZED_PF)

    @property
    def needs_complete_graph(self) -> bool:
        """Centralized laws with global formation feedback (Assumption 6.2.2)."""
        return self in (CoordinationKind.FRP_PT, CoordinationKind.INDIVIDUAL_PT)


# --------------------------------------------------------------------------------------
# Inputs and outputs
# --------------------------------------------------------------------------------------
@fast_init
@dataclass(frozen=True, slots=True)
class Neighbour:
    """What the vehicle knows of one neighbour now.

    Attributes
    ----------
    tau : float
        The neighbour's coordination value (its target's baseline parameter), predicted
        to the current time.
    aux : float
        Its auxiliary value as received (rate, formation error or Phi: law-specific,
        see each law's :meth:`aux`).
    age_s : float
        Age of the sample it comes from, s.
    """

    tau: float
    aux: float = 0.0
    age_s: float = 0.0


@fast_init
@dataclass(frozen=True, slots=True)
class OwnState:
    """The vehicle's own coordination state at the start of a control period.

    Attributes
    ----------
    tau : float
        Its virtual target's parameter now (the law's memory before this period).
    tau_dot : float
        The target's rate over the previous period (per s; 0 before the first).
    last : ControlOutput or None
        The previous period's control output (errors, Phi), None before the first.
    beta, beta_dot : float
        Measured side-slip (rad) and the law's side-slip rate of the previous period
        (rad/s); 0 for a unicycle. Used to turn a desired speed along the path into a
        surge speed (:class:`SpeedReference`).
    aux : float
        The law's own auxiliary value of the previous period (what the vehicle
        broadcasts; 0 before the first).
    """

    tau: float
    tau_dot: float = 0.0
    last: ControlOutput | None = None
    beta: float = 0.0
    beta_dot: float = 0.0
    aux: float = 0.0


@fast_init
@dataclass(frozen=True, slots=True)
class CoordOutput:
    """One period's coordination result.

    Attributes
    ----------
    ref : Reference
        What the vehicle's own law gets this period.
    term : float
        The law's coordination term (``Delta_s``, ``k_c (L T)_i``, the formation error sum,
        ...), for logs.
    nominal : bool
        True when no neighbour contributed (silence: the vehicle runs nominally).
    injected : float
        The term injected through ``tau_d`` (PT laws), ``k_tau_eff (tau - tau_d)``.
    extras : dict or None
        Law-specific figures (None: none).
    """

    ref: Reference
    term: float = 0.0
    nominal: bool = False
    injected: float = 0.0
    extras: Mapping | None = field(default=None, compare=False)


@fast_init
@dataclass(frozen=True, slots=True)
class CoordMemory:
    """Coordination memory: the on-board copy of the FRP's parameter ``tau_0`` (PT laws
    with a formation reference point; unused otherwise)."""

    tau0: float = 0.0


@runtime_checkable
class CoordinationLaw(Protocol):
    """The interface every coordination law implements (:class:`LeaderFollowerPF`,
    :class:`DecentralizedPF`, :class:`FRPFormationPT`, :class:`IndividualFormationPT`,
    :class:`DecentralizedPT`); the onboard vehicle and the fleet drive a law only
    through it.

    One control period: the vehicle calls :meth:`step` with its own state and the
    neighbours it hears, gives ``out.ref`` to its own PF/PT law, runs that law, and then
    broadcasts :meth:`value` and :meth:`aux` (the record's ``tau`` and ``aux``).
    Laws are pure (no clock, no I/O); their only memory is the :class:`CoordMemory`
    passed in and returned.
    """

    def init_memory(self, t: float, tau0: float = 0.0) -> CoordMemory:
        """The memory at the start of the mission.

        Parameters
        ----------
        t : float
            Mission time, s.
        tau0 : float
            The vehicle's initial target parameter (unit tau; the FRP copy of the PT
            laws starts there).

        Returns
        -------
        CoordMemory
        """
        ...

    def reference_rate(self, tau: float) -> float:
        """The nominal rate of the coordination value at ``tau``, per s (``u_d0 /
        ubar_0(tau)`` for the PF laws, ``omega_0`` for the PT laws): what a neighbour's
        value is predicted forward with when its own rate is not known.

        Parameters
        ----------
        tau : float
            Baseline parameter (unit tau).

        Returns
        -------
        float
            d tau / dt, per s.
        """
        ...

    def step(self, t: float, dt: float, own: OwnState, neighbours: Mapping[int, Neighbour],
             own_path: Path, memory: CoordMemory) -> tuple[CoordOutput, CoordMemory]:
        """One period of the law: the reference of the vehicle's own law.

        Parameters
        ----------
        t : float
            Mission time, s.
        dt : float
            Control period, s (the memory is advanced over it).
        own : OwnState
            The vehicle's own target parameter, its rate and last output.
        neighbours : Mapping[int, Neighbour]
            The fresh neighbours by vehicle id, their values predicted to ``t``
            (absent: not heard within the silence timeout).
        own_path : Path
            The vehicle's own path (baseline plus its formation offset).
        memory : CoordMemory
            The memory at the start of the period.

        Returns
        -------
        (CoordOutput, CoordMemory)
            ``out.ref`` is the vehicle law's reference (``u_d``, ``u_d_dot`` in m/s,
            m/s^2 for PF; ``tau_d``, ``tau_d_dot`` in unit tau, per s for PT); the
            memory at the end of the period.
        """
        ...

    def value(self, own_tau: float, memory: CoordMemory) -> float:
        """The coordination value to broadcast (the record's ``tau``, unit tau).

        Parameters
        ----------
        own_tau : float
            The vehicle's own target parameter after the period.
        memory : CoordMemory
            The memory after the period.

        Returns
        -------
        float
            ``own_tau``, or the FRP copy ``tau_0`` (:class:`FRPFormationPT`).
        """
        ...

    def aux(self, out: ControlOutput, own_tau_dot: float, injected: float = 0.0) -> float:
        """The auxiliary value to broadcast (the record's ``aux``; law-specific).

        Parameters
        ----------
        out : ControlOutput
            The vehicle law's output of this period.
        own_tau_dot : float
            The vehicle's target rate over the period, per s.
        injected : float
            ``CoordOutput.injected`` of this period (PT laws), units of Phi.

        Returns
        -------
        float
            The target's rate (per s; PF laws, :class:`DecentralizedPT`), the formation
            error ``Pe^T W Pe`` (:class:`FRPFormationPT`) or the own ``Phi_Ei``
            (:class:`IndividualFormationPT`).
        """
        ...


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------
def _num(name: str, v, *, lo: float | None = None, lo_open: bool = False,
         hi: float | None = None, allow_inf: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
        raise ValueError(f"{name}: expected a number, got {v!r}")
    v = float(v)
    if math.isinf(v) and not allow_inf:
        raise ValueError(f"{name}: expected a finite number, got {v!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{name}: expected a value {'>' if lo_open else '>='} {lo:g}, got {v!r}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: expected a value <= {hi:g}, got {v!r}")
    return v


def tau_weight(controller) -> float:
    """``k_tau_eff``: the weight of ``(tau - tau_d)`` in a PT law's ``Phi_e`` (``k_tau`` for
    ``UnicyclePT``, ``lambda k_tau`` for ``AUVPathTracking``, 5.50)."""
    g = controller.gains
    if not hasattr(g, "k_tau"):
        raise ValueError(f"{type(controller).__name__}: not a path-tracking law (no k_tau gain)")
    k = float(g.k_tau) * (float(g.lam) if hasattr(g, "lam") else 1.0)
    if not k > 0.0:
        raise ValueError(f"{type(controller).__name__}: k_tau_eff = {k!r}, expected > 0")
    return k


def path_scale(own_path: Path, baseline: Path, tau: float) -> tuple[float, float, float]:
    """``(kappa, dkappa/dtau, ubar_0)``: the path-scale normalization at ``tau``.

    ``kappa = ubar_i(tau) / ubar_0(tau)``, metres of the vehicle's path per metre of the
    baseline (``1 + dy c_c`` of 6.3 for a lateral offset ``dy``).
    """
    ui, ui_p = own_path.ubar_and_rate(tau)
    u0, u0_p = baseline.ubar_and_rate(tau) if baseline is not own_path else (ui, ui_p)
    ub0 = float(u0)
    # (6.3) for a lateral offset
    k = float(ui) / ub0
    kp = (float(ui_p) * ub0 - float(ui) * float(u0_p)) / (ub0 * ub0)
    return k, kp, ub0


def formation_error_weight(out: ControlOutput | None, w: tuple[float, float, float]) -> float:
    """``Pe^T W Pe`` of (6.33) for the errors ``(xe, ye, psie)`` of ``out`` (0 if None)."""
    if out is None:
        return 0.0
    return w[0] * out.xe * out.xe + w[1] * out.ye * out.ye + w[2] * out.psie * out.psie


def _phi_of(out: ControlOutput) -> float:
    ex = out.extras
    if "phi_e" in ex:
        return float(ex["phi_e"])
    if "Phi_e" in ex:
        return float(ex["Phi_e"])
    raise ValueError("control output carries no Phi_e (not a path-tracking law)")


# --------------------------------------------------------------------------------------
# Leader-follower path following (6.8), (6.9), (6.10)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LeaderFollowerPFGains:
    """Gains of leader-follower speed adaptation (6.8), (6.9).

    Attributes
    ----------
    speed_m_s : float
        The leader's desired speed u_dL on the baseline, m/s (> 0; sec. 6.3.1.2: 1).
    k_u : float
        The follower's speed authority ("slack variable" of 6.9), m/s (> 0): the follower
        runs within ``kappa (u_dL +- k_u)``. The thesis gives no value.
    k_s : float
        Scale of ``Delta_s`` inside the atan, 1/m (> 0; the thesis's 6.8 is 1).
    u_min_m_s, u_max_m_s : float
        Clamp of every desired speed, m/s (thesis sec. 6.3.1.1: 0.1 and 5).
    speed_reference : SpeedReference
        Whether the adapted speed is the speed along the path (default) or the surge.
    """

    speed_m_s: float = 1.0
    k_u: float = 0.5
    k_s: float = 1.0
    u_min_m_s: float = 0.1
    u_max_m_s: float = 5.0
    speed_reference: SpeedReference = SpeedReference.TOTAL

    def __post_init__(self) -> None:
        if not isinstance(self.speed_reference, SpeedReference):
            raise ValueError(f"speed_reference: expected a SpeedReference, got "
                             f"{self.speed_reference!r}")
        _num("speed_m_s", self.speed_m_s, lo=0.0, lo_open=True)
        _num("k_u", self.k_u, lo=0.0, lo_open=True)
        _num("k_s", self.k_s, lo=0.0, lo_open=True)
        lo = _num("u_min_m_s", self.u_min_m_s, lo=0.0)
        hi = _num("u_max_m_s", self.u_max_m_s, allow_inf=True)
        if not hi > lo:
            raise ValueError(f"u_max_m_s: expected a value > u_min_m_s = {lo!r}, got {hi!r}")


@dataclass(frozen=True)
class LeaderFollowerPF(CoordinationLaw):
    """Leader-follower coordinated path following (6.8), (6.9), (6.10); see the module doc.

    Parameters
    ----------
    leader : int
        The leader's vehicle id.
    vehicle : int
        The id of the vehicle this law runs on.
    baseline : Path
        The formation's baseline (for ``ubar_0`` and ``kappa``).
    gains : LeaderFollowerPFGains
    """

    leader: int
    vehicle: int
    baseline: Path
    gains: LeaderFollowerPFGains = field(default_factory=LeaderFollowerPFGains)

    def init_memory(self, t: float, tau0: float = 0.0) -> CoordMemory:
        return CoordMemory(tau0=float(tau0))

    def reference_rate(self, tau: float) -> float:
        """The common rate of the coordination value, per s: ``u_dL / ubar_0(tau)``."""
        return self.gains.speed_m_s / self.baseline.ubar(float(tau))

    def step(self, t: float, dt: float, own: OwnState, neighbours: Mapping[int, Neighbour],
             own_path: Path, memory: CoordMemory) -> tuple[CoordOutput, CoordMemory]:
        """The desired speed (``ref.u_d``, ``ref.u_d_dot``) for this period."""
        g = self.gains
        kap, kap_p, ub0 = path_scale(own_path, self.baseline, own.tau)
        kap_dot = kap_p * own.tau_dot
        u_l = g.speed_m_s
        if self.vehicle == self.leader or self.leader not in neighbours:
            u = kap * u_l
            ud = kap_dot * u_l
            out = CoordOutput(_speed_ref(t, u, ud, own, g.speed_reference, g.u_min_m_s,
                                         g.u_max_m_s), term=0.0,
                              nominal=self.vehicle != self.leader)
            return out, memory
        nb = neighbours[self.leader]
        dtau = nb.tau - own.tau
        ds = ub0 * dtau                                   # Delta_s (6.10), first order
        p0p = float(self.baseline.point(own.tau).ubar_p)
        ds_dot = p0p * own.tau_dot * dtau + ub0 * (nb.aux - own.tau_dot)
        x = g.k_s * ds
        # (6.8)
        a = u_l + _TWO_OVER_PI * g.k_u * math.atan(x)
        a_dot = _TWO_OVER_PI * g.k_u * g.k_s * ds_dot / (1.0 + x * x)   # (6.9)
        u = kap * a
        ud = kap_dot * a + kap * a_dot
        return CoordOutput(_speed_ref(t, u, ud, own, g.speed_reference, g.u_min_m_s,
                                      g.u_max_m_s), term=ds,
                           extras={"kappa": kap, "delta_s": ds}), memory

    def value(self, own_tau: float, memory: CoordMemory) -> float:
        """Broadcast the own target's parameter."""
        return own_tau

    def aux(self, out: ControlOutput, own_tau_dot: float, injected: float = 0.0) -> float:
        """Broadcast the target's rate (the leader's ``u_L`` in 6.9)."""
        return own_tau_dot


def _speed_ref(t: float, v: float, vd: float, own: OwnState, kind: SpeedReference,
               lo: float = -math.inf, hi: float = math.inf) -> Reference:
    """The surge reference for a desired speed ``v`` (rate ``vd``): ``u_d = v cos(beta)``
    for a speed along the path (TOTAL), ``v`` itself for SURGE; clamped to [lo, hi]."""
    if kind is SpeedReference.TOTAL and own.beta:
        cb = math.cos(own.beta)
        u, ud = v * cb, vd * cb
    else:
        u, ud = v, vd
    if u < lo:
        return Reference(t=t, u_d=lo)
    if u > hi:
        return Reference(t=t, u_d=hi)
    return Reference(t=t, u_d=u, u_d_dot=ud)


# --------------------------------------------------------------------------------------
# Decentralized path following (6.11), (6.14), (6.15)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DecentralizedPFGains:
    """Gains of decentralized speed adaptation (6.15).

    Attributes
    ----------
    speed_m_s : float
        u_d0 on the baseline, m/s (> 0).
    u_min_m_s, u_max_m_s : float
        The speed band on the baseline, m/s; ``(u_min + u_max)/2 = u_d0`` (6.14) is
        required. The adaptation stays within ``kappa (u_d0 +- (u_max - u_min)/4)``.
    k_c : float
        Scale of the Laplacian term inside the atan, per unit tau (> 0; 6.15: 1).
    speed_reference : SpeedReference
        Whether the adapted speed is the speed along the path (default) or the surge.
    """

    speed_m_s: float = 1.0
    u_min_m_s: float = 0.1
    u_max_m_s: float = 1.9
    k_c: float = 1.0
    speed_reference: SpeedReference = SpeedReference.TOTAL

    def __post_init__(self) -> None:
        if not isinstance(self.speed_reference, SpeedReference):
            raise ValueError(f"speed_reference: expected a SpeedReference, got "
                             f"{self.speed_reference!r}")
        u0 = _num("speed_m_s", self.speed_m_s, lo=0.0, lo_open=True)
        lo = _num("u_min_m_s", self.u_min_m_s, lo=0.0)
        hi = _num("u_max_m_s", self.u_max_m_s)
        _num("k_c", self.k_c, lo=0.0, lo_open=True)
        if not hi > lo:
            raise ValueError(f"u_max_m_s: expected a value > u_min_m_s = {lo!r}, got {hi!r}")
        if abs(0.5 * (lo + hi) - u0) > 1e-9 * max(1.0, u0):
            raise ValueError(
                f"u_max_m_s: the band's centre (u_min + u_max)/2 = {0.5 * (lo + hi):g} m/s must "
                f"equal the nominal speed {u0:g} m/s (6.14), e.g. u_min = "
                f"{u0 - 0.5 * (hi - lo):g}, u_max = {u0 + 0.5 * (hi - lo):g}")


@dataclass(frozen=True)
class DecentralizedPF(CoordinationLaw):
    """Decentralized coordinated path following (6.11), (6.14), (6.15); see the module doc.

    Parameters
    ----------
    baseline : Path
    gains : DecentralizedPFGains
    """

    baseline: Path
    gains: DecentralizedPFGains = field(default_factory=DecentralizedPFGains)

    def init_memory(self, t: float, tau0: float = 0.0) -> CoordMemory:
        return CoordMemory(tau0=float(tau0))

    def reference_rate(self, tau: float) -> float:
        """``u_d0 / ubar_0(tau)``, per s."""
        return self.gains.speed_m_s / self.baseline.ubar(float(tau))

    def step(self, t: float, dt: float, own: OwnState, neighbours: Mapping[int, Neighbour],
             own_path: Path, memory: CoordMemory) -> tuple[CoordOutput, CoordMemory]:
        g = self.gains
        kap, kap_p, _ = path_scale(own_path, self.baseline, own.tau)
        kap_dot = kap_p * own.tau_dot
        s = 0.0
        s_dot = 0.0
        for nb in neighbours.values():
            s += own.tau - nb.tau
            s_dot += own.tau_dot - nb.aux
        x = g.k_c * s
        half = (g.u_max_m_s - g.u_min_m_s) / (2.0 * math.pi)
        # (6.15), normalized by the path scale
        a = g.speed_m_s - half * math.atan(x)
        a_dot = -half * g.k_c * s_dot / (1.0 + x * x)
        ref = _speed_ref(t, kap * a, kap_dot * a + kap * a_dot, own, g.speed_reference)
        return CoordOutput(ref, term=x, nominal=not neighbours,
                           extras={"kappa": kap}), memory

    def value(self, own_tau: float, memory: CoordMemory) -> float:
        """Broadcast the own target's parameter."""
        return own_tau

    def aux(self, out: ControlOutput, own_tau_dot: float, injected: float = 0.0) -> float:
        """Broadcast the target's rate (for ``u_d_dot`` and sender-rate prediction)."""
        return own_tau_dot


# --------------------------------------------------------------------------------------
# Path tracking: FRP with global formation feedback (6.33)
# --------------------------------------------------------------------------------------
def _weights(w) -> tuple[float, float, float]:
    if len(w) != 3:
        raise ValueError(f"W: expected 3 weights (xe, ye, psie), got {w!r}")
    return tuple(_num(f"W[{i}]", v, lo=0.0) for i, v in enumerate(w))  # type: ignore


@dataclass(frozen=True)
class FRPGains:
    """Gains of the FRP's timing law (6.33).

    Attributes
    ----------
    omega0 : float
        Desired rate of the FRP's parameter omega_0, per s (> 0; sec. 6.3.2: 1.0, 0.1).
    k_f : float
        Formation feedback gain (>= 0; the thesis suggests 0 < k_f < 1 and runs 1).
    W : (float, float, float)
        Diagonal of the weighting matrix on ``(xe, ye, psie)`` (>= 0; sec. 6.3.2: 1, 1, 1).
    k_sync : float
        Synchronization of the on-board FRP copies, 1/s (>= 0; beyond the thesis): each
        copy moves toward the mean of the copies it hears,
        ``+ k_sync mean_j (tau0_j - tau0_i)``. 0 keeps the thesis's (6.33) alone, whose
        copies drift apart under loss and delay (module doc).
    rate_floor : float
        The least fraction of ``omega_0`` the FRP keeps, in [0, 1) (beyond the thesis):
        ``tau0_dot = omega_0 max(1 - k_f tanh(E), rate_floor)``. Proposition 6.2.3's proof
        needs ``tau0_dot`` to stay away from 0 (the path's persistent excitation); with
        ``k_f >= 1`` and a large formation error (6.33) stops the FRP and the formation
        deadlocks (module doc, "FRP deadlock"). Default 0.5; 0 is (6.33) as printed, which
        the mission validator refuses with ``k_f >= 1``. It acts only where
        ``1 - k_f tanh(E) < rate_floor``, so for ``k_f <= 1 - rate_floor`` the law is (6.33).
    """

    omega0: float = 1.0
    k_f: float = 0.5
    W: tuple[float, float, float] = (1.0, 1.0, 1.0)
    k_sync: float = 0.5
    rate_floor: float = 0.5

    def __post_init__(self) -> None:
        _num("omega0", self.omega0, lo=0.0, lo_open=True)
        _num("k_f", self.k_f, lo=0.0)
        _num("k_sync", self.k_sync, lo=0.0)
        rf = _num("rate_floor", self.rate_floor, lo=0.0)
        if not rf < 1.0:
            raise ValueError(f"rate_floor: expected a fraction of omega0 in [0, 1), got {rf!r}")
        object.__setattr__(self, "W", _weights(self.W))

    def deadlock_reason(self) -> str | None:
        """Why (6.33) with these gains can stop the formation for good, or None.

        With ``rate_floor = 0`` and ``k_f >= 1``, ``tau0_dot = omega_0 (1 - k_f tanh(E))``
        falls to 0 (below ``2 omega_0 exp(-2E)`` for ``k_f = 1``) while the formation error
        ``E`` is large, and Proposition 6.2.3 then has equilibria with the errors not zero."""
        if self.rate_floor > 0.0 or self.k_f < 1.0:
            return None
        return (f"with rate_floor = 0 the FRP's rate omega0 (1 - k_f tanh(sum_i Pe_i^T W "
                f"Pe_i)) (6.33) falls to {'0' if self.k_f > 1 else 'about 2 omega0 exp(-2 E)'} "
                "while the formation error E is large, so every path-tracking target stops "
                "(tau_i_dot = tau0_dot - k_v tanh(Phi_Ei), 6.34) and a unicycle beside or ahead "
                "of its target cannot close its error: the formation deadlocks (Proposition "
                "6.2.3's proof needs tau0_dot to stay away from 0)")


@dataclass(frozen=True)
class FRPFormationPT(CoordinationLaw):
    """Coordinated path tracking around a formation reference point with global formation
    feedback (6.33); see the module doc. Drives a static-update PT law.
    """

    gains: FRPGains = field(default_factory=FRPGains)

    def init_memory(self, t: float, tau0: float = 0.0) -> CoordMemory:
        return CoordMemory(tau0=float(tau0))

    def reference_rate(self, tau: float) -> float:
        return self.gains.omega0

    def step(self, t: float, dt: float, own: OwnState, neighbours: Mapping[int, Neighbour],
             own_path: Path, memory: CoordMemory) -> tuple[CoordOutput, CoordMemory]:
        g = self.gains
        e = formation_error_weight(own.last, g.W)
        sync = 0.0
        for nb in neighbours.values():
            e += nb.aux
            sync += nb.tau - memory.tau0          # neighbours' values are their FRP copies
        # (6.33), kept at or above rate_floor omega_0 (FRPGains.rate_floor)
        tau0_dot = g.omega0 * max(1.0 - g.k_f * math.tanh(e), g.rate_floor)
        if neighbours and g.k_sync:
            tau0_dot += g.k_sync * sync / len(neighbours)
        ref = Reference(t=t, tau_d=memory.tau0, tau_d_dot=tau0_dot)
        out = CoordOutput(ref, term=e, nominal=not neighbours, extras={"tau0": memory.tau0})
        return out, CoordMemory(tau0=memory.tau0 + tau0_dot * dt)

    def value(self, own_tau: float, memory: CoordMemory) -> float:
        """Broadcast the on-board FRP copy ``tau_0`` (what the other copies synchronize to;
        eq. 6.34 needs no other vehicle's target parameter)."""
        return memory.tau0

    def aux(self, out: ControlOutput, own_tau_dot: float, injected: float = 0.0) -> float:
        """Broadcast the own formation error ``Pe^T W Pe`` (6.33)."""
        return formation_error_weight(out, self.gains.W)


# --------------------------------------------------------------------------------------
# Path tracking: individual formation feedback (6.39), saturated
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IndividualPTGains:
    """Gains of individual formation feedback.

    Attributes
    ----------
    omega0 : float
        The FRP's rate, per s (> 0). The feedback gain is the vehicle law's ``k_v``.
    own_feedback : bool
        True (default): ``tau_i_dot = omega_0 - k_v tanh(Phi_Ei + sum_j Phi_Ej)``, the
        vehicle's own gradient eq. 6.31 plus the global sum (6.39). False: (6.39) alone,
        ``- k_v tanh(sum_j Phi_Ej)``, which gives every vehicle the same correction, so
        the differences ``tau_i - tau_j`` never change (module doc).
    """

    omega0: float = 1.0
    own_feedback: bool = True

    def __post_init__(self) -> None:
        _num("omega0", self.omega0, lo=0.0, lo_open=True)
        if not isinstance(self.own_feedback, bool):
            raise ValueError(f"own_feedback: expected true or false, got {self.own_feedback!r}")


@dataclass(frozen=True)
class IndividualFormationPT(CoordinationLaw):
    """Individual formation feedback ((6.39), saturated; module doc).

    Parameters
    ----------
    k_tau_eff : float
        The vehicle law's ``k_tau_eff`` (:func:`tau_weight`).
    gains : IndividualPTGains
    """

    k_tau_eff: float
    gains: IndividualPTGains = field(default_factory=IndividualPTGains)

    def __post_init__(self) -> None:
        _num("k_tau_eff", self.k_tau_eff, lo=0.0, lo_open=True)

    def init_memory(self, t: float, tau0: float = 0.0) -> CoordMemory:
        return CoordMemory(tau0=float(tau0))

    def reference_rate(self, tau: float) -> float:
        return self.gains.omega0

    def step(self, t: float, dt: float, own: OwnState, neighbours: Mapping[int, Neighbour],
             own_path: Path, memory: CoordMemory) -> tuple[CoordOutput, CoordMemory]:
        w0 = self.gains.omega0
        c = own.aux if self.gains.own_feedback else 0.0   # own Phi_Ei (last period)
        for nb in neighbours.values():
            c += nb.aux
        # the law's own k_tau_eff (tau - tau_d) = k_tau_eff (tau - tau_0) + c
        # (6.39), with the own gradient, through the law's Phi_e
        tau_d = memory.tau0 - c / self.k_tau_eff
        ref = Reference(t=t, tau_d=tau_d, tau_d_dot=w0)
        out = CoordOutput(ref, term=c, nominal=not neighbours, injected=c,
                          extras={"tau0": memory.tau0})
        return out, CoordMemory(tau0=memory.tau0 + w0 * dt)

    def value(self, own_tau: float, memory: CoordMemory) -> float:
        """Broadcast the own target's parameter."""
        return own_tau

    def aux(self, out: ControlOutput, own_tau_dot: float, injected: float = 0.0) -> float:
        """Broadcast the own ``Phi_Ei`` (the law's Phi minus what was injected)."""
        return _phi_of(out) - injected


# --------------------------------------------------------------------------------------
# Path tracking: decentralized (6.47), (6.48)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DecentralizedPTGains:
    """Gains of decentralized coordinated path tracking.

    Attributes
    ----------
    omega0 : float
        The common rate v_tau0 of (6.47), per s (> 0; sec. 6.3.2: 1.0 and 0.1).
    k_c : float
        Weight of the Laplacian term ``sum_j (tau_i - tau_j)`` in ``Phi_i``, in units of
        ``Phi`` per unit tau (> 0; 6.48: 1).
    """

    omega0: float = 1.0
    k_c: float = 1.0

    def __post_init__(self) -> None:
        _num("omega0", self.omega0, lo=0.0, lo_open=True)
        _num("k_c", self.k_c, lo=0.0, lo_open=True)


@dataclass(frozen=True)
class DecentralizedPT(CoordinationLaw):
    """Decentralized coordinated path tracking (6.47), (6.48); second order with a filtered
    PT law (6.48), first order with a static one (module doc).

    Parameters
    ----------
    k_tau_eff : float
        The vehicle law's ``k_tau_eff`` (:func:`tau_weight`).
    gains : DecentralizedPTGains
    """

    k_tau_eff: float
    gains: DecentralizedPTGains = field(default_factory=DecentralizedPTGains)

    def __post_init__(self) -> None:
        _num("k_tau_eff", self.k_tau_eff, lo=0.0, lo_open=True)

    def init_memory(self, t: float, tau0: float = 0.0) -> CoordMemory:
        return CoordMemory(tau0=float(tau0))

    def reference_rate(self, tau: float) -> float:
        return self.gains.omega0

    def step(self, t: float, dt: float, own: OwnState, neighbours: Mapping[int, Neighbour],
             own_path: Path, memory: CoordMemory) -> tuple[CoordOutput, CoordMemory]:
        g = self.gains
        s = 0.0
        for nb in neighbours.values():
            s += own.tau - nb.tau
        c = g.k_c * s
        # (6.47), (6.48): k_c (L T)_i enters the law's Phi_e, v_tau0 = omega0
        ref = Reference(t=t, tau_d=own.tau - c / self.k_tau_eff, tau_d_dot=g.omega0)
        out = CoordOutput(ref, term=c, nominal=not neighbours, injected=c)
        return out, CoordMemory(tau0=memory.tau0 + g.omega0 * dt)

    def value(self, own_tau: float, memory: CoordMemory) -> float:
        """Broadcast the own target's parameter."""
        return own_tau

    def aux(self, out: ControlOutput, own_tau_dot: float, injected: float = 0.0) -> float:
        """Broadcast the target's rate."""
        return own_tau_dot


# --------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------
class PredictMode(Enum):
    """How a receiver carries a neighbour's value forward between records."""

    REFERENCE = "reference"   #: at the law's common reference rate (the issue's choice)
    SENDER = "sender-rate"    #: at the rate the sender put in aux (rate-carrying laws)
    HOLD = "hold"             #: the last value as received


#: The gains class of each law (``[formation.gains]``).
LAW_GAINS = {
    CoordinationKind.LEADER_FOLLOWER_PF: LeaderFollowerPFGains,
    CoordinationKind.DECENTRALIZED_PF: DecentralizedPFGains,
    CoordinationKind.FRP_PT: FRPGains,
    CoordinationKind.INDIVIDUAL_PT: IndividualPTGains,
    CoordinationKind.DECENTRALIZED_PT: DecentralizedPTGains,
}

#: Laws whose aux value is the target's rate (sender-rate prediction possible).
AUX_IS_RATE = (CoordinationKind.LEADER_FOLLOWER_PF, CoordinationKind.DECENTRALIZED_PF,
                CoordinationKind.DECENTRALIZED_PT)
