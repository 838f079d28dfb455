"""Formation geometry: offset paths (6.1, 6.16), patterns, changes, rotation and scaling
(6.21-6.23, 6.54), and paths that move in time."""
import math

import numpy as np
import pytest

from autopilot.paths import (PIPELINE_TABLE_6_2, Circle, OffsetPath, PolynomialPath,
                             Sinusoid, StraightLine)
from autopilot.formation import (Formation, FormationPath, MovingFormationPath, Offset,
                             PatternChange, Piecewise, Wave, circle, in_line, smoothstep,
                             smoothstep_jet, triangle)

PIPE = PolynomialPath(*PIPELINE_TABLE_6_2, tau_range=(0.0, 300.0))


def derivs(p, tau):
    return np.array(p.scalar_derivatives(tau)).reshape(5, 2)


def numeric_check(p, tau, h=1e-4):
    """max |d/dtau of order k (central difference) - order k+1|, k = 0..2"""
    d = derivs(p, tau)
    out = []
    for k in range(3):
        num = (derivs(p, tau + h)[k] - derivs(p, tau - h)[k]) / (2 * h)
        out.append(float(np.max(np.abs(num - d[k + 1]))))
    return out


def test_constant_offset_matches_offset_path_and_the_curvature_factor_6_3():
    fp = FormationPath(PIPE, Offset(-5.0, 7.0))
    op = OffsetPath(PIPE, lateral_m=7.0, along_m=-5.0)
    for tau in (2.0, 37.0, 120.0):
        assert np.allclose(derivs(fp, tau)[:4], derivs(op, tau)[:4], atol=1e-9)
        assert np.allclose(fp.derivatives(np.array([tau]))[:, :, 0], derivs(fp, tau), atol=1e-6)
    # a purely lateral offset dy stretches the path by 1 - dy c_c (6.3; lateral > 0 to the right)
    c = Circle(center_m=(0.0, 0.0), radius_m=20.0, direction=1)   # centre on the right
    for dy in (-7.0, 5.0):
        p = FormationPath(c, Offset(0.0, dy))
        assert p.point(0.3).ubar == pytest.approx(20.0 * (1 - dy / 20.0))
        x, y = p.scalar_derivatives(0.3)[:2]
        assert math.hypot(x, y) == pytest.approx(20.0 - dy)


def test_tau_dependent_offsets_of_6_51_and_their_derivatives():
    base = StraightLine()
    l2 = Offset(3.0, 8.0, (), (Wave(3.0, 0.5, 0.0),))
    l3 = Offset(3.0, -8.0, (), (Wave(3.0, 0.5, -math.pi / 2),))
    p2, p3 = FormationPath(base, l2), FormationPath(base, l3)
    for tau in (0.0, 1.3, 7.0):
        x2, y2 = p2.scalar_derivatives(tau)[:2]
        x3, y3 = p3.scalar_derivatives(tau)[:2]
        assert (x2, y2) == pytest.approx((tau + 3.0, 3 * math.cos(0.5 * tau) + 8))
        assert (x3, y3) == pytest.approx((tau + 3.0, 3 * math.sin(0.5 * tau) - 8))
        assert max(numeric_check(p2, tau)) < 1e-6
    # with a curved baseline, rotation and unequal scaling as well
    p = FormationPath(Sinusoid(10.0, 0.1, 0.0), l2, theta_rad=0.3, scale=(0.7, 1.3))
    assert max(numeric_check(p, 1.7)) < 1e-6


def test_rotation_and_scaling_in_the_formation_frame_6_22_6_23():
    th, s1, s2 = 0.4, 0.5, 2.0
    l = np.array([3.0, 8.0])
    p = FormationPath(StraightLine(start_m=(1.0, 2.0), heading_rad=0.7), Offset(*l), th, (s1, s2))
    R6_22 = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    Rpsi = np.array([[math.cos(0.7), -math.sin(0.7)], [math.sin(0.7), math.cos(0.7)]])
    want = np.array([1.0, 2.0]) + Rpsi @ R6_22 @ np.diag([s1, s2]) @ l
    assert p.scalar_derivatives(0.0)[:2] == pytest.approx(tuple(want))
    with pytest.raises(ValueError, match="scale: expected factors > 0"):
        FormationPath(StraightLine(), Offset(), scale=(1.0, 0.0))


def test_patterns():
    ids = [4, 5, 6, 7, 8]
    il = in_line(ids, 7.0)
    assert [(o.along_m, o.lateral_m) for o in il.values()] == \
        [(0, 0), (0, 7), (0, -7), (0, 14), (0, -14)]
    tr = triangle([1, 2, 3], 7.0, 5.0)          # the pipeline triangle of sec. 6.3.1.2
    assert [(o.along_m, o.lateral_m) for o in tr.values()] == [(0, 0), (-5, 7), (-5, -7)]
    ci = circle(list(range(1, 11)), 10.0)        # (6.53)
    for i, o in ci.items():
        a = 2 * math.pi * (i - 1) / 10
        assert (o.along_m, o.lateral_m) == pytest.approx((10 * math.sin(a), 10 * math.cos(a)))


def test_scheduled_change_blends_smoothly_and_completes():
    ids = [1, 2, 3]
    f = Formation(StraightLine(), triangle(ids, 7.0, 5.0),
                  (PatternChange(100.0, 40.0, in_line(ids, 7.0)),
                   PatternChange(200.0, 40.0, triangle(ids, 7.0, 5.0))))
    assert f.offset(2, 99.0).along_m == -5.0
    assert f.offset(2, 120.0).along_m == pytest.approx(-2.5)    # half way
    assert f.offset(2, 140.0).along_m == 0.0 and f.offset(2, 199.0).along_m == 0.0
    assert f.offset(2, 240.0).along_m == -5.0
    assert f.changing(110.0) and not f.changing(150.0)
    # C2 blend: zero rate and acceleration at both ends
    for s in (0.0, 1.0):
        b = smoothstep_jet(s - 1e-12 if s else s + 1e-12, 40.0)
        assert abs(b[1]) < 1e-9 and abs(b[2]) < 1e-9
    assert smoothstep(0.5) == 0.5
    with pytest.raises(ValueError, match=r"starts at 110 s, before changes\[0\] ends at 140 s"):
        Formation(StraightLine(), triangle(ids, 7.0, 5.0),
                  (PatternChange(100.0, 40.0, in_line(ids, 7.0)),
                   PatternChange(110.0, 5.0, in_line(ids, 5.0))))
    with pytest.raises(ValueError, match=r"vehicles \[9\] are not in the formation"):
        Formation(StraightLine(), triangle(ids, 7.0, 5.0),
                  (PatternChange(10.0, 1.0, {9: Offset()}),))


def test_shrinking_circle_6_54_reaches_0_3_at_1000_s():
    base = Sinusoid(10.0, 0.1, 0.0, 5 * math.pi)
    ids = list(range(1, 11))
    sc = Piecewise(((0.0, 1.0), (600.0, 1.0), (1000.0, 0.3)))
    f = Formation(base, circle(ids, 10.0), (), sc, sc)
    for t, want in ((0.0, 10.0), (600.0, 10.0), (800.0, 6.5), (1000.0, 3.0), (1200.0, 3.0)):
        for vid in ids:
            assert f.radius(vid, t, 12.0) == pytest.approx(want)


def test_moving_path_carries_the_formation_rate_through_tau():
    ids = [1, 2, 3, 4]
    f = Formation(Sinusoid(10.0, 0.1, 0.0, 5 * math.pi), triangle(ids, 7.0, 5.0),
                  (PatternChange(10.0, 20.0, in_line(ids, 7.0)),),
                  Piecewise(((0.0, 1.0), (5.0, 1.0), (40.0, 0.3))),
                  Piecewise(((0.0, 1.0), (5.0, 1.0), (40.0, 0.5))),
                  Piecewise(((0.0, 0.0), (8.0, 0.0), (30.0, 0.4))))
    rate, t, tau = 0.8, 15.0, 3.0
    mp = f.path(2, t, tau, rate)
    assert isinstance(mp, MovingFormationPath)
    frozen = f.path(2, t)
    assert not isinstance(frozen, MovingFormationPath)
    # same point now; velocity = frozen tau-derivative + (d slot / dt) / rate
    assert mp.scalar_derivatives(tau)[:2] == pytest.approx(frozen.scalar_derivatives(tau)[:2])
    h = 1e-5
    slot_dot = (np.array(f.slot(2, t + h, tau)) - np.array(f.slot(2, t - h, tau))) / (2 * h)
    want = np.array(frozen.scalar_derivatives(tau)[2:4]) + slot_dot / rate
    assert np.allclose(mp.scalar_derivatives(tau)[2:4], want, atol=1e-6)
    assert max(numeric_check(mp, tau, h=1e-5)) < 1e-6
    # outside changes the path is the cached frozen one
    assert f.path(2, 50.0, tau, rate) is f.path(2, 50.0)


def test_offsets_beyond_the_radius_of_curvature_are_not_regular():
    c = Circle(radius_m=5.0, direction=1)           # centre on the right
    FormationPath(c, Offset(0.0, 4.0)).check(0.0, 6.0)
    with pytest.raises(ValueError, match="not regular"):
        FormationPath(c, Offset(0.0, 6.0)).check(0.0, 6.0)
    sin = Sinusoid(10.0, 0.1, 0.0)                  # curvature up to 0.1 1/m
    with pytest.raises(ValueError, match="not regular"):
        FormationPath(sin, Offset(0.0, 12.0)).check(0.0, 80.0)
    f = Formation(sin, {1: Offset(), 2: Offset(0.0, -12.0)})
    with pytest.raises(ValueError, match="vehicle 2's path at t = 0 s"):
        f.check_regular(0.0, 80.0)
    FormationPath(sin, Offset(0.0, 9.0)).check(0.0, 80.0)
