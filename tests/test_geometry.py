"""Known answers for models, path geometry and guidance (closed forms and finite differences)."""
import math

import numpy as np
import pytest

from autopilot import guidance, models, paths
from autopilot.transition import transition_factor


# --- models -------------------------------------------------------------------------
def test_sirene_lumped_coefficients_table_5_1():
    m = models.SIRENE
    assert (m.m_u, m.m_v, m.m_r, m.m_uv) == (4290.0, 4310.0, 2695.0, -20.0)
    assert m.d_u(1.5) == pytest.approx(360.0 + 805.0 * 1.5)
    assert m.mass_ratio == pytest.approx(4290.0 / 4310.0)
    m.check_stern_dominant()  # barely, but it is


def test_infante_is_stern_dominant_and_documents_dropped_terms():
    m = models.INFANTE
    assert m.m_u == pytest.approx(2376.5) and m.m_v == pytest.approx(3949.5)
    assert m.mass_ratio == pytest.approx(0.6017, abs=1e-4)
    assert "N_v" in m.notes and "Y_r" in m.notes


def test_bow_dominant_model_is_refused_with_masses_named():
    bad = models.SIRENE.with_changes(X_udot=-400.0, name="bow")
    with pytest.raises(models.NotSternDominantError, match=r"m_u/m_v = 4400/4310"):
        bad.check_stern_dominant()


@pytest.mark.parametrize("field,value,msg", [
    ("mass_kg", -1.0, "mass_kg: expected a finite value > 0"),
    ("X_u", 5.0, "X_u: expected a value <= 0"),
    ("Y_vv", float("nan"), "Y_vv: expected a finite value"),
])
def test_auv_params_validation_names_field(field, value, msg):
    with pytest.raises(ValueError, match=msg):
        models.SIRENE.with_changes(**{field: value})


def test_unicycle_wheels_roundtrip():
    m = models.UNICYCLE_CH4
    wr, wl = m.wheel_speeds(1.0, 0.5)
    R, L = m.wheel_radius_m, m.axle_half_length_m
    assert R / 2 * (wr + wl) == pytest.approx(1.0)
    assert R / (2 * L) * (wr - wl) == pytest.approx(0.5)


def test_nu_dot_balances_damping_at_steady_surge():
    m = models.SIRENE
    u = 1.5
    tau_u = m.d_u(u) * u
    udot, vdot, rdot = m.nu_dot(u, 0.0, 0.0, tau_u, 0.0, 0.0)
    assert (udot, vdot, rdot) == (pytest.approx(0.0), 0.0, 0.0)


def test_unknown_preset_lists_known():
    with pytest.raises(ValueError, match=r"unknown vehicle model 'remus'.*sirene"):
        models.preset("remus")


# --- paths ----------------------------------------------------------------------------
def _fd_check(path, taus, h=1e-4):
    """Derivatives of order 1..3 against central differences of the order below."""
    d = path.derivatives(taus)
    dp, dm = path.derivatives(taus + h), path.derivatives(taus - h)
    for k in range(1, 4):
        fd = (dp[k - 1] - dm[k - 1]) / (2 * h)
        assert np.max(np.abs(fd - d[k])) < 1e-5 * max(1.0, np.max(np.abs(d[k])))


def test_circle_curvature_is_one_over_radius():
    for direction in (1, -1):
        c = paths.Circle(center_m=(3.0, -2.0), radius_m=7.5, phase_rad=0.3, direction=direction)
        p = c.point(np.linspace(0, 6, 13))
        np.testing.assert_allclose(p.cc, direction / 7.5, rtol=1e-12)
        np.testing.assert_allclose(p.gc, 0.0, atol=1e-12)
        np.testing.assert_allclose(p.ubar, 7.5)
        np.testing.assert_allclose(np.hypot(p.x - 3.0, p.y + 2.0), 7.5)
        _fd_check(c, np.linspace(0, 6, 13))


def test_line_is_straight():
    ln = paths.StraightLine((1.0, 2.0), heading_rad=0.7, ubar_m=0.8)
    p = ln.point(np.array([0.0, 10.0]))
    np.testing.assert_allclose(p.cc, 0.0)
    np.testing.assert_allclose(p.psi, 0.7)
    assert ln.arc_length(0.0, 10.0) == pytest.approx(8.0)


def test_sinusoid_curvature_closed_form():
    s = paths.Sinusoid()
    A, w = 6.0, 0.04 * math.pi
    tau = np.linspace(0, 60, 61)
    yp, ypp = -A * w * np.sin(w * tau), -A * w**2 * np.cos(w * tau)
    cc = ypp / (1 + yp**2) ** 1.5
    p = s.point(tau)
    np.testing.assert_allclose(p.cc, cc, atol=1e-12)
    np.testing.assert_allclose(p.y[0], 0.0)  # y(0) = -6 + 6
    _fd_check(s, tau)
    # gc = dcc/ds against a finite difference of cc in arc length
    h = 1e-4
    fd = (s.point(tau + h).cc - s.point(tau - h).cc) / (2 * h) / p.ubar
    np.testing.assert_allclose(p.gc, fd, atol=1e-7)


def test_s_path_table_5_2_derivatives_and_regular():
    sp = paths.PolynomialPath(*paths.S_PATH_TABLE_5_2, tau_range=(0.0, 150.0))
    _fd_check(sp, np.linspace(1, 149, 30))
    assert sp.point(0.0).ubar == pytest.approx(math.hypot(0.87, 0.5))


def test_polynomial_path_that_stops_is_refused():
    with pytest.raises(ValueError, match="not regular"):
        paths.PolynomialPath((0.0, 1.0, -0.5), (0.0, 0.0, 0.0), tau_range=(0.0, 3.0))


def test_waypoints_pass_through_points_and_are_c2():
    pts = [(0, 0), (20, 5), (40, -5), (60, 10), (70, 30)]
    w = paths.WaypointPath(pts)
    np.testing.assert_allclose(w.position(w.knots).T, np.array(pts, float), atol=1e-9)
    for k in w.knots[1:-1]:
        left, right = w.derivatives(k - 1e-9), w.derivatives(k + 1e-9)
        np.testing.assert_allclose(left[2], right[2], atol=1e-6)  # C2 at every knot


@pytest.mark.parametrize("pts,msg", [
    ([(0, 0), (0, 0), (5, 5)], "points 0 and 1 repeat"),
    ([(1, 1)], "at least 2 points"),
    ([(0, 0), (float("nan"), 1)], "finite"),
])
def test_degenerate_waypoints_refused(pts, msg):
    with pytest.raises(ValueError, match=msg):
        paths.WaypointPath(pts)


def test_offset_of_circle_is_concentric_circle():
    base = paths.Circle(radius_m=20.0, direction=1)
    # heading increases (turning to starboard), so +lateral (starboard) is toward the centre
    off = paths.OffsetPath(base, lateral_m=5.0)
    p = off.point(np.linspace(0, 6, 25))
    np.testing.assert_allclose(np.hypot(p.x, p.y), 15.0, atol=1e-9)
    np.testing.assert_allclose(p.cc, 1 / 15.0, rtol=1e-7)
    _fd_check(off, np.linspace(0.1, 6, 25))


def test_offset_path_rates_6_1():
    """Along-path rates of parallel paths differ by (1 - dy c_c0) (6.1), here for a circle."""
    base = paths.Circle(radius_m=10.0)
    off = paths.OffsetPath(base, lateral_m=-3.0)   # to port: outside
    assert off.point(1.0).ubar / base.point(1.0).ubar == pytest.approx(1 + 3.0 / 10.0)


def test_project_finds_nearest_point():
    s = paths.Sinusoid()
    tau = s.project(30.0, 3.0, tau_guess=25.0)
    x, y = s.position(tau)
    d1 = s.derivatives(tau)[1]
    assert (x - 30.0) * d1[0] + (y - 3.0) * d1[1] == pytest.approx(0.0, abs=1e-9)


# --- guidance ------------------------------------------------------------------------
def test_approach_angle_bounds_and_derivative():
    rng = np.random.default_rng(3)
    for _ in range(50):
        ye, yed, dirn = rng.normal(0, 10), rng.normal(), rng.choice([-1.0, 1.0])
        d, dd = guidance.approach_angle(ye, yed, dirn, math.pi / 2, 0.1)
        assert abs(d) < math.pi / 2
        h = 1e-6
        fd = (guidance.approach_angle(ye + h * yed, 0, dirn, math.pi / 2, 0.1)[0]
              - guidance.approach_angle(ye - h * yed, 0, dirn, math.pi / 2, 0.1)[0]) / (2 * h)
        assert dd == pytest.approx(fd, abs=1e-7)
        assert math.copysign(1, d) == -math.copysign(1, ye) * dirn


def test_los_lookahead_range_and_angle_derivative():
    L = 4.0
    assert guidance.los_lookahead(0.0, 0.0, 1.0, L, 0.1)[0] == pytest.approx(2 * L)
    D, _ = guidance.los_lookahead(1e3, 0.0, 1.0, L, 0.1)
    assert L <= D < 2 * L and D == pytest.approx(L, abs=1e-6)
    ye, yed, D, Dd = 3.0, -0.4, 6.0, 0.2
    h = 1e-6
    psi, psid = guidance.los_angle(ye, yed, D, Dd)
    fd = (guidance.los_angle(ye + h * yed, 0, D + h * Dd, 0)[0]
          - guidance.los_angle(ye - h * yed, 0, D - h * Dd, 0)[0]) / (2 * h)
    assert psid == pytest.approx(fd, abs=1e-8)
    assert psi == pytest.approx(math.atan(-ye / D))


def test_transition_factor_ends_and_continuity():
    vt1, vt2 = 0.5, 1.5
    assert transition_factor(0.3, vt1, vt2) == (0.0, 0.0)
    assert transition_factor(1.7, vt1, vt2) == (1.0, 0.0)
    assert transition_factor(1.0, vt1, vt2)[0] == pytest.approx(0.5)
    vs = np.linspace(0.0, 2.0, 20001)
    f = np.array([transition_factor(v, vt1, vt2)[0] for v in vs])
    assert np.all(np.diff(f) >= 0) and np.max(np.abs(np.diff(f))) < 0.02


@pytest.mark.parametrize("path", [
    paths.StraightLine((1.0, -2.0), 0.4, 1.3),
    paths.Circle((2.0, 3.0), 8.0, 0.2, -1),
    paths.Sinusoid(),
    paths.PolynomialPath(*paths.S_PATH_TABLE_5_2, tau_range=(0.0, 150.0)),
    paths.WaypointPath([(0, 0), (20, 5), (40, -5)]),
    paths.OffsetPath(paths.Sinusoid(), lateral_m=4.0),
])
def test_scalar_fast_path_matches_array_path(path):
    """point(float) uses plain math; it must agree with the numpy evaluation."""
    taus = np.array([0.5, 7.0, 23.0])
    arr = path.point(taus)
    for i, tau in enumerate(taus):
        sc = path.point(float(tau))
        for name in ("x", "y", "psi", "ubar", "wbar", "cc", "gc", "ubar_p", "wbar_p"):
            assert getattr(sc, name) == pytest.approx(float(getattr(arr, name)[i]), rel=1e-9, abs=1e-12), name


@pytest.mark.parametrize("path", [
    paths.StraightLine((1.0, -2.0), 0.4, 1.3),
    paths.Circle((2.0, 3.0), 8.0, 0.2, -1),
    paths.Sinusoid(),
    paths.PolynomialPath(*paths.S_PATH_TABLE_5_2, tau_range=(0.0, 150.0)),
    paths.OffsetPath(paths.Circle(radius_m=20.0), lateral_m=4.0),
])
def test_scalar_derivatives_match_array_derivatives(path):
    for tau in (0.5, 7.0, 23.0):
        d = path.derivatives(np.array(tau))
        expect = [float(d[k, j]) for k in range(5) for j in range(2)]
        np.testing.assert_allclose(path.scalar_derivatives(tau), expect, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("closed", [False, True])
def test_waypoint_scalar_derivatives_match_scipy(closed):
    w = paths.WaypointPath([(0, 0), (20, 5), (40, -5), (60, 10), (70, 30)], closed=closed)
    for tau in (0.0, 3.3, float(w.knots[2]), 55.0, w.tau_max - 1e-3):
        d = w.derivatives(np.array(tau))
        expect = [float(d[k, j]) for k in range(5) for j in range(2)]
        np.testing.assert_allclose(w.scalar_derivatives(tau), expect, rtol=1e-9, atol=1e-9)
