"""Path geometry (4.17): parameterized planar paths and their differential quantities.

A path is ``p(tau) = (x_r(tau), y_r(tau))`` in local NED metres (x north, y east). With
primes for d/dtau, :meth:`Path.point` returns, at any ``tau`` (scalar or array):

- ``psi``   = atan2(y', x'), the path heading psi_r (= psi_F of the Frenet frame), rad;
- ``ubar``  = sqrt(x'^2 + y'^2), metres of path per unit tau;
- ``wbar``  = (x' y'' - x'' y') / (x'^2 + y'^2), heading rate per unit tau, rad;
- ``cc``    = wbar / ubar, the signed curvature, 1/m;
- ``gc``    = d cc / ds, its arc-length derivative, 1/m^2;
- ``ubar_p``, ``wbar_p`` = d ubar / dtau and d wbar / dtau (needed by the backstepping
  laws, which differentiate the kinematic commands in time).

Every concrete path gives the derivatives of (x, y) up to order 4 in closed form; the
differential quantities are computed from them once, here. Regularity
(Assumption 4.3.1, ``0 < ubar``) is checked where the path is built (degenerate inputs
raise ``ValueError`` naming what is wrong).

Shapes: :class:`StraightLine`, :class:`Circle`, :class:`Sinusoid` (Fig. 1.12 and 4.7,
made a path along x), :class:`PolynomialPath` (the S-path 5.65 with Tables 5.2 and 6.2),
:class:`WaypointPath` (a C2 natural cubic spline through waypoints) and
:class:`OffsetPath` (a baseline shifted in its own Frenet frame, 6.1 and 6.16).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .frenet import frame as _frame, heading_rates as _heading_rates
from .frozen import fast_init

__all__ = [
    "PathPoint",
    "Path",
    "StraightLine",
    "Circle",
    "Sinusoid",
    "PolynomialPath",
    "WaypointPath",
    "OffsetPath",
    "S_PATH_TABLE_5_2",
    "PIPELINE_TABLE_6_2",
]


@fast_init
@dataclass(frozen=True, slots=True)
class PathPoint:
    """Differential geometry of a path at one parameter value (see the module doc)."""

    tau: float
    x: float
    y: float
    dx: float
    dy: float
    psi: float
    ubar: float
    wbar: float
    cc: float
    gc: float
    ubar_p: float
    wbar_p: float


def _point_from(tau, x, y, x1, y1, x2, y2, x3, y3, sqrt=math.sqrt,
                atan2=math.atan2) -> PathPoint:
    """:class:`PathPoint` from derivatives (the formulas of the module doc, in
    :func:`autopilot.frenet.frame`).

    Scalars by default; pass ``sqrt=np.sqrt, atan2=np.arctan2`` for arrays.
    """
    # (4.17): ubar and wbar
    return PathPoint(tau, x, y, x1, y1, *_frame(x1, y1, x2, y2, x3, y3, sqrt, atan2))


class Path:
    """Base class: subclasses implement :meth:`derivatives`.

    Attributes
    ----------
    tau_min, tau_max : float
        The parameter range where the path is defined (may be infinite).
    """

    tau_min: float = -math.inf
    tau_max: float = math.inf

    def derivatives(self, tau):
        """Derivatives of (x, y) in tau, orders 0..4.

        Returns
        -------
        numpy.ndarray
            Shape ``(5, 2) + shape(tau)``: ``d[k, 0]`` is the k-th derivative of x,
            ``d[k, 1]`` that of y.
        """
        raise NotImplementedError

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        """x, y and their first four tau-derivatives at one scalar ``tau``, as 10 floats
        ordered ``(x, y, x', y', x'', y'', x3, y3, x4, y4)``.

        The default converts :meth:`derivatives`; shapes used every control period
        override it with plain ``math`` (the per-step budget is tens of microseconds).
        """
        d = self.derivatives(float(tau))
        return tuple(float(d[k, j]) for k in range(5) for j in range(2))

    # Derived quantities -------------------------------------------------------------
    def point(self, tau) -> PathPoint:
        """The path's geometry at ``tau`` (scalar or array; see the module doc)."""
        if isinstance(tau, (float, int)) and not isinstance(tau, bool):
            return self._point_scalar(float(tau))
        d = self.derivatives(tau)
        return _point_from(tau, d[0, 0], d[0, 1], d[1, 0], d[1, 1], d[2, 0], d[2, 1],
                           d[3, 0], d[3, 1], sqrt=np.sqrt, atan2=np.arctan2)

    def ubar(self, tau: float) -> float:
        """``ubar = |p'(tau)|`` at one scalar ``tau`` (m per unit tau): ``point(tau).ubar``
        bit for bit, without building the whole :class:`PathPoint` (the coordination laws'
        reference rate asks for it every control period)."""
        if type(self)._point_scalar is not Path._point_scalar:
            return float(self._point_scalar(float(tau)).ubar)
        x1, y1 = self.scalar_derivatives(tau)[2:4]
        return math.sqrt(x1 * x1 + y1 * y1)

    def ubar_and_rate(self, tau: float) -> tuple[float, float]:
        """``(ubar, ubar_p)`` at one scalar ``tau``: ``point(tau).ubar`` and ``.ubar_p``
        bit for bit, without the rest of the :class:`PathPoint` (the coordination laws'
        path scale asks for them every control period)."""
        if type(self)._point_scalar is not Path._point_scalar:
            p = self._point_scalar(float(tau))
            return p.ubar, p.ubar_p
        x1, y1, x2, y2 = self.scalar_derivatives(float(tau))[2:6]
        q = x1 * x1 + y1 * y1                   # the operations of frenet.frame
        ubar = math.sqrt(q)
        return ubar, 0.5 * (2.0 * (x1 * x2 + y1 * y2)) / ubar

    def _point_scalar(self, tau: float) -> PathPoint:
        x, y, x1, y1, x2, y2, x3, y3 = self.scalar_derivatives(tau)[:8]
        psi, ubar, wbar, cc, gc, ubar_p, wbar_p = _frame(x1, y1, x2, y2, x3, y3)
        return PathPoint(tau, x, y, x1, y1, psi, ubar, wbar, cc, gc, ubar_p, wbar_p)

    def position(self, tau) -> np.ndarray:
        """``[x, y]`` at ``tau``."""
        d = self.derivatives(tau)
        return d[0]

    def arc_length(self, tau_a: float, tau_b: float, n: int = 2001) -> float:
        """Arc length between two parameter values (Simpson's rule on ``ubar``)."""
        if n % 2 == 0:
            n += 1
        taus = np.linspace(tau_a, tau_b, n)
        ub = self.point(taus).ubar
        h = (tau_b - tau_a) / (n - 1)
        return float(h / 3.0 * (ub[0] + ub[-1] + 4.0 * ub[1:-1:2].sum() + 2.0 * ub[2:-1:2].sum()))

    def project(self, x: float, y: float, tau_guess: float, *, window: float | None = None,
                iterations: int = 20) -> float:
        """Parameter of the point of the path nearest to (x, y), searched near ``tau_guess``.

        A coarse search over ``tau_guess +- window`` (default: about 50 m of path) is
        refined by Newton steps on ``(p(tau) - q) . p'(tau) = 0``; the result is clipped to
        ``[tau_min, tau_max]``.
        """
        pt = self.point(tau_guess)
        if window is None:
            window = 50.0 / max(float(pt.ubar), 1e-9)
        lo = max(self.tau_min, tau_guess - window)
        hi = min(self.tau_max, tau_guess + window)
        taus = np.linspace(lo, hi, 401)
        pos = self.position(taus)
        dist2 = (pos[0] - x) ** 2 + (pos[1] - y) ** 2
        tau = float(taus[int(np.argmin(dist2))])
        for _ in range(iterations):
            d = self.derivatives(tau)
            ex, ey = d[0, 0] - x, d[0, 1] - y
            g = ex * d[1, 0] + ey * d[1, 1]
            h = d[1, 0] ** 2 + d[1, 1] ** 2 + ex * d[2, 0] + ey * d[2, 1]
            if h <= 0.0:
                break
            step = g / h
            tau = float(np.clip(tau - step, self.tau_min, self.tau_max))
            if abs(step) < 1e-12:
                break
        return tau

    def _check_regular(self, taus: np.ndarray, what: str) -> None:
        """Refuse a path whose tangent vanishes on ``taus`` (or between two samples, which
        shows as the tangent turning by more than 90 degrees from one sample to the next)."""
        d1 = self.derivatives(taus)[1]
        ub = np.hypot(d1[0], d1[1])
        turn = d1[0, :-1] * d1[0, 1:] + d1[1, :-1] * d1[1, 1:]
        bad = np.flatnonzero(~np.isfinite(ub) | (ub <= 1e-9 * max(1.0, float(np.nanmax(ub)))))
        if bad.size == 0:
            bad = np.flatnonzero(turn <= 0.0)
        if bad.size:
            raise ValueError(
                f"{what}: path is not regular (ubar = |dp/dtau| vanishes near tau = "
                f"{taus[bad[0]]:.6g}); Assumption 4.3.1 needs 0 < ubar"
            )


def _finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return v


class StraightLine(Path):
    """``p(tau) = start + tau * direction`` with ``|direction| = speed`` (ubar constant).

    Parameters
    ----------
    start_m : (float, float)
        Point at tau = 0 (x, y) in m.
    heading_rad : float
        Direction of the line, rad from x (north) toward y (east).
    ubar_m : float
        Metres of path per unit tau (> 0); 1 makes tau the arc length.
    """

    def __init__(self, start_m=(0.0, 0.0), heading_rad: float = 0.0, ubar_m: float = 1.0):
        self.x0 = _finite("start_m[0]", start_m[0])
        self.y0 = _finite("start_m[1]", start_m[1])
        self.heading = _finite("heading_rad", heading_rad)
        self.ubar_m = _finite("ubar_m", ubar_m)
        if self.ubar_m <= 0.0:
            raise ValueError(f"ubar_m: expected a value > 0, got {ubar_m!r}")
        self._c, self._s = math.cos(self.heading), math.sin(self.heading)

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        d = np.zeros((5, 2) + tau.shape)
        d[0, 0] = self.x0 + self.ubar_m * self._c * tau
        d[0, 1] = self.y0 + self.ubar_m * self._s * tau
        d[1, 0] = self.ubar_m * self._c
        d[1, 1] = self.ubar_m * self._s
        return d

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        a, b = self.ubar_m * self._c, self.ubar_m * self._s
        return (self.x0 + a * tau, self.y0 + b * tau, a, b, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class Circle(Path):
    """Circle of radius R about a centre, tau in radians of arc angle.

    ``p(tau) = centre + R (cos(phase + dir tau), sin(phase + dir tau))``: with
    ``direction = +1`` the heading increases along the path (a turn to starboard in NED,
    curvature +1/R), with ``-1`` it decreases. ``ubar = R``, ``cc = direction / R``.

    Parameters
    ----------
    center_m : (float, float)
        Centre in m.
    radius_m : float
        Radius R in m (> 0).
    phase_rad : float
        Angle of the point at tau = 0 about the centre, measured from the x axis.
    direction : int
        +1 (curvature +1/R) or -1 (curvature -1/R).
    """

    def __init__(self, center_m=(0.0, 0.0), radius_m: float = 10.0, phase_rad: float = 0.0,
                 direction: int = 1):
        self.cx = _finite("center_m[0]", center_m[0])
        self.cy = _finite("center_m[1]", center_m[1])
        self.R = _finite("radius_m", radius_m)
        if self.R <= 0.0:
            raise ValueError(f"radius_m: expected a value > 0, got {radius_m!r}")
        self.phase = _finite("phase_rad", phase_rad)
        if direction not in (1, -1):
            raise ValueError(f"direction: expected +1 or -1, got {direction!r}")
        self.dir = int(direction)

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        a = self.phase + self.dir * tau
        c, s = np.cos(a), np.sin(a)
        R, k = self.R, self.dir
        d = np.empty((5, 2) + tau.shape)
        d[0, 0] = self.cx + R * c
        d[0, 1] = self.cy + R * s
        d[1, 0] = -R * k * s
        d[1, 1] = R * k * c
        d[2, 0] = -R * c
        d[2, 1] = -R * s
        d[3, 0] = R * k * s
        d[3, 1] = -R * k * c
        d[4, 0] = R * c
        d[4, 1] = R * s
        return d

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        a = self.phase + self.dir * tau
        c, s = math.cos(a), math.sin(a)
        R, k = self.R, self.dir
        return (self.cx + R * c, self.cy + R * s, -R * k * s, R * k * c, -R * c, -R * s,
                R * k * s, -R * k * c, R * c, R * s)


class Sinusoid(Path):
    """Sinusoid along x: ``x = x0 + tau``, ``y = offset + amplitude cos(omega tau)``.

    The thesis writes the path of Fig. 1.12 and 4.7 as ``x(g) = 0``,
    ``y(g) = -6 + 6 cos(0.04 pi g)`` with ``gdot = 1 m/s``: read literally it is a segment
    of the y axis traced back and forth, which no vehicle could follow "smoothly" as the
    figures show. The figures are a wave along x, so ``g`` is the along-axis coordinate:
    ``x = g``. The defaults are that path.
    """

    def __init__(self, amplitude_m: float = 6.0, omega_rad_per_m: float = 0.04 * math.pi,
                 offset_m: float = -6.0, x0_m: float = 0.0):
        self.A = _finite("amplitude_m", amplitude_m)
        self.w = _finite("omega_rad_per_m", omega_rad_per_m)
        self.offset = _finite("offset_m", offset_m)
        self.x0 = _finite("x0_m", x0_m)

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        A, w = self.A, self.w
        c, s = np.cos(w * tau), np.sin(w * tau)
        d = np.zeros((5, 2) + tau.shape)
        d[0, 0] = self.x0 + tau
        d[0, 1] = self.offset + A * c
        d[1, 0] = 1.0
        d[1, 1] = -A * w * s
        d[2, 1] = -A * w**2 * c
        d[3, 1] = A * w**3 * s
        d[4, 1] = A * w**4 * c
        return d

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        A, w = self.A, self.w
        c, s = math.cos(w * tau), math.sin(w * tau)
        w2 = w * w
        return (self.x0 + tau, self.offset + A * c, 1.0, -A * w * s, 0.0, -A * w2 * c,
                0.0, A * w2 * w * s, 0.0, A * w2 * w2 * c)


#: Table 5.2: the S-path of AUV path following case 1 (coefficients a_1..a_5, b_1..b_5).
S_PATH_TABLE_5_2 = ((0.0, 0.87, -0.02, -1e-6, 1.5e-6), (0.0, 0.5, -1e-3, -1e-5, 1e-7))
#: Table 6.2: the pipeline of coordinated path following.
PIPELINE_TABLE_6_2 = ((0.0, 0.87, -0.02, 1e-5, 1.5e-6), (0.0, 0.5, -5e-4, 1e-5, 1e-7))


class PolynomialPath(Path):
    """Polynomial path (5.65): ``x = sum a_i eta^(i-1)``, ``y = sum b_i eta^(i-1)``.

    Parameters
    ----------
    a, b : sequence of float
        Coefficients in increasing power (Tables 5.2 and 6.2 give five each).
    tau_range : (float, float)
        Where the path is used; it must be regular there (checked).
    """

    def __init__(self, a: Sequence[float], b: Sequence[float],
                 tau_range: tuple[float, float] = (0.0, 200.0)):
        self.a = np.array([_finite(f"a[{i}]", v) for i, v in enumerate(a)], dtype=float)
        self.b = np.array([_finite(f"b[{i}]", v) for i, v in enumerate(b)], dtype=float)
        if self.a.size == 0 or self.b.size == 0:
            raise ValueError("a, b: expected at least one coefficient each")
        lo, hi = (_finite("tau_range[0]", tau_range[0]), _finite("tau_range[1]", tau_range[1]))
        if not hi > lo:
            raise ValueError(f"tau_range: expected (lo, hi) with hi > lo, got {tau_range!r}")
        self.tau_min, self.tau_max = lo, hi
        # numpy.polynomial wants increasing powers, as the tables give them.
        self._px = [np.polynomial.Polynomial(self.a)]
        self._py = [np.polynomial.Polynomial(self.b)]
        for _ in range(4):
            self._px.append(self._px[-1].deriv())
            self._py.append(self._py[-1].deriv())
        self._cx = [tuple(float(c) for c in p.coef[::-1]) for p in self._px]
        self._cy = [tuple(float(c) for c in p.coef[::-1]) for p in self._py]
        self._check_regular(np.linspace(lo, hi, 2001), "PolynomialPath")

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        d = np.empty((5, 2) + tau.shape)
        for k in range(5):
            d[k, 0] = self._px[k](tau)
            d[k, 1] = self._py[k](tau)
        return d

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        out = []
        for cx, cy in zip(self._cx, self._cy):
            vx = vy = 0.0
            for c in cx:          # Horner, highest power first
                vx = vx * tau + c
            for c in cy:
                vy = vy * tau + c
            out.append(vx)
            out.append(vy)
        return tuple(out)


class WaypointPath(Path):
    """A C2 curve through waypoints: natural cubic splines in cumulative chord length.

    ``tau`` is the chord-length parameter in metres (close to arc length), from 0 at the
    first waypoint to the sum of the chords at the last.

    Parameters
    ----------
    waypoints_m : sequence of (x, y)
        At least two points; consecutive points must be distinct.
    closed : bool
        Join the last point to the first with periodic end conditions.

    Raises
    ------
    ValueError
        For fewer than two waypoints, non-finite coordinates or repeated consecutive
        waypoints (the message gives the index).
    """

    def __init__(self, waypoints_m, closed: bool = False):
        # lazy: scipy.interpolate costs about 0.5 s to import; only waypoint paths need it
        from scipy.interpolate import CubicSpline

        pts = np.asarray(waypoints_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"waypoints: expected a list of [x, y] pairs, got shape {pts.shape}")
        if pts.shape[0] < 2:
            raise ValueError(f"waypoints: expected at least 2 points, got {pts.shape[0]}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("waypoints: coordinates must be finite numbers")
        if closed and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        if closed:
            pts = np.vstack([pts, pts[:1]])
        chords = np.hypot(*np.diff(pts, axis=0).T)
        for i, c in enumerate(chords):
            if c < 1e-6:
                raise ValueError(
                    f"waypoints: points {i} and {i + 1} repeat ({pts[i, 0]:g}, {pts[i, 1]:g}); "
                    "consecutive waypoints must be distinct"
                )
        if closed and pts.shape[0] < 4:
            raise ValueError("waypoints: a closed path needs at least 3 distinct points")
        self.waypoints = pts
        self.knots = np.concatenate([[0.0], np.cumsum(chords)])
        bc = "periodic" if closed else ("natural" if pts.shape[0] > 2 else "not-a-knot")
        self._sx = CubicSpline(self.knots, pts[:, 0], bc_type=bc)
        self._sy = CubicSpline(self.knots, pts[:, 1], bc_type=bc)
        self.closed = closed
        self._cxs = [tuple(float(v) for v in col) for col in self._sx.c.T]
        self._cys = [tuple(float(v) for v in col) for col in self._sy.c.T]
        self._knots = [float(k) for k in self.knots]
        self.tau_min, self.tau_max = 0.0, float(self.knots[-1])
        if not closed:
            self.tau_min, self.tau_max = 0.0, float(self.knots[-1])
        self._check_regular(np.linspace(0.0, self.tau_max, 20 * len(pts) + 1), "WaypointPath")

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        t = np.mod(tau, self.tau_max) if self.closed else tau
        d = np.zeros((5, 2) + tau.shape)
        for k in range(4):
            d[k, 0] = self._sx(t, k)
            d[k, 1] = self._sy(t, k)
        return d

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        # The spline's own piecewise coefficients, evaluated with plain math (scipy's
        # per-call overhead is ~10x the arithmetic). Outside the knots the end pieces
        # extrapolate, as CubicSpline does.
        if self.closed:
            tau = tau % self.tau_max
        knots = self._knots
        i = min(max(bisect.bisect_right(knots, tau) - 1, 0), len(knots) - 2)
        h = tau - knots[i]
        out = []
        for coeffs in (self._cxs[i], self._cys[i]):
            a, b, c, d = coeffs            # p = a h^3 + b h^2 + c h + d
            out.append((((a * h + b) * h + c) * h + d,
                        (3.0 * a * h + 2.0 * b) * h + c,
                        6.0 * a * h + 2.0 * b,
                        6.0 * a))
        (x0, x1, x2, x3), (y0, y1, y2, y3) = out
        return (x0, y0, x1, y1, x2, y2, x3, y3, 0.0, 0.0)


class OffsetPath(Path):
    """A baseline shifted by a constant offset in its own Frenet frame (6.1), (6.16).

    ``p_i(tau) = p_0(tau) + R(psi_0(tau)) [along_m, lateral_m]``, with ``lateral_m`` > 0 to
    the right of the direction of travel in NED (toward +y when the baseline heads +x).

    Derivatives up to order 3 are exact (they use the baseline's up to order 4); the 4th is
    a central difference of the 3rd.
    """

    def __init__(self, baseline: Path, lateral_m: float = 0.0, along_m: float = 0.0):
        self.base = baseline
        self.lx = _finite("along_m", along_m)
        self.ly = _finite("lateral_m", lateral_m)
        self.tau_min, self.tau_max = baseline.tau_min, baseline.tau_max

    def _upto3(self, tau):
        d = self.base.derivatives(tau)
        x1, y1, x2, y2, x3, y3, x4, y4 = d[1, 0], d[1, 1], d[2, 0], d[2, 1], d[3, 0], d[3, 1], d[4, 0], d[4, 1]
        _, p1, p2, p3 = _heading_rates(x1, y1, x2, y2, x3, y3, x4, y4)  # psi', psi'', psi'''
        psi = np.arctan2(y1, x1)
        c, s = np.cos(psi), np.sin(psi)
        ox = c * self.lx - s * self.ly                # R(psi) l
        oy = s * self.lx + c * self.ly
        sx, sy = -oy, ox                              # S R(psi) l (rotated by +90 deg)
        out = np.empty((5, 2) + np.shape(tau))
        out[0, 0], out[0, 1] = d[0, 0] + ox, d[0, 1] + oy
        out[1, 0], out[1, 1] = x1 + p1 * sx, y1 + p1 * sy
        out[2, 0] = x2 + p2 * sx - p1**2 * ox
        out[2, 1] = y2 + p2 * sy - p1**2 * oy
        out[3, 0] = x3 + (p3 - p1**3) * sx - 3 * p1 * p2 * ox
        out[3, 1] = y3 + (p3 - p1**3) * sy - 3 * p1 * p2 * oy
        return out

    def derivatives(self, tau):
        tau = np.asarray(tau, dtype=float)
        out = self._upto3(tau)
        h = 1e-4
        out[4] = (self._upto3(tau + h)[3] - self._upto3(tau - h)[3]) / (2 * h)
        return out

    def scalar_derivatives(self, tau: float) -> tuple[float, ...]:
        out = self.derivatives(np.asarray(float(tau)))
        return tuple(float(out[k, j]) for k in range(5) for j in range(2))

    def _point_scalar(self, tau: float) -> PathPoint:
        # point() needs orders up to 3 only: skip the 4th-order difference.
        out = self._upto3(np.asarray(float(tau)))
        x, y, x1, y1, x2, y2, x3, y3 = (float(out[k, j]) for k in range(4) for j in range(2))
        return _point_from(tau, x, y, x1, y1, x2, y2, x3, y3)
