"""Formation geometry: each vehicle's path is the baseline plus an offset in the baseline's
Frenet frame (6.1, 6.16), with patterns, scheduled pattern changes, rotation and scaling
(6.21), (6.22), (6.23), eq. 6.54).

The path of vehicle i (6.16, with the dynamic virtual structure of 6.21)::

    p_i(tau) = p_0(tau) + R(psi_0(tau)) M(t) l_i(tau, t)

- ``p_0`` is the baseline (the ``[path]`` of the mission), ``psi_0 = atan2(y_0', x_0')`` its
  heading and ``R(psi_0)`` the rotation from its Frenet frame to NED, so
  ``l = [along, lateral]`` with ``lateral > 0`` to the right of the direction of travel
  (NED; the thesis's pictures are x-right/y-up, i.e. mirrored, with the same formulas).
- ``l_i(tau)`` may depend on the path parameter: a constant plus waves
  ``A cos(omega tau + phi)`` per component (:class:`Offset`), which covers the thesis's
  eq. 6.51 (``l_2 = [3, 3 cos(0.5 tau) + 8]``) and (6.53) (constants).
- ``M(t) = R(theta(t)) S(t)``, ``S = diag(s_along, s_lateral)`` (6.23) and
  ``R(theta) = [[cos, sin], [-sin, cos]]`` as printed in (6.22). The thesis applies
  ``R(theta) S`` after ``R(psi_0)`` (in NED axes); here it acts in the formation (Frenet)
  frame, before ``R(psi_0)``. Rotations commute in the plane, so this differs from (6.21)
  only for unequal scale factors, where scaling the along-track and lateral spacings is
  the meaningful choice. The thesis's only use eq. 6.54 has ``a = b``.

Time-varying offsets (pattern changes, scaling, rotation). The control laws take a path
that depends on ``tau`` only. The fleet layer therefore hands each vehicle's law, every
control period, the path *frozen at the current time*: :meth:`Formation.path` returns a
:class:`FormationPath` built from ``l_i(., t)`` and ``M(t)``. The laws see the
derivatives in ``tau`` exactly; the motion of the path itself (``dp_i/dt`` at fixed tau) is
not fed forward, so a change that moves a vehicle's path at a rate ``v_path`` shows up as a
tracking lag of order ``v_path`` times the law's time constant, and vanishes once the
change is over. Changes are smooth: a pattern change blends the old and the new offsets
with the quintic smoothstep ``b(s) = 10 s^3 - 15 s^4 + 6 s^5`` (C2: no jump in the path's
velocity or acceleration) over its duration; scale and rotation are piecewise linear in
time (the thesis's 6.54 is linear, starting at t = 600 s).

Patterns (:func:`in_line`, :func:`triangle`, :func:`circle`) give offsets per vehicle id
in the fleet's order; :class:`Formation` holds the initial offsets, the scheduled
changes and the scale/rotation schedules. The coordination variable is the baseline
parameter ``tau`` of each vehicle's virtual target: vehicles are in formation when their
targets have the same ``tau`` (and sit on their paths).

Derivatives. :class:`FormationPath` gives x, y and their tau-derivatives exactly up to
order 3 (from the baseline's up to order 4 and the offset's in closed form, written once
in complex arithmetic for scalars and arrays), and the 4th order as a central difference
of the 3rd (as :class:`autopilot.paths.OffsetPath` does). The path is regular where
``|p_i'| > 0``; an offset larger than the baseline's radius of curvature on the inside of
a bend makes a cusp (Assumption 6.2.1 fails there), which :meth:`FormationPath.check`
reports.
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from autopilot.frenet import frame, heading_rates
from autopilot.paths import Path, PathPoint, StraightLine

__all__ = [
    "Wave",
    "Offset",
    "FormationPath",
    "MovingFormationPath",
    "Piecewise",
    "PatternChange",
    "Formation",
    "in_line",
    "triangle",
    "circle",
    "smoothstep",
    "smoothstep_jet",
]


def _finite(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {v!r}")
    return float(v)


# --------------------------------------------------------------------------------------
# Offsets l(tau)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Wave:
    """``amplitude_m cos(omega tau + phase_rad)``; ``omega`` in rad per unit tau."""

    amplitude_m: float
    omega: float
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        _finite("Wave.amplitude_m", self.amplitude_m)
        _finite("Wave.omega", self.omega)
        _finite("Wave.phase_rad", self.phase_rad)


@dataclass(frozen=True)
class Offset:
    """An offset ``l(tau) = [along, lateral]`` in the baseline's Frenet frame, metres.

    Each component is a constant plus a sum of :class:`Wave` terms. ``lateral > 0`` is to
    the right of the direction of travel (NED).
    """

    along_m: float = 0.0
    lateral_m: float = 0.0
    along_waves: tuple[Wave, ...] = ()
    lateral_waves: tuple[Wave, ...] = ()

    def __post_init__(self) -> None:
        _finite("Offset.along_m", self.along_m)
        _finite("Offset.lateral_m", self.lateral_m)
        for name in ("along_waves", "lateral_waves"):
            w = tuple(getattr(self, name))
            for x in w:
                if not isinstance(x, Wave):
                    raise ValueError(f"Offset.{name}: expected Wave terms, got {x!r}")
            object.__setattr__(self, name, w)

    @property
    def is_constant(self) -> bool:
        return not self.along_waves and not self.lateral_waves

    def scaled(self, k: float) -> "Offset":
        """``k l(tau)``."""
        return Offset(k * self.along_m, k * self.lateral_m,
                      tuple(Wave(k * w.amplitude_m, w.omega, w.phase_rad) for w in self.along_waves),
                      tuple(Wave(k * w.amplitude_m, w.omega, w.phase_rad) for w in self.lateral_waves))

    def __add__(self, other: "Offset") -> "Offset":
        return Offset(self.along_m + other.along_m, self.lateral_m + other.lateral_m,
                      self.along_waves + other.along_waves,
                      self.lateral_waves + other.lateral_waves)

    def blend(self, other: "Offset", s: float) -> "Offset":
        """``(1 - s) self + s other`` (terms with zero weight dropped)."""
        if s <= 0.0:
            return self
        if s >= 1.0:
            return other
        return self.scaled(1.0 - s) + other.scaled(s)

    def value(self, tau: float) -> tuple[float, float]:
        """``(along, lateral)`` at a scalar ``tau``, m."""
        z = self._derivs(tau, math)[0]
        return z.real, z.imag

    def _derivs(self, tau, xp):
        """``l, l', l'', l'''`` as complex ``along + 1j lateral`` (scalar or array)."""
        a0 = complex(self.along_m, self.lateral_m)
        z0, z1, z2, z3 = a0 + 0.0 * tau, 0.0 * tau, 0.0 * tau, 0.0 * tau
        for waves, unit in ((self.along_waves, 1.0), (self.lateral_waves, 1j)):
            for w in waves:
                ph = w.omega * tau + w.phase_rad
                c, s = xp.cos(ph), xp.sin(ph)
                A, om = w.amplitude_m * unit, w.omega
                z0 = z0 + A * c
                z1 = z1 - A * om * s
                z2 = z2 - A * om * om * c
                z3 = z3 + A * om * om * om * s
        return z0, z1, z2, z3


def _transform(theta: float, s_along: float, s_lateral: float) -> tuple[complex, complex]:
    """``(alpha, beta)`` with ``M z = alpha z + beta conj(z)`` for
    ``M = R(theta) diag(s_along, s_lateral)`` (6.23), ``R(theta) = [[c, s], [-s, c]]`` (6.22)."""
    e = cmath.exp(-1j * theta)
    return 0.5 * (s_along + s_lateral) * e, 0.5 * (s_along - s_lateral) * e


# --------------------------------------------------------------------------------------
# The offset path
# --------------------------------------------------------------------------------------
def _upto3(d, l, alpha: complex, beta: complex):
    """Offset-path derivatives up to order 3 from the baseline's ``d`` (x, y, x1, y1, ...,
    x4, y4: floats or arrays) and the offset's complex derivatives ``l`` (l0..l3), for a
    constant transform ``m = M l = alpha l + beta conj(l)``."""
    return _upto3_m(d, tuple(alpha * z + beta * z.conjugate() for z in l))


def _upto3_m(d, m):
    """Offset-path derivatives up to order 3 from the baseline's ``d`` and the complex
    tau-derivatives ``m = (m0, m1, m2, m3)`` of the transformed offset ``M l``.

    ``o = E m`` with ``E = exp(i psi_0) = (x1 + i y1)/ubar_0``; Leibniz with
    ``E' = i p1 E``, ``E'' = (i p2 - p1^2) E``, ``E''' = (i p3 - 3 p1 p2 - i p1^3) E``.
    """
    x, y, x1, y1, x2, y2, x3, y3, x4, y4 = d
    q, p1, p2, p3 = heading_rates(x1, y1, x2, y2, x3, y3, x4, y4)
    E = (x1 + 1j * y1) / q ** 0.5
    m0, m1, m2, m3 = m
    j = 1j
    o0 = E * m0
    o1 = E * (j * p1 * m0 + m1)
    o2 = E * ((j * p2 - p1 * p1) * m0 + 2.0 * j * p1 * m1 + m2)
    o3 = E * ((j * p3 - 3.0 * p1 * p2 - j * p1 * p1 * p1) * m0
              + 3.0 * (j * p2 - p1 * p1) * m1 + 3.0 * j * p1 * m2 + m3)
    return (x + o0.real, y + o0.imag, x1 + o1.real, y1 + o1.imag,
            x2 + o2.real, y2 + o2.imag, x3 + o3.real, y3 + o3.imag)


class FormationPath(Path):
    """``p_0(tau) + R(psi_0(tau)) M l(tau)`` for a fixed offset and transform: (6.16), and
    (6.21) with ``M`` applied to the offset before ``R(psi_0)`` (module doc).

    Parameters
    ----------
    baseline : autopilot.paths.Path
    offset : Offset
    theta_rad : float
        Formation rotation of (6.22), rad.
    scale : (float, float)
        ``(s_along, s_lateral)`` of (6.23) (> 0).
    """

    _H4 = 1e-4

    def __init__(self, baseline: Path, offset: Offset = Offset(), theta_rad: float = 0.0,
                 scale: tuple[float, float] = (1.0, 1.0)) -> None:
        if not isinstance(baseline, Path):
            raise ValueError(f"baseline: expected an autopilot.paths.Path, got {baseline!r}")
        if not isinstance(offset, Offset):
            raise ValueError(f"offset: expected an Offset, got {offset!r}")
        s1, s2 = (_finite("scale[0]", scale[0]), _finite("scale[1]", scale[1]))
        if not (s1 > 0.0 and s2 > 0.0):
            raise ValueError(f"scale: expected factors > 0, got {tuple(scale)!r}")
        self.base = baseline
        self.offset = offset
        self.theta = _finite("theta_rad", theta_rad)
        self.scale = (s1, s2)
        self._ab = _transform(self.theta, s1, s2)
        self.tau_min, self.tau_max = baseline.tau_min, baseline.tau_max
        self._zero = offset == Offset()
        self._m_const = None
        self._line = None
        if offset.is_constant:     # m = M l is a constant: precompute it
            a, b = self._ab
            z = complex(offset.along_m, offset.lateral_m)
            self._m_const = (a * z + b * z.conjugate(), 0j, 0j, 0j)
            if isinstance(baseline, StraightLine):
                # a straight baseline shifted by a constant offset is a straight line
                m = self._m_const[0] * cmath.exp(1j * baseline.heading)
                self._line = StraightLine((baseline.x0 + m.real, baseline.y0 + m.imag),
                                          baseline.heading, baseline.ubar_m)

    def _scalar3(self, tau: float) -> tuple[float, ...]:
        if self._line is not None:
            return self._line.scalar_derivatives(tau)[:8]
        d = self.base.scalar_derivatives(tau)
        if self._zero:
            return d[:8]
        if self._m_const is not None:
            return _upto3_m(d, self._m_const)
        return _upto3(d, self.offset._derivs(tau, math), *self._ab)

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        tau = float(tau)
        if self._zero:
            return self.base.scalar_derivatives(tau)
        if self._line is not None:
            return self._line.scalar_derivatives(tau)
        a = self._scalar3(tau)
        h = self._H4
        hi = self._scalar3(tau + h)
        lo = self._scalar3(tau - h)
        return a + ((hi[6] - lo[6]) / (2 * h), (hi[7] - lo[7]) / (2 * h))

    def ubar_and_rate(self, tau: float) -> tuple[float, float]:
        if self._line is not None:
            return self._line.ubar_and_rate(tau)
        return super().ubar_and_rate(tau)

    def _point_scalar(self, tau: float) -> PathPoint:
        # point() needs orders up to 3 only
        if self._line is not None:
            return self._line._point_scalar(tau)
        x, y, x1, y1, x2, y2, x3, y3 = self._scalar3(tau)
        psi, ubar, wbar, cc, gc, ubar_p, wbar_p = frame(x1, y1, x2, y2, x3, y3)
        return PathPoint(tau, x, y, x1, y1, psi, ubar, wbar, cc, gc, ubar_p, wbar_p)

    def _array3(self, tau: np.ndarray) -> np.ndarray:
        d = self.base.derivatives(tau)
        flat = tuple(d[k, j] for k in range(5) for j in range(2))
        vals = _upto3(flat, self.offset._derivs(tau, np), *self._ab)
        out = np.empty((5, 2) + np.shape(tau))
        for k in range(4):
            out[k, 0], out[k, 1] = vals[2 * k], vals[2 * k + 1]
        return out

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        if self._zero:
            return self.base.derivatives(tau)
        out = self._array3(tau)
        h = self._H4
        out[4] = (self._array3(tau + h)[3] - self._array3(tau - h)[3]) / (2 * h)
        return out

    def check(self, tau_lo: float, tau_hi: float, what: str = "formation path",
              n: int = 2001) -> None:
        """Raise ValueError if the path is not regular on ``[tau_lo, tau_hi]``."""
        lo, hi = max(tau_lo, self.tau_min), min(tau_hi, self.tau_max)
        taus = np.linspace(lo, hi, n)
        self._check_regular(taus, what)
        d1 = self.derivatives(taus)[1]
        b1 = self.base.derivatives(taus)[1]
        back = np.flatnonzero(d1[0] * b1[0] + d1[1] * b1[1] <= 0.0)
        if back.size:
            raise ValueError(
                f"{what}: path is not regular for the formation: it runs against the "
                f"baseline near tau = {taus[back[0]]:.6g} (an offset larger than the "
                "baseline's radius of curvature on the inside of a bend)")

    def min_ubar(self, tau_lo: float, tau_hi: float, n: int = 2001) -> float:
        """Smallest ``|p'(tau)|`` sampled on ``[tau_lo, tau_hi]`` (0 at a cusp)."""
        d1 = self.derivatives(np.linspace(tau_lo, tau_hi, n))[1]
        return float(np.min(np.hypot(d1[0], d1[1])))


# --------------------------------------------------------------------------------------
# Paths that move in time
# --------------------------------------------------------------------------------------
def _jmul(a, b):
    """Product of two jets (value and first three derivatives)."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (a0 * b0, a1 * b0 + a0 * b1, a2 * b0 + 2.0 * a1 * b1 + a0 * b2,
            a3 * b0 + 3.0 * (a2 * b1 + a1 * b2) + a0 * b3)


def _jexp_mi(th):
    """Jet of ``exp(-i theta)`` from the jet of theta."""
    g1, g2, g3 = -1j * th[1], -1j * th[2], -1j * th[3]
    e0 = cmath.exp(-1j * th[0])
    return (e0, g1 * e0, (g2 + g1 * g1) * e0, (g3 + 3.0 * g1 * g2 + g1 * g1 * g1) * e0)


class MovingFormationPath(FormationPath):
    """A vehicle's path while its formation changes (module doc, "Time-varying offsets").

    At the control period's time ``t`` the law gets ``p_i(tau) = p_0(tau) + R(psi_0(tau))
    M(t_tau) l_i(tau, t_tau)`` with ``t_tau = t + (tau - tau_ref)/rate``: the offset each
    point of the path will have when the vehicle's target gets there at the reference
    rate. At ``tau = tau_ref`` (the target now) the point is where the time-frozen path
    puts it; its tau-derivatives carry the offset's time rate divided by ``rate``, so the
    law's own feed-forward (``ubar tau_dot``) moves the target with the formation. The
    time functions (quintic blends of pattern changes, piecewise-linear scale and
    rotation) enter through their derivatives up to order 3 (jets).
    """

    def __init__(self, formation: "Formation", vid: int, t: float, tau_ref: float,
                 rate: float) -> None:
        th, s1, s2 = formation.transform(t)
        super().__init__(formation.baseline, formation.offset(vid, t), th, (s1, s2))
        self.formation = formation
        self.vid = vid
        self.t = float(t)
        self.tau_ref = float(tau_ref)
        self.rate = float(rate)
        self._zero = False
        self._line = None
        self._m_const = None

    def _scalar3(self, tau: float) -> tuple[float, ...]:
        f = self.formation
        k = 1.0 / self.rate
        tt = self.t + (tau - self.tau_ref) * k
        old, new, b = f._blend_jet(self.vid, tt)
        lo = old._derivs(tau, math)
        if new is not old:
            b = (b[0], b[1] * k, b[2] * k * k, b[3] * k * k * k)
            ln = new._derivs(tau, math)
            L = tuple(a + c for a, c in zip(lo, _jmul(b, tuple(y - x for x, y in zip(lo, ln)))))
        else:
            L = lo
        E = _jexp_mi(f.rotation.jet(tt, k))
        sa = f.scale_along.jet(tt, k)
        sl = f.scale_lateral.jet(tt, k)
        alpha = _jmul(tuple(0.5 * (a + c) for a, c in zip(sa, sl)), E)
        beta = _jmul(tuple(0.5 * (a - c) for a, c in zip(sa, sl)), E)
        m = tuple(a + c for a, c in zip(_jmul(alpha, L),
                                        _jmul(beta, tuple(z.conjugate() for z in L))))
        return _upto3_m(self.base.scalar_derivatives(tau), m)

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        tau = float(tau)
        a = self._scalar3(tau)
        h = self._H4
        hi = self._scalar3(tau + h)
        lo = self._scalar3(tau - h)
        return a + ((hi[6] - lo[6]) / (2 * h), (hi[7] - lo[7]) / (2 * h))

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        out = np.empty((5, 2) + tau.shape)
        for idx in np.ndindex(tau.shape):
            vals = self.scalar_derivatives(float(tau[idx]))
            for kk in range(5):
                out[(kk, 0) + idx] = vals[2 * kk]
                out[(kk, 1) + idx] = vals[2 * kk + 1]
        return out


# --------------------------------------------------------------------------------------
# Schedules
# --------------------------------------------------------------------------------------
def smoothstep_jet(s: float, T: float) -> tuple[float, float, float, float]:
    """:func:`smoothstep` of ``s = (t - t0)/T`` and its derivatives in t (to order 3)."""
    if s <= 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    if s >= 1.0:
        return (1.0, 0.0, 0.0, 0.0)
    b = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    b1 = 30.0 * s * s * (1.0 - s) * (1.0 - s)
    b2 = 60.0 * s - 180.0 * s * s + 120.0 * s * s * s
    b3 = 60.0 - 360.0 * s + 360.0 * s * s
    return (b, b1 / T, b2 / (T * T), b3 / (T * T * T))


def smoothstep(s: float) -> float:
    """Quintic smoothstep on [0, 1] (0 and 1 outside): C2 at both ends."""
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class Piecewise:
    """A piecewise-linear function of time: ``((t0, v0), (t1, v1), ...)``, held constant
    outside the points; times strictly increasing."""

    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        pts = tuple((float(t), float(v)) for t, v in self.points)
        if not pts:
            raise ValueError("Piecewise: expected at least one (t, value) point")
        for i, (t, v) in enumerate(pts):
            if not (math.isfinite(t) and math.isfinite(v)):
                raise ValueError(f"Piecewise point {i}: expected finite (t, value), got {(t, v)!r}")
            if i and not t > pts[i - 1][0]:
                raise ValueError(f"Piecewise point {i}: times must increase strictly, got "
                                 f"{[p[0] for p in pts]!r}")
        object.__setattr__(self, "points", pts)

    @classmethod
    def constant(cls, v: float) -> "Piecewise":
        return cls(((0.0, v),))

    def __call__(self, t: float) -> float:
        pts = self.points
        if t <= pts[0][0]:
            return pts[0][1]
        for (t0, v0), (t1, v1) in zip(pts, pts[1:]):
            if t < t1:
                return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        return pts[-1][1]

    def jet(self, t: float, k: float = 1.0) -> tuple[float, float, float, float]:
        """Value and derivatives (to order 3) at ``t``, the derivatives multiplied by
        ``k, k^2, k^3`` (chain rule for ``t = t0 + k tau``); the slope is the segment's
        (right-sided at a breakpoint)."""
        pts = self.points
        v = self(t)
        for (t0, v0), (t1, v1) in zip(pts, pts[1:]):
            if t0 <= t < t1:
                return (v, (v1 - v0) / (t1 - t0) * k, 0.0, 0.0)
        return (v, 0.0, 0.0, 0.0)

    @property
    def is_constant(self) -> bool:
        return all(v == self.points[0][1] for _, v in self.points)

    def varies_at(self, t: float) -> bool:
        """True when ``t`` lies in a segment whose end values differ."""
        pts = self.points
        for (t0, v0), (t1, v1) in zip(pts, pts[1:]):
            if t0 <= t < t1 and v0 != v1:
                return True
        return False

    def range(self) -> tuple[float, float]:
        vs = [v for _, v in self.points]
        return min(vs), max(vs)


@dataclass(frozen=True)
class PatternChange:
    """A scheduled change of every vehicle's offset to ``offsets`` over
    ``[t_start_s, t_start_s + duration_s]`` (quintic blend); vehicles not named keep
    theirs. ``name`` is for messages and reports."""

    t_start_s: float
    duration_s: float
    offsets: Mapping[int, Offset]
    name: str = ""

    def __post_init__(self) -> None:
        _finite("PatternChange.t_start_s", self.t_start_s)
        d = _finite("PatternChange.duration_s", self.duration_s)
        if d < 0.0:
            raise ValueError(f"PatternChange.duration_s: expected >= 0 s, got {d!r}")

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s


# --------------------------------------------------------------------------------------
# Patterns
# --------------------------------------------------------------------------------------
def _lateral_order(k: int, spacing: float) -> float:
    """0, +d, -d, +2d, -2d, ... (the first vehicle on the baseline, the others either side:
    the thesis's pipeline has dy = [0, +7, -7])."""
    if k == 0:
        return 0.0
    rank = (k + 1) // 2
    return spacing * rank * (1.0 if k % 2 == 1 else -1.0)


def in_line(ids: Sequence[int], spacing_m: float) -> dict[int, Offset]:
    """Abreast on parallel paths (Fig. 6.2): lateral offsets 0, +d, -d, +2d, ... in the
    order of ``ids``; no along-track offset."""
    _finite("spacing_m", spacing_m)
    return {v: Offset(0.0, _lateral_order(k, spacing_m)) for k, v in enumerate(ids)}


def triangle(ids: Sequence[int], spacing_m: float, l0_m: float) -> dict[int, Offset]:
    """The in-line lateral offsets with each pair of wingmen ``l0_m`` further behind
    (sec. 6.3.1.2: front vehicle on the baseline, wingmen at dy = +-spacing, l0 behind)."""
    _finite("spacing_m", spacing_m)
    _finite("l0_m", l0_m)
    return {v: Offset(-l0_m * ((k + 1) // 2), _lateral_order(k, spacing_m))
            for k, v in enumerate(ids)}


def circle(ids: Sequence[int], radius_m: float) -> dict[int, Offset]:
    """Vertices evenly on a circle about the formation reference point (6.53):
    ``l_i = [R sin(2 pi (i-1)/N), R cos(2 pi (i-1)/N)]``."""
    r = _finite("radius_m", radius_m)
    n = len(ids)
    return {v: Offset(r * math.sin(2 * math.pi * k / n), r * math.cos(2 * math.pi * k / n))
            for k, v in enumerate(ids)}


# --------------------------------------------------------------------------------------
# The formation
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Formation:
    """Per-vehicle paths over time (module doc).

    Parameters
    ----------
    baseline : Path
    offsets : mapping id -> Offset
        The initial pattern (every vehicle of the fleet).
    changes : sequence of PatternChange
        Sorted by start; they may not overlap.
    scale_along, scale_lateral : Piecewise
        ``s_along(t)``, ``s_lateral(t)`` (6.23, 6.54), > 0.
    rotation : Piecewise
        ``theta(t)`` of (6.22), rad.
    """

    baseline: Path
    offsets: Mapping[int, Offset]
    changes: tuple[PatternChange, ...] = ()
    scale_along: Piecewise = field(default_factory=lambda: Piecewise.constant(1.0))
    scale_lateral: Piecewise = field(default_factory=lambda: Piecewise.constant(1.0))
    rotation: Piecewise = field(default_factory=lambda: Piecewise.constant(0.0))
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _static: bool = field(default=False, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.offsets:
            raise ValueError("Formation.offsets: expected an offset for every vehicle")
        ids = set(self.offsets)
        ch = tuple(sorted(self.changes, key=lambda c: c.t_start_s))
        for k, c in enumerate(ch):
            unknown = sorted(set(c.offsets) - ids)
            if unknown:
                raise ValueError(f"Formation.changes[{k}] ({c.name or 'change'}): vehicles "
                                 f"{unknown} are not in the formation (ids {sorted(ids)})")
            if k and c.t_start_s < ch[k - 1].t_end_s:
                raise ValueError(
                    f"Formation.changes[{k}] ({c.name or 'change'}) starts at "
                    f"{c.t_start_s:g} s, before changes[{k - 1}] ends at {ch[k - 1].t_end_s:g} s")
        object.__setattr__(self, "changes", ch)
        object.__setattr__(self, "_static", not ch and self.scale_along.is_constant
                           and self.scale_lateral.is_constant and self.rotation.is_constant)
        for name in ("scale_along", "scale_lateral"):
            lo, _ = getattr(self, name).range()
            if not lo > 0.0:
                raise ValueError(f"Formation.{name}: expected factors > 0, got {lo!r}")

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(self.offsets)

    def offset(self, vid: int, t: float) -> Offset:
        """Vehicle ``vid``'s offset pattern at time ``t`` (before scale and rotation)."""
        old, new, b = self._blend_jet(vid, t)
        return old.blend(new, b[0]) if new is not old else old

    def _blend_jet(self, vid: int, t: float):
        """``(old, new, b)``: the offsets a change blends between at ``t`` and the jet of
        its weight (``new is old`` outside changes)."""
        cur = self.offsets[vid]
        for c in self.changes:
            if t < c.t_start_s:
                break
            nxt = c.offsets.get(vid, cur)
            if c.duration_s == 0.0 or t >= c.t_end_s:
                cur = nxt
                continue
            return cur, nxt, smoothstep_jet((t - c.t_start_s) / c.duration_s, c.duration_s)
        return cur, cur, (1.0, 0.0, 0.0, 0.0)

    def transform(self, t: float) -> tuple[float, float, float]:
        """``(theta, s_along, s_lateral)`` at ``t``."""
        return self.rotation(t), self.scale_along(t), self.scale_lateral(t)

    def changing(self, t: float) -> bool:
        """Whether any vehicle's path moves at time ``t``."""
        if any(c.t_start_s <= t < c.t_end_s for c in self.changes):
            return True
        return (self.scale_along.varies_at(t) or self.scale_lateral.varies_at(t)
                or self.rotation.varies_at(t))

    def path(self, vid: int, t: float, tau_ref: float | None = None,
             rate: float | None = None) -> FormationPath:
        """Vehicle ``vid``'s path at time ``t``.

        While the formation changes and ``tau_ref`` (the vehicle's target parameter now)
        and ``rate`` (the reference rate of tau, per s, > 0) are given, a
        :class:`MovingFormationPath` (the offset's time rate enters through tau);
        otherwise the path frozen at ``t`` (cached while nothing changes).
        """
        if self._static:
            p = self._cache.get(vid)
            if p is None:
                th, s1, s2 = self.transform(0.0)
                p = self._cache[vid] = FormationPath(self.baseline, self.offsets[vid], th,
                                                     (s1, s2))
            return p
        if (tau_ref is not None and rate is not None and rate > 0.0
                and self.changing(t)):
            return MovingFormationPath(self, vid, t, tau_ref, rate)
        off = self.offset(vid, t)
        th, s1, s2 = self.transform(t)
        key = (vid, off, th, s1, s2)
        p = self._cache.get(key)
        if p is None:
            if len(self._cache) > 4096:
                self._cache.clear()
            p = FormationPath(self.baseline, off, th, (s1, s2))
            self._cache[key] = p
        return p

    def slot(self, vid: int, t: float, tau: float) -> tuple[float, float]:
        """Where vehicle ``vid`` should be when the formation's parameter is ``tau``."""
        pt = self.path(vid, t)._scalar3(float(tau))
        return pt[0], pt[1]

    def radius(self, vid: int, t: float, tau: float) -> float:
        """Distance of ``vid``'s slot from the baseline point at ``tau`` (m)."""
        x, y = self.slot(vid, t, tau)
        b = self.baseline.scalar_derivatives(float(tau))
        return math.hypot(x - b[0], y - b[1])

    def check_regular(self, tau_lo: float, tau_hi: float,
                      times: Iterable[float] = (0.0,)) -> None:
        """Every vehicle's path regular on ``[tau_lo, tau_hi]`` at the given times and at
        every change's end (ValueError naming the vehicle and the time otherwise)."""
        ts = sorted(set(list(times) + [c.t_end_s for c in self.changes]
                        + [c.t_start_s for c in self.changes]))
        for t in ts:
            for vid in self.ids:
                self.path(vid, t).check(tau_lo, tau_hi, what=f"vehicle {vid}'s path at t = {t:g} s")
