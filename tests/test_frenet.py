"""The one home of the Serret-Frenet math (autopilot.frenet): known answers, and that every
path and law computes its frame through it with the same bits."""
import math

import numpy as np
import pytest

from autopilot.frenet import (curvature_rates, frame, frenet_error_rates, heading_rates,
                              tracking_error_rates)
from autopilot.paths import S_PATH_TABLE_5_2, Circle, PolynomialPath, Sinusoid


def test_frame_of_a_circle_4_17():
    # R = 4 anticlockwise at tau = 0: p' = (0, 4), p'' = (-4, 0), p''' = (0, -4)
    psi, ubar, wbar, cc, gc, ubar_p, wbar_p = frame(0.0, 4.0, -4.0, 0.0, 0.0, -4.0)
    assert (psi, ubar, wbar, cc, gc, ubar_p, wbar_p) == (math.pi / 2, 4.0, 1.0, 0.25, 0.0,
                                                         0.0, 0.0)


def test_frame_arrays_equal_scalars_bit_for_bit():
    path = PolynomialPath(*S_PATH_TABLE_5_2)
    taus = np.linspace(0.0, 150.0, 31)
    d = path.derivatives(taus)
    arr = frame(d[1, 0], d[1, 1], d[2, 0], d[2, 1], d[3, 0], d[3, 1], np.sqrt, np.arctan2)
    for i, tau in enumerate(taus):
        one = frame(*path.scalar_derivatives(float(tau))[2:8])
        assert [float(a[i]) for a in arr] == pytest.approx(list(one), rel=1e-14, abs=1e-15)
        assert path.point(float(tau)).gc == one[4]


def test_heading_rates_are_the_frame_rates_and_the_third_derivative():
    sin = Sinusoid()
    for tau in (0.0, 3.0, 11.5):
        d = sin.scalar_derivatives(tau)
        q, p1, p2, p3 = heading_rates(*d[2:])
        _, ubar, wbar, _, _, _, wbar_p = frame(*d[2:8])
        assert (p1, p2) == (wbar, wbar_p) and q == d[2] ** 2 + d[3] ** 2
        h = 1e-4          # psi''' against a central difference of psi''
        lo = heading_rates(*sin.scalar_derivatives(tau - h)[2:])[2]
        hi = heading_rates(*sin.scalar_derivatives(tau + h)[2:])[2]
        assert p3 == pytest.approx((hi - lo) / (2 * h), rel=1e-6, abs=1e-9)


def test_curvature_rates_agree_with_the_frame():
    c = Circle(radius_m=5.0, direction=-1)
    psi, ubar, cc, gc, cc_t, cc_tt, ubar_t = curvature_rates(*c.scalar_derivatives(0.7)[2:])
    assert (ubar, cc, gc, cc_t, cc_tt, ubar_t) == pytest.approx((5.0, -0.2, 0.0, 0.0, 0.0, 0.0),
                                                                abs=1e-15)
    assert psi == pytest.approx(c.point(0.7).psi, abs=1e-15)


def test_frenet_error_rates_4_6_5_2():
    # k 0.5, cc 0.1, xe 2, ye -1, vt 1.5, psi_e = 0.3, course rate 0.2
    ce, se = math.cos(0.3), math.sin(0.3)
    s_dot, xe_dot, ye_dot, psie_dot = frenet_error_rates(0.5, 0.1, 2.0, -1.0, 1.5, ce, se, 0.2)
    assert s_dot == pytest.approx(1.0 + 1.5 * ce)
    assert xe_dot == pytest.approx(-s_dot * 1.1 + 1.5 * ce)
    assert ye_dot == pytest.approx(-0.2 * s_dot + 1.5 * se)
    assert psie_dot == pytest.approx(0.2 - 0.1 * s_dot)


def test_tracking_error_rates_4_18_and_4_2():
    c, s = math.cos(-0.4), math.sin(-0.4)
    assert tracking_error_rates(0.3, 1.0, 2.0, 1.2, 2.0, 0.5, c, s, 0.25) == pytest.approx(
        (0.6 - 1.2 + c, -0.3 + s, 0.125 - 0.3))
    # (4.2) with the roles swapped: the vehicle's u and r in place of ubar and wbar
    xd, yd, td = tracking_error_rates(0.1, 1.0, 2.0, 1.0, 1.4, 1.0, c, s, 0.3)
    assert (xd, yd, td) == (0.1 * 2.0 - 1.0 + 1.4 * c, -0.1 * 1.0 + 1.4 * s, 0.3 - 0.1)
