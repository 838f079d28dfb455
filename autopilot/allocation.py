"""Thruster allocation: a mixing table as data plus a pure prioritized solver.

In the spirit of ArduPilot's ``AP_Motors6DOF``: each thruster is one row of data (where
it sits, which way its thrust line points, how hard it can push each way); its
*direction* (``reversed``: a propeller mounted or wired so that its strong, "forward"
side pushes against the geometric thrust line) is kept apart from the geometry; groups
of commands are rescaled only when they saturate, and the solver reports which degrees
of freedom (DOF) it could not deliver so that the controllers upstream can stop winding
up.

Frames and signs (body frame, NED convention): x forward, y to starboard, yaw positive
turning to starboard. A thruster at ``(x_m, y_m)`` whose thrust line makes the angle
``angle_rad`` with the body x axis (0 = pushing forward, pi/2 = pushing to starboard)
and which delivers a thrust ``T`` (N, positive along that line) produces the
generalized force (the 3-DOF moment of a planar force, ``N = x F_y - y F_x``)::

    tau_u = e(u) T cos(angle)
    tau_v = e(u) T sin(angle)
    tau_r = e(u) T (x sin(angle) - y cos(angle))

so a port stern thruster (``y < 0``) pushing forward turns the bow to starboard. Stacking
one column per thruster gives the effectiveness matrix ``B(u)`` (3 x n, rows surge,
sway, yaw) of ``tau = B(u) T`` at surge speed ``u``; the thesis's underactuated vehicle
(its section 3.1.3: two back thrusters used in common and differential mode to make
``tau_u`` and ``tau_r``) is the first two columns of :func:`default_table`.

Tunnel-thruster fade, the physical reason for the under/fully-actuated transition of the
thesis (section 5.1.4: "such lateral thrusters lose their efficiency at higher speeds,
mainly because of the relative perpendicular water flow"). A lateral tunnel thruster's
side force falls steeply with forward speed, because the cross flow deflects its jet
back onto the hull and the low pressure behind it cancels much of the thrust; towing-tank
measurements (Chislett and Bjorheden, 1966, "Influence of ship speed on the effectiveness
of a lateral-thrust unit", HyA report Hy-8, Lyngby) show the loss is a function of the
ratio of ship speed to jet speed. We do not fit those data; we use the smooth, monotone
surrogate::

    e(u) = 1 / (1 + (u / u_half)^2)

where ``u_half`` (m/s) is the surge speed at which the side force has fallen to half of
its bollard (zero-speed) value. It is even in ``u``, equal to 1 at rest, 1/2 at
``u_half``, 1/5 at ``2 u_half``, 1/10 at ``3 u_half``, and has no spurious recovery (the
partial recovery measured at high speed ratios is left out: it is conservative for the
question the fade answers, namely when sway authority is gone). Stern thrusters have no
fade (``e = 1``; propeller-hull interaction is lumped into the limits). The default
``u_half`` is 0.5 m/s (:data:`DEFAULT_TUNNEL_U_HALF_M_S`): a small AUV tunnel thruster's jet
is of the order of 2 m/s, so the loss is large already at 0.5 m/s; at the thesis's
cruising speed of 1.5 m/s the tunnel keeps 10 % of its authority and the vehicle is, for
the sway DOF, underactuated.

Allocation (:func:`allocate`): minimum-norm (pseudo-inverse) solution when nothing
saturates; an exact solve when ``B`` is square and invertible, which is the default
table's case. The DOFs that the table cannot actuate at the current speed (a zero row of
``B``: sway without a tunnel thruster) get nothing and are reported saturated if any of
their demand was asked for. When the solution exceeds a thruster limit, a priority
policy keeps what matters most: each DOF's share of the solution (its column of the
pseudo-inverse times its demand) is added in priority order, scaled down only if it does
not fit in the room the previous DOFs have left, so the achieved force is exactly
``scale_k * demand_k`` in every DOF (no cross-coupling is introduced) and every DOF with
``scale_k < 1`` is reported; a refill pass then hands a cut DOF any room that a later
DOF's share freed. The default order is yaw, then surge, then sway:

* yaw first, because an underactuated AUV can only correct its cross-track error through
  its heading (the LOS / approach-angle laws of chapters 4 and 5): if yaw is cut the
  vehicle cannot turn back to the path and the path error grows without bound, whereas
* cutting surge only slows the vehicle down along the path, which the path-following
  laws tolerate by design (the virtual target's law ``s_dot = k_1 x_e + v_t cos psi_e``,
  (5.16), waits for the vehicle), so surge comes second;
* sway last, since the underactuated laws do not need it at all and the transition law
  (5.38), (5.40) blends it out as speed grows (its authority is fading anyway).

This is ArduPilot's order too (attitude before throttle and the translational axes). It
is a direction-preserving scaling, not an optimal (QP) allocation: with more thrusters
than DOFs it does not move along the null space to recover authority; with the default
3-thruster table there is no null space and nothing is lost.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from .models import AUVParams, UnicycleParams

__all__ = [
    "DOF",
    "Thruster",
    "ThrusterTable",
    "Allocation",
    "DesignEnvelope",
    "THESIS_ENVELOPES",
    "GENERIC_ENVELOPE",
    "DEFAULT_PRIORITY",
    "DEFAULT_TUNNEL_U_HALF_M_S",
    "EFFECTIVENESS_FLOOR",
    "tunnel_effectiveness",
    "steady_turn_force",
    "default_table",
    "unicycle_table",
    "allocate",
    "room_along",
]


class DOF(Enum):
    """Degrees of freedom of the horizontal plane, in the order of ``tau``."""

    SURGE = 0
    SWAY = 1
    YAW = 2


#: Default saturation priority: yaw, then surge, then sway (see the module docstring).
DEFAULT_PRIORITY: tuple[DOF, DOF, DOF] = (DOF.YAW, DOF.SURGE, DOF.SWAY)

#: Surge speed (m/s) at which a tunnel thruster's side force has halved (default).
DEFAULT_TUNNEL_U_HALF_M_S = 0.5

#: Below this effectiveness a thruster is treated as having no authority at all (its
#: column of B is zero); this keeps the solve well conditioned at extreme speeds
#: (u > 1000 u_half for the default fade) instead of asking for absurd thrust.
EFFECTIVENESS_FLOOR = 1e-6

# Geometry factors smaller than this are set to exactly 0 (cos(pi/2) is 6e-17, which
# would otherwise give a tunnel thruster a phantom surge authority).
_GEOMETRY_ZERO = 1e-12
# A scale this close to 1 counts as "demand met" (rounding in the interval arithmetic).
_SCALE_TOL = 1e-12


def _finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def tunnel_effectiveness(u_m_s: float, u_half_m_s: float) -> float:
    """Side-force fraction ``1 / (1 + (u/u_half)^2)`` of a tunnel thruster at surge speed u.

    Parameters
    ----------
    u_m_s : float
        Surge speed through the water, m/s (either sign).
    u_half_m_s : float
        Speed at which the effectiveness is 1/2, m/s (> 0).
    """
    q = u_m_s / u_half_m_s
    return 1.0 / (1.0 + q * q)


@dataclass(frozen=True, slots=True)
class Thruster:
    """One thruster: a row of the mixing table.

    Parameters
    ----------
    name : str
        Unique label (telemetry, logs).
    x_m, y_m : float
        Position of the thrust's point of application in the body frame, m
        (x forward, y to starboard, from the origin the model's equations refer to).
    angle_rad : float
        Direction of the thrust line in the body frame, rad from the x axis toward
        starboard (0: pushes forward; pi/2: pushes to starboard).
    max_forward_n : float
        Largest thrust the propeller makes in its own forward (strong) sense, N (> 0).
    max_reverse_n : float
        Largest thrust in its reverse sense, N (>= 0; propellers are usually weaker
        astern).
    reversed : bool
        Direction apart from geometry: True when the propeller's forward sense pushes
        *against* the geometric thrust line (mounted backwards or wired reversed). The
        solver works with the physical thrust along the line; the motor command is its
        negation, and the forward and reverse limits swap sides of the line.
    fade_u_half_m_s : float or None
        Tunnel-thruster forward-speed fade ``e(u) = 1/(1 + (u/u_half)^2)`` (m/s, > 0);
        None for a thruster without fade.
    """

    name: str
    x_m: float
    y_m: float
    angle_rad: float
    max_forward_n: float
    max_reverse_n: float
    reversed: bool = False
    fade_u_half_m_s: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: expected a non-empty string, got {self.name!r}")
        where = f"thruster {self.name!r}: "
        for fname in ("x_m", "y_m", "angle_rad"):
            value = getattr(self, fname)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"{where}{fname}: expected a finite number, got {value!r}")
        f = self.max_forward_n
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not math.isfinite(f) \
                or f <= 0.0:
            raise ValueError(f"{where}max_forward_n: expected a finite value > 0 N, got {f!r}")
        r = self.max_reverse_n
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) \
                or r < 0.0:
            raise ValueError(f"{where}max_reverse_n: expected a finite value >= 0 N, got {r!r}")
        if not isinstance(self.reversed, bool):
            raise ValueError(f"{where}reversed: expected a bool, got {self.reversed!r}")
        h = self.fade_u_half_m_s
        if h is not None and (isinstance(h, bool) or not isinstance(h, (int, float))
                              or not math.isfinite(h) or h <= 0.0):
            raise ValueError(
                f"{where}fade_u_half_m_s: expected None or a finite speed > 0 m/s, got {h!r}")

    @property
    def geometry(self) -> tuple[float, float, float]:
        """Generalized force per newton along the thrust line, ``(cos a, sin a, x sin a - y cos a)``."""
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        g = (c, s, self.x_m * s - self.y_m * c)
        return tuple(0.0 if abs(v) < _GEOMETRY_ZERO else v for v in g)

    @property
    def bounds_n(self) -> tuple[float, float]:
        """``(lo, hi)``: physical thrust limits along the thrust line, N."""
        if self.reversed:
            return -float(self.max_forward_n), float(self.max_reverse_n)
        return -float(self.max_reverse_n), float(self.max_forward_n)

    def effectiveness(self, u_m_s: float) -> float:
        """Fraction of the thrust that acts at surge speed ``u_m_s`` (1 without fade)."""
        if self.fade_u_half_m_s is None:
            return 1.0
        e = tunnel_effectiveness(u_m_s, self.fade_u_half_m_s)
        return e if e >= EFFECTIVENESS_FLOOR else 0.0

    def command(self, thrust_n: float) -> float:
        """Motor command (N, positive = the propeller's forward sense) for a physical thrust."""
        return -thrust_n if self.reversed else thrust_n


def _rank_ok(cols: list[tuple[float, float, float]]) -> tuple[bool, list[int]]:
    """Whether the actuated rows of the matrix with these columns are independent."""
    if not cols:
        return True, []
    B = np.array(cols, dtype=float).T  # 3 x m
    rows = [k for k in range(3) if np.any(B[k] != 0.0)]
    if not rows:
        return True, rows
    return int(np.linalg.matrix_rank(B[rows])) == len(rows), rows


@dataclass(frozen=True)
class ThrusterTable:
    """The mixing table: thrusters (one row each) and the saturation priority.

    Parameters
    ----------
    thrusters : tuple of Thruster
        At least one; names unique.
    priority : tuple of DOF
        The order in which DOFs keep their demand under saturation (a permutation of
        all three DOFs); default yaw, surge, sway (module docstring).

    Raises
    ------
    ValueError
        Naming the field: empty or duplicate ``thrusters``, a ``priority`` that is not a
        permutation, or a geometry whose actuated DOFs are not independent (at rest or
        once any faded thrusters have lost their authority), e.g. a single thruster that
        is the only source of both sway and yaw.
    """

    thrusters: tuple[Thruster, ...]
    priority: tuple[DOF, ...] = DEFAULT_PRIORITY
    # Precomputed scalar data for the per-step solver (not part of equality).
    _gu: tuple = field(init=False, repr=False, compare=False)
    _gv: tuple = field(init=False, repr=False, compare=False)
    _gr: tuple = field(init=False, repr=False, compare=False)
    _lo: tuple = field(init=False, repr=False, compare=False)
    _hi: tuple = field(init=False, repr=False, compare=False)
    _fade: tuple = field(init=False, repr=False, compare=False)
    _sign: tuple = field(init=False, repr=False, compare=False)
    _prio: tuple = field(init=False, repr=False, compare=False)
    _pinv0: tuple = field(init=False, repr=False, compare=False)
    _act0: tuple = field(init=False, repr=False, compare=False)
    _square: bool = field(init=False, repr=False, compare=False)
    _limit_tol: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ths = self.thrusters
        if isinstance(ths, list):
            ths = tuple(ths)
            object.__setattr__(self, "thrusters", ths)
        if not isinstance(ths, tuple) or not ths:
            raise ValueError(f"thrusters: expected a non-empty tuple of Thruster, got {ths!r}")
        for i, t in enumerate(ths):
            if not isinstance(t, Thruster):
                raise ValueError(f"thrusters[{i}]: expected a Thruster, got {t!r}")
        names = [t.name for t in ths]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"thrusters: names must be unique, repeated {dup}")
        prio = tuple(self.priority)
        if len(prio) != 3 or set(prio) != set(DOF):
            raise ValueError(
                f"priority: expected a permutation of {[d.name for d in DOF]}, got {prio!r}")
        object.__setattr__(self, "priority", prio)
        geo = [t.geometry for t in ths]
        # Independence of the actuated DOFs, at rest and with every subset of the faded
        # thrusters gone (fade scales columns by positive factors, which keeps the rank,
        # until a column drops below EFFECTIVENESS_FLOOR).
        faded = [i for i, t in enumerate(ths) if t.fade_u_half_m_s is not None]
        subsets = (itertools.chain.from_iterable(
            itertools.combinations(faded, k) for k in range(len(faded) + 1))
            if len(faded) <= 8 else [(), tuple(faded)])
        for gone in subsets:
            cols = [g for i, g in enumerate(geo) if i not in gone]
            ok, rows = _rank_ok(cols)
            if not ok:
                what = "at rest" if not gone else (
                    "once " + ", ".join(repr(ths[i].name) for i in gone) + " faded out")
                raise ValueError(
                    f"thrusters: the actuated DOFs {[DOF(k).name for k in rows]} are not "
                    f"independently controllable {what} (the rows of B are dependent)")
        object.__setattr__(self, "_gu", tuple(g[0] for g in geo))
        object.__setattr__(self, "_gv", tuple(g[1] for g in geo))
        object.__setattr__(self, "_gr", tuple(g[2] for g in geo))
        object.__setattr__(self, "_lo", tuple(t.bounds_n[0] for t in ths))
        object.__setattr__(self, "_hi", tuple(t.bounds_n[1] for t in ths))
        object.__setattr__(self, "_fade", tuple(
            (i, float(t.fade_u_half_m_s)) for i, t in enumerate(ths)
            if t.fade_u_half_m_s is not None))
        object.__setattr__(self, "_sign", tuple(-1.0 if t.reversed else 1.0 for t in ths))
        object.__setattr__(self, "_prio", tuple(d.value for d in prio))
        rows0 = (self._gu, self._gv, self._gr)
        act0 = tuple(k for k in (0, 1, 2) if any(rows0[k]))
        object.__setattr__(self, "_act0", act0)
        object.__setattr__(self, "_square", len(act0) == len(ths))
        object.__setattr__(self, "_pinv0", tuple(
            tuple(row) for row in _pinv_rows(rows0, len(ths))))
        object.__setattr__(self, "_limit_tol", tuple(
            1e-9 * max(1.0, t.max_forward_n, t.max_reverse_n) for t in ths))

    # --- queries --------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of thrusters."""
        return len(self.thrusters)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.thrusters)

    @property
    def bounds_n(self) -> tuple[tuple[float, float], ...]:
        """Physical thrust limits ``(lo, hi)`` along each thrust line, N."""
        return tuple(zip(self._lo, self._hi))

    def index(self, name: str) -> int:
        """Position of the thruster called ``name`` (ValueError if absent)."""
        for i, t in enumerate(self.thrusters):
            if t.name == name:
                return i
        raise ValueError(f"name: no thruster {name!r} in {list(self.names)}")

    def effectiveness_factors(self, u_m_s: float) -> list[float]:
        """Per-thruster effectiveness ``e_i(u)`` (1 for thrusters without fade)."""
        eff = [1.0] * len(self._gu)
        for i, h in self._fade:
            q = u_m_s / h
            e = 1.0 / (1.0 + q * q)
            eff[i] = e if e >= EFFECTIVENESS_FLOOR else 0.0
        return eff

    def matrix(self, u_m_s: float) -> np.ndarray:
        """The effectiveness matrix ``B(u)``, shape (3, n): ``tau = B(u) @ thrust``.

        Rows are surge (N/N), sway (N/N) and yaw (N m/N); column i is thruster i's
        geometry times its effectiveness at surge speed ``u_m_s`` (m/s).
        """
        eff = self.effectiveness_factors(u_m_s)
        return np.array([self._gu, self._gv, self._gr], dtype=float) * np.array(eff)

    def generalized_force(self, thrust_n, u_m_s: float) -> tuple[float, float, float]:
        """``(tau_u, tau_v, tau_r)`` (N, N, N m) of physical thrusts at surge speed ``u_m_s``.

        Scalar code, shared by the solver's check and by the truth plant's thruster bank.
        """
        gu, gv, gr = self._gu, self._gv, self._gr
        tu = tv = tr = 0.0
        if self._fade:
            eff = self.effectiveness_factors(u_m_s)
            for i, t in enumerate(thrust_n):
                et = eff[i] * t
                tu += gu[i] * et
                tv += gv[i] * et
                tr += gr[i] * et
        else:
            for i, t in enumerate(thrust_n):
                tu += gu[i] * t
                tv += gv[i] * t
                tr += gr[i] * t
        return tu, tv, tr

    def commands(self, thrust_n) -> tuple[float, ...]:
        """Motor commands (N, propeller sense) for physical thrusts (sign flip if reversed)."""
        return tuple(s * t for s, t in zip(self._sign, thrust_n))


@dataclass(frozen=True, slots=True)
class Allocation:
    """Result of one :func:`allocate` call.

    Attributes
    ----------
    thrust_n : tuple of float
        Physical thrust along each thruster's line (N, positive along ``angle_rad``), in
        table order; within the table's bounds. This is what the plant's thruster bank
        takes.
    command_n : tuple of float
        The same as motor commands (N, positive = propeller forward; sign flipped for
        reversed thrusters), for hardware outputs and telemetry.
    tau_demand : tuple of 3 float
        ``(tau_u, tau_v, tau_r)`` asked for (N, N, N m).
    tau_achieved : tuple of 3 float
        ``B(u) @ thrust_n``: what the thrusters deliver (N, N, N m).
    saturated : frozenset of DOF
        Every DOF whose demand was not met in full (scaled down, or not actuated at this
        speed while a non-zero demand was asked).
    scale : tuple of 3 float
        Fraction of each DOF's demand delivered, in ``(surge, sway, yaw)`` order (1 when
        met; 0 when unactuated). ``tau_achieved[k] == scale[k] * tau_demand[k]``.
    at_limit : tuple of bool
        Which thrusters sit on a limit.
    effectiveness : tuple of float
        Each thruster's effectiveness factor at this speed (the tunnel fade).
    """

    thrust_n: tuple[float, ...]
    command_n: tuple[float, ...]
    tau_demand: tuple[float, float, float]
    tau_achieved: tuple[float, float, float]
    saturated: frozenset
    scale: tuple[float, float, float]
    at_limit: tuple[bool, ...]
    effectiveness: tuple[float, ...]

    @property
    def ok(self) -> bool:
        """True when every demand was met (nothing saturated)."""
        return not self.saturated


def _inverse_sym(G: list[list[float]]) -> list[list[float]] | None:
    """Inverse of a symmetric positive 1x1, 2x2 or 3x3 matrix (adjugate); None if singular.

    "Singular" is judged scale-free, by the Hadamard ratio det / prod(diag) < 1e-13.
    """
    k = len(G)
    if k == 1:
        g = G[0][0]
        return [[1.0 / g]] if g > 0.0 else None
    if k == 2:
        a, b, d = G[0][0], G[0][1], G[1][1]
        det = a * d - b * b
        if not det > 1e-13 * a * d:
            return None
        return [[d / det, -b / det], [-b / det, a / det]]
    a, b, c = G[0]
    _, d, e = G[1]
    f = G[2][2]
    A = d * f - e * e
    Bc = c * e - b * f
    C = b * e - c * d
    det = a * A + b * Bc + c * C
    if not det > 1e-13 * a * d * f:
        return None
    inv = 1.0 / det
    D = a * f - c * c
    E = b * c - a * e
    F = a * d - b * b
    return [[A * inv, Bc * inv, C * inv], [Bc * inv, D * inv, E * inv],
            [C * inv, E * inv, F * inv]]


def _pinv_rows(rows, n: int) -> list[list[float]]:
    """Pseudo-inverse ``P`` (n x 3, nested lists) of the 3 x n matrix with these rows.

    Zero rows (unactuated DOFs) give zero columns of P; the others use
    ``P = B^T (B B^T)^-1``. The table's validation guarantees the actuated rows are
    independent; numpy's SVD pseudo-inverse is the fallback if rounding says otherwise.
    """
    act = [k for k in (0, 1, 2) if any(rows[k])]
    P = [[0.0, 0.0, 0.0] for _ in range(n)]
    if not act:
        return P
    G = [[sum(a * b for a, b in zip(rows[p], rows[q])) for q in act] for p in act]
    M = _inverse_sym(G)
    if M is None:  # pragma: no cover - excluded by the table's validation
        Pn = np.linalg.pinv(np.array([rows[k] for k in act], dtype=float))
        for i in range(n):
            for j, k in enumerate(act):
                P[i][k] = float(Pn[i, j])
        return P
    for i in range(n):
        for j, k in enumerate(act):
            P[i][k] = sum(rows[kk][i] * M[b][j] for b, kk in enumerate(act))
    return P


def _room(T: list[float], c: list[float], lo, hi, n: int) -> float:
    """Largest s in [0, 1] with lo <= T + s c <= hi (T itself within the bounds)."""
    s = 1.0
    for i in range(n):
        ci = c[i]
        if ci > 0.0:
            room = (hi[i] - T[i]) / ci
        elif ci < 0.0:
            room = (lo[i] - T[i]) / ci
        else:
            continue
        if room < s:
            s = room
    return s if s > 0.0 else 0.0


def room_along(table: "ThrusterTable", thrust_n, step_n) -> float:
    """Largest s in [0, 1] with ``thrust_n + s step_n`` within the table's limits
    (``thrust_n`` itself within them): the solver's own step rule, for callers that move
    a thrust vector along a line (:mod:`autopilot.thrust_lag`)."""
    return _room(list(thrust_n), list(step_n), table._lo, table._hi, table.n)


_DOFS = (DOF.SURGE, DOF.SWAY, DOF.YAW)
_NO_SAT: frozenset = frozenset()


def allocate(table: ThrusterTable, tau_u: float, tau_v: float, tau_r: float,
             u_m_s: float) -> Allocation:
    """Thrusts that deliver the demanded generalized force, by priority under saturation.

    Parameters
    ----------
    table : ThrusterTable
        The mixing table (geometry, limits, fade, priority).
    tau_u, tau_v, tau_r : float
        Demanded surge force (N), sway force (N) and yaw moment (N m), e.g. a control
        law's output (5.14, 5.15, 5.35, 5.36, 5.38, 5.40). For an underactuated table, ``tau_v`` is
        expected to be 0 (a non-zero one is reported as saturated, not silently dropped).
    u_m_s : float
        Surge speed through the water (m/s) at which the fade is evaluated.

    Returns
    -------
    Allocation
        Thrusts, motor commands, achieved force, saturated DOFs, per-DOF scale.

    Notes
    -----
    1. ``B = B(u) = G E(u)`` (geometry times the diagonal of effectiveness factors);
       the DOFs with a zero row (no authority at this speed) are set aside.
    2. ``P = B^+ = B^T (B B^T)^-1`` on the remaining rows, which is exactly ``B^-1`` when
       B is square (the default table's case, where it is computed as
       ``E^-1 G^-1`` with ``G^-1`` precomputed). ``c_k = P e_k tau_k`` is DOF k's share
       and ``T = sum_k c_k`` the unconstrained minimum-norm solution; if it is within
       every bound, that is the answer.
    3. Otherwise, in ``table.priority`` order, ``T <- T + s_k c_k`` with the largest
       ``s_k`` in [0, 1] that keeps every thruster within its bounds (one division per
       thruster). Since ``B c_k = tau_k e_k``, the achieved force is exactly
       ``s_k tau_k`` in DOF k: a higher-priority DOF is never disturbed by a lower one.
    4. Refill: a lower DOF's share can move a thruster back off the limit that cut a
       higher one (the tunnel's yaw moment is cancelled by the stern pair, for example);
       the cut DOFs then get that room, again in priority order (at most two passes).
       This is a greedy policy, not the lexicographic optimum of a linear program.

    Cost: scalar Python; bench/bench_plant.py measures it.

    Raises
    ------
    ValueError
        If a demand or the speed is not finite (named).
    """
    if not (math.isfinite(tau_u) and math.isfinite(tau_v) and math.isfinite(tau_r)
            and math.isfinite(u_m_s)):
        for name, value in (("tau_u", tau_u), ("tau_v", tau_v), ("tau_r", tau_r),
                            ("u_m_s", u_m_s)):
            _finite(name, value)
    demand = (float(tau_u), float(tau_v), float(tau_r))
    u_m_s = float(u_m_s)  # numpy scalars would slow every operation below
    gu, gv, gr = table._gu, table._gv, table._gr
    n = len(gu)
    fade = table._fade
    if fade:
        eff = [1.0] * n
        floored = False
        for i, h in fade:
            q = u_m_s / h
            e = 1.0 / (1.0 + q * q)
            if e < EFFECTIVENESS_FLOOR:
                e = 0.0
                floored = True
            eff[i] = e
        ru = [g * e for g, e in zip(gu, eff)]
        rv = [g * e for g, e in zip(gv, eff)]
        rr = [g * e for g, e in zip(gr, eff)]
        if table._square and not floored:
            P = [[p / e for p in row] for row, e in zip(table._pinv0, eff)]
            act = table._act0
        else:
            P = _pinv_rows((ru, rv, rr), n)
            act = tuple(k for k, row in enumerate((ru, rv, rr)) if any(row))
    else:
        eff = [1.0] * n
        ru, rv, rr = gu, gv, gr
        P = table._pinv0
        act = table._act0
    du, dv, dr = demand
    T = [p[0] * du + p[1] * dv + p[2] * dr for p in P]
    lo, hi = table._lo, table._hi
    inside = True
    for i in range(n):
        if T[i] > hi[i] or T[i] < lo[i]:
            inside = False
            break
    scale = [1.0, 1.0, 1.0]
    for k in (0, 1, 2):
        if k not in act:
            scale[k] = 0.0 if demand[k] != 0.0 else 1.0
    if not inside:
        T = [0.0] * n
        shares = []
        for k in table._prio:
            dk = demand[k]
            if dk == 0.0 or k not in act:
                continue
            c = [p[k] * dk for p in P]
            shares.append((k, c))
            s = _room(T, c, lo, hi, n)
            if s > 0.0:
                for i in range(n):
                    T[i] += s * c[i]
            scale[k] = s
        # Refill: a later DOF's share may have moved a thruster off the limit that cut an
        # earlier DOF; give the earlier ones that room, in priority order (two passes).
        for _ in range(2):
            grown = False
            for k, c in shares:
                left = 1.0 - scale[k]
                if left <= _SCALE_TOL:
                    continue
                rest = [ci * left for ci in c]
                s = _room(T, rest, lo, hi, n)
                if s > _SCALE_TOL:
                    for i in range(n):
                        T[i] += s * rest[i]
                    scale[k] += s * left
                    grown = True
            if not grown:
                break
        # Clamp the rounding residue of the interval arithmetic onto the bounds.
        for i in range(n):
            if T[i] > hi[i]:
                T[i] = hi[i]
            elif T[i] < lo[i]:
                T[i] = lo[i]
    achieved = (sum(a * t for a, t in zip(ru, T)), sum(a * t for a, t in zip(rv, T)),
                sum(a * t for a, t in zip(rr, T)))
    if scale[0] == 1.0 and scale[1] == 1.0 and scale[2] == 1.0:
        sat = _NO_SAT
    else:
        sat = frozenset(_DOFS[k] for k in (0, 1, 2)
                        if demand[k] != 0.0 and scale[k] < 1.0 - _SCALE_TOL)
    tol = table._limit_tol
    at_limit = tuple(T[i] >= hi[i] - tol[i] or T[i] <= lo[i] + tol[i] for i in range(n))
    sign = table._sign
    return Allocation(
        thrust_n=tuple(T),
        command_n=tuple(s * t for s, t in zip(sign, T)),
        tau_demand=demand,
        tau_achieved=achieved,
        saturated=sat,
        scale=(scale[0], scale[1], scale[2]),
        at_limit=at_limit,
        effectiveness=tuple(eff),
    )


# --- default tables ------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class DesignEnvelope:
    """The steady manoeuvres a default table must hold without saturating.

    Parameters
    ----------
    speed_m_s : float
        Largest steady surge speed |u| (m/s, > 0).
    yaw_rate_rad_s : float
        Largest steady yaw rate |r| (rad/s, >= 0), combined with any speed up to
        ``speed_m_s`` (a rectangle of steady turns).
    sway_speed_m_s : float
        Steady sway speed the tunnel thruster must hold at rest (fully actuated
        low-speed manoeuvring), m/s (>= 0).
    margin : float
        Thrust headroom over the largest steady requirement, for transients (>= 1).
    """

    speed_m_s: float
    yaw_rate_rad_s: float
    sway_speed_m_s: float = 0.3
    margin: float = 1.5

    def __post_init__(self) -> None:
        if not (_finite("speed_m_s", self.speed_m_s) > 0.0):
            raise ValueError(f"speed_m_s: expected > 0 m/s, got {self.speed_m_s!r}")
        if not (_finite("yaw_rate_rad_s", self.yaw_rate_rad_s) >= 0.0):
            raise ValueError(f"yaw_rate_rad_s: expected >= 0 rad/s, got {self.yaw_rate_rad_s!r}")
        if not (_finite("sway_speed_m_s", self.sway_speed_m_s) >= 0.0):
            raise ValueError(f"sway_speed_m_s: expected >= 0 m/s, got {self.sway_speed_m_s!r}")
        if not (_finite("margin", self.margin) >= 1.0):
            raise ValueError(f"margin: expected >= 1, got {self.margin!r}")


#: Envelopes of the thesis's cases, by model name (upper case).
#: SIRENE (ch. 5): case 1 runs at u_d = 1.5 m/s through the S-path (Table 5.2), whose
#: curvature peaks at 0.35 1/m, i.e. r = 0.53 rad/s at 1.5 m/s; case 2 (sinusoid, PT)
#: needs about 1.25 m/s and 0.1 rad/s, plus catching up: 2 m/s and 0.55 rad/s cover both.
#: INFANTE (ch. 6): four circles R = 5..20 m at 1..4 m/s (r = 0.2 rad/s for all) and the
#: pipeline (Table 6.2, curvature <= 0.12 1/m at 1 m/s): 4 m/s and 0.2 rad/s.
THESIS_ENVELOPES: dict[str, DesignEnvelope] = {
    "SIRENE": DesignEnvelope(speed_m_s=2.0, yaw_rate_rad_s=0.55),
    "INFANTE": DesignEnvelope(speed_m_s=4.0, yaw_rate_rad_s=0.2),
}
#: Envelope for any other AUV model.
GENERIC_ENVELOPE = DesignEnvelope(speed_m_s=2.0, yaw_rate_rad_s=0.3)


def _steady_sway(model: AUVParams, u: float, r: float) -> float:
    """Sway speed of a steady underactuated turn: ``m_u u r + d_v(v) v = 0`` (5.10, vdot = 0)."""
    c = model.m_u * u * r
    if c == 0.0:
        return 0.0
    a, b = -model.Y_v, -model.Y_vv  # d_v(v) v = a v + b |v| v
    if b > 0.0:
        mag = (-a + math.sqrt(a * a + 4.0 * b * abs(c))) / (2.0 * b)
    elif a > 0.0:
        mag = abs(c) / a
    else:
        raise ValueError(
            f"model {model.name!r}: Y_v and Y_vv are both 0, a steady turn has no sway "
            f"equilibrium")
    return -math.copysign(mag, c)


def steady_turn_force(model: AUVParams, u_m_s: float, r_rad_s: float
                      ) -> tuple[float, float, float, float]:
    """Generalized force that holds a steady turn of the underactuated model.

    Solves (5.10) with ``udot = vdot = rdot = 0`` and ``tau_v = 0``: the sway speed from
    ``m_u u r + d_v(v) v = 0``, then ``tau_u = d_u(u) u - m_v v r`` and
    ``tau_r = d_r(r) r - m_uv u v``.

    Returns
    -------
    (tau_u, tau_v, tau_r, v) : N, N (= 0), N m, m/s
    """
    v = _steady_sway(model, u_m_s, r_rad_s)
    tau_u = float(model.d_u(u_m_s)) * u_m_s - model.m_v * v * r_rad_s
    tau_r = float(model.d_r(r_rad_s)) * r_rad_s - model.m_uv * u_m_s * v
    return tau_u, 0.0, tau_r, v


def default_table(model: AUVParams | UnicycleParams, envelope: DesignEnvelope | None = None,
                  *, with_tunnel: bool = True, stern_y_m: float | None = None,
                  stern_x_m: float | None = None, tunnel_x_m: float | None = None,
                  tunnel_u_half_m_s: float = DEFAULT_TUNNEL_U_HALF_M_S,
                  reverse_ratio: float = 0.5,
                  priority: tuple[DOF, ...] = DEFAULT_PRIORITY) -> ThrusterTable:
    """Two stern thrusters and (optionally) a forward tunnel thruster, sized from the model.

    Geometry (L = ``model.length_m``): stern thrusters ``"stern_port"`` and
    ``"stern_stbd"`` at ``x = -0.45 L``, ``y = -/+ L/8`` (0.5 m for SIRENE), pushing
    forward; tunnel thruster ``"tunnel"`` at ``x = +0.35 L``, ``y = 0``, pushing to
    starboard, with the forward-speed fade ``e(u) = 1/(1 + (u/u_half)^2)``. Column order:
    port, starboard, tunnel.

    Sizing (so that the thesis's cases do not saturate in steady state):

    1. For every steady underactuated turn in the envelope (a 21 x 21 grid of
       ``|u| <= speed_m_s``, ``|r| <= yaw_rate_rad_s``), the force that holds it
       (:func:`steady_turn_force`, from the model's own (5.10)) and the stern thrusts
       that make it (``T = tau_u/2 +- tau_r/(2 y)``).
    2. For the low-speed fully actuated case, holding the sway speed ``sway_speed_m_s``
       at rest takes ``tau_v = d_v(v) v`` from the tunnel, whose yaw moment
       ``x_t tau_v`` the stern pair cancels differentially.
    3. Each limit is ``margin`` times the largest thrust found (forward and reverse
       separately); a stern thruster's reverse limit is at least ``reverse_ratio`` times
       its forward one (propellers are weaker astern, but must brake). The tunnel is
       symmetric.

    Parameters
    ----------
    model : AUVParams or UnicycleParams
        A unicycle gets :func:`unicycle_table` (with its default limits).
    envelope : DesignEnvelope, optional
        Default: ``THESIS_ENVELOPES[model.name.upper()]`` or ``GENERIC_ENVELOPE``.
    with_tunnel : bool
        False gives the thesis's underactuated vehicle (stern pair only).
    stern_y_m, stern_x_m, tunnel_x_m : float, optional
        Override the geometry (m).
    tunnel_u_half_m_s : float
        Fade half-speed of the tunnel thruster (m/s).
    reverse_ratio : float
        Floor of the stern reverse limit relative to the forward one, in [0, 1].
    priority : tuple of DOF
        Saturation priority.
    """
    if isinstance(model, UnicycleParams):
        return unicycle_table(model, priority=priority)
    if not isinstance(model, AUVParams):
        raise ValueError(f"model: expected AUVParams or UnicycleParams, got {model!r}")
    env = envelope if envelope is not None else THESIS_ENVELOPES.get(
        model.name.upper(), GENERIC_ENVELOPE)
    L = model.length_m
    ys = L / 8.0 if stern_y_m is None else _finite("stern_y_m", stern_y_m)
    xs = -0.45 * L if stern_x_m is None else _finite("stern_x_m", stern_x_m)
    xt = 0.35 * L if tunnel_x_m is None else _finite("tunnel_x_m", tunnel_x_m)
    if ys <= 0.0:
        raise ValueError(f"stern_y_m: expected > 0 m (half the stern thrusters' spacing), got {ys!r}")
    if not (0.0 <= _finite("reverse_ratio", reverse_ratio) <= 1.0):
        raise ValueError(f"reverse_ratio: expected a value in [0, 1], got {reverse_ratio!r}")
    fwd = rev = 0.0
    grid = 21
    for a in range(grid):
        u = -env.speed_m_s + 2.0 * env.speed_m_s * a / (grid - 1)
        for b in range(grid):
            r = -env.yaw_rate_rad_s + 2.0 * env.yaw_rate_rad_s * b / (grid - 1)
            tu, _, tr, _ = steady_turn_force(model, u, r)
            for t in (0.5 * tu + 0.5 * tr / ys, 0.5 * tu - 0.5 * tr / ys):
                fwd = max(fwd, t)
                rev = max(rev, -t)
    tunnel_max = 0.0
    if with_tunnel:
        v = env.sway_speed_m_s
        tau_v = float(model.d_v(v)) * v
        tunnel_max = env.margin * tau_v
        diff = 0.5 * abs(xt * tau_v) / ys  # stern differential cancelling the tunnel moment
        fwd = max(fwd, diff)
        rev = max(rev, diff)
    fwd = env.margin * fwd
    rev = max(env.margin * rev, reverse_ratio * fwd)
    if fwd <= 0.0:  # pragma: no cover - only for a degenerate envelope
        raise ValueError(f"envelope: gives no thrust requirement for model {model.name!r}")
    ths = [
        Thruster("stern_port", xs, -ys, 0.0, fwd, rev),
        Thruster("stern_stbd", xs, ys, 0.0, fwd, rev),
    ]
    if with_tunnel:
        if tunnel_max <= 0.0:
            raise ValueError(
                f"envelope.sway_speed_m_s: expected > 0 with a tunnel thruster, got "
                f"{env.sway_speed_m_s!r}")
        ths.append(Thruster("tunnel", xt, 0.0, math.pi / 2.0, tunnel_max, tunnel_max,
                            fade_u_half_m_s=tunnel_u_half_m_s))
    return ThrusterTable(tuple(ths), priority=priority)


def unicycle_table(model: UnicycleParams, *, max_force_n: float | None = None,
                   max_moment_n_m: float | None = None,
                   priority: tuple[DOF, ...] = DEFAULT_PRIORITY) -> ThrusterTable:
    """The unicycle's two driven wheels as a mixing table (F and N of (3.15)).

    The differential drive is the same structure as the AUV's stern pair: a wheel's
    traction force acts along the body x axis at ``y = -/+ L`` (``L`` =
    ``model.axle_half_length_m``), so ``F = F_port + F_stbd`` and
    ``N = L (F_port - F_stbd)``; allocation is then the exact inverse, i.e. a
    pass-through of ``(F, N)`` as long as no wheel saturates. (Which wheel the thesis
    calls "right" in ``r = R/(2L) (w_r - w_l)`` depends on its x-right/y-up picture; here
    the wheel names say on which side of the NED body frame they sit.)

    Each wheel's limit ``w`` (both senses) is ``max(F_max/2, N_max/(2L))``, so ``F_max``
    alone and ``N_max`` alone are reachable. Defaults: ``F_max = 10 m`` (10 m/s^2 of
    acceleration) and ``N_max = 10 max(I, 1)`` N m (the laws (4.13, 4.40) add an
    ``(th_e - delta)/gamma`` term of order 1 N m to ``N`` whatever the inertia). The
    thesis puts no limit on F and N; these are meant to be generous.
    """
    if not isinstance(model, UnicycleParams):
        raise ValueError(f"model: expected UnicycleParams, got {model!r}")
    F = 10.0 * model.mass_kg if max_force_n is None else _finite("max_force_n", max_force_n)
    N = 10.0 * max(model.inertia_kg_m2, 1.0) if max_moment_n_m is None else \
        _finite("max_moment_n_m", max_moment_n_m)
    if F <= 0.0:
        raise ValueError(f"max_force_n: expected > 0 N, got {F!r}")
    if N <= 0.0:
        raise ValueError(f"max_moment_n_m: expected > 0 N m, got {N!r}")
    L = model.axle_half_length_m
    w = max(F / 2.0, N / (2.0 * L))
    return ThrusterTable((
        Thruster("wheel_port", 0.0, -L, 0.0, w, w),
        Thruster("wheel_stbd", 0.0, L, 0.0, w, w),
    ), priority=priority)
