"""The vehicle process's hot paths give the bits of the general code they stand in for.

Each fast path of the coordinated SITL's control period (BENCHMARKS.md, session 5) is
compared here with the code it replaces, on the states and values that code sees:

- the truth world's RK4 under a generalized force (:func:`vehicle_sim.plant.rk4_forced`)
  against :func:`vehicle_sim.plant.rk4_step` on :meth:`vehicle_sim.world.SimVehicle.derivative`;
- the telemetry frames packed from the encoders' fields
  (:func:`comms.mavlink_codec.pack_fields`) against the messages' own frames
  (:func:`comms.mavlink_codec.pack_frame`, itself bitwise pymavlink's ``pack``);
- the guard's memory test (``autopilot.guard._all_finite``) against
  :func:`autopilot.guard.finite_tree`;
- the value objects' constructors (:func:`autopilot.frozen.fast_init`) against the
  dataclasses' own;
- the coordination laws' path scale from :meth:`autopilot.paths.Path.ubar_and_rate`
  against the two :class:`autopilot.paths.PathPoint` it read before.

``bench/bench_vehicle_step.py`` checks the whole period the same way: its digests of every
datagram and record sent must not change.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import random

import numpy as np
import pytest

from autopilot.auv_pf import AUVPFMemory
from autopilot.coordination import CoordMemory, path_scale
from autopilot.formation import Formation, Offset, circle, in_line
from autopilot.frozen import fast_init
from autopilot.guard import _all_finite, finite_tree
from autopilot.loop import Mode
from autopilot.models import INFANTE, INFANTE_FULL, SIRENE
from autopilot.paths import Circle, OffsetPath, Sinusoid, StraightLine
from autopilot.types import ControlOutput, Reference, VehicleState
from autopilot.frenet import tracking_error_rates
from autopilot.guidance import approach_angle
from autopilot.models import UNICYCLE_CH4, UNICYCLE_CH6
from autopilot.unicycle import (SurgeLaw, TauLaw, UnicyclePT, UnicyclePTGains, UnicyclePTMemory,
                                UnicyclePF, UnicyclePFGains, UnicyclePFMemory, Variant, _D,
                                _check_dt, _clip, _cos, _hold, _point, _rate_gain, _sin,
                                _sinc, _wrap)
from autopilot.frenet import frenet_error_rates
from comms.mavlink_codec import (STREAMS, LocalGeo, NavOutput, VehicleSnapshot, mavlink,
                                 pack_fields, pack_frame)
from vehicle_sim.plant import rk4_forced, rk4_step
from vehicle_sim.world import ForceCommand, SimVehicle

M = mavlink


def _states(rng, n):
    for _ in range(n):
        yield (rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3), rng.uniform(-20.0, 20.0),
               rng.uniform(-3.0, 3.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0))


@pytest.mark.parametrize("model", [SIRENE, INFANTE, INFANTE_FULL], ids=lambda m: m.name)
def test_rk4_forced_is_rk4_step_on_the_derivative_bitwise(model):
    rng = random.Random(11)
    for k, x in enumerate(_states(rng, 300)):
        cur = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)) if k % 2 else (0.0, 0.0)
        tau = (rng.uniform(-500.0, 500.0), rng.uniform(-50.0, 50.0), rng.uniform(-300.0, 300.0))
        w = SimVehicle(model, x, current_m_s=cur)
        h, nsub = (0.01, 2) if k % 3 else (0.005, 4)
        ref = list(x)
        for _ in range(nsub):
            ref = rk4_step(lambda s: w.derivative(s, tau), ref, h)
        fast = rk4_forced(w._nu_dot, list(x), h, nsub, tau, *cur)
        assert fast == ref, (k, x, tau)
        assert all(type(v) is float for v in fast)


def test_the_world_steps_a_force_command_as_before():
    """SimVehicle.step on a ForceCommand (the fast path) against the general path, on a
    control period of two physics steps and one of an uneven split."""
    rng = random.Random(3)
    for k, x in enumerate(_states(rng, 50)):
        tau = (rng.uniform(-500.0, 500.0), 0.0, rng.uniform(-300.0, 300.0))
        fast = SimVehicle(INFANTE, x, current_m_s=(0.1, -0.2))
        slow = SimVehicle(INFANTE, x, current_m_s=(0.1, -0.2))
        slow._scalar = False            # the general path: rk4_step on derivative
        dt = 0.02 if k % 2 else 0.025
        for _ in range(5):
            fast.step(ForceCommand(*tau), dt)
            slow.step(ForceCommand(*tau), dt)
        assert fast.state == slow.state and fast.t_s == slow.t_s
        assert fast.tau_applied == slow.tau_applied == tau


def _snap(rng, **kw):
    base = dict(time_s=rng.uniform(0, 1e5), unix_time_us=1_700_000_000_000_000,
                custom_mode=31, mode_flags=M.MAV_MODE_FLAG_AUTO_ENABLED, armed=True,
                system_state=M.MAV_STATE_ACTIVE, x_m=rng.uniform(-1e4, 1e4),
                y_m=rng.uniform(-1e4, 1e4), psi_rad=rng.uniform(-7, 7),
                u_m_s=rng.uniform(-2, 2), v_m_s=rng.uniform(-1, 1), r_rad_s=rng.uniform(-1, 1),
                vn_m_s=rng.uniform(-2, 2), ve_m_s=rng.uniform(-2, 2),
                nav=NavOutput(rng.uniform(-5, 5), 0.1, math.pi, rng.uniform(0, 70000), 0.02),
                path_param=rng.uniform(0, 500), side_slip_rad=rng.uniform(-0.3, 0.3),
                coord_error=rng.uniform(-1, 1),
                servo_pwm=tuple(rng.randrange(1100, 1901) for _ in range(3)),
                tau_n=(rng.uniform(-500, 500), 0.0, rng.uniform(-300, 300)),
                neighbour_error=rng.uniform(-1, 1), mission_seq=rng.randrange(5),
                mission_total=5, mission_state=3, mission_mode=1, load_permille=rng.randrange(1000),
                errors_count=(1, 2, 3, 70000), paced_steps=rng.randrange(2**40),
                late_steps=rng.randrange(99))
    base.update(kw)
    return VehicleSnapshot(**base)


def test_telemetry_fields_pack_to_the_messages_frames():
    """Every stream's frames from its fields (the vehicle's telemetry path) are bitwise its
    messages' frames, over ordinary snapshots and the edge cases (NaN, infinities, no
    navigation output, no servos, all-zero payload tails, values out of range)."""
    rng = random.Random(7)
    snaps = [_snap(rng) for _ in range(30)]
    snaps += [_snap(rng, nav=None, servo_pwm=(), armed=False, time_s=0.0, x_m=0.0, y_m=0.0,
                    vn_m_s=0.0, ve_m_s=0.0, r_rad_s=0.0, psi_rad=0.0, tau_n=None,
                    neighbour_error=None, path_param=math.nan),
              _snap(rng, x_m=math.nan, psi_rad=math.inf, servo_pwm=(1100,) * 20,
                    coord_error=-math.inf, neighbour_error=math.nan, errors_comm=10**9,
                    mission_seq=-3, load_permille=5000)]
    geo = LocalGeo(38.7, -9.1)
    n = 0
    for k, snap in enumerate(snaps):
        for spec in STREAMS:
            msgs = spec.encode(snap, geo)
            fields = spec.fields(snap, geo)
            assert [type(m) for m in msgs] == [cls for cls, _ in fields]
            for j, (msg, (cls, args)) in enumerate(zip(msgs, fields)):
                seq, sysid, comp = (k + j) % 256, 1 + k % 250, 1 + j % 2
                assert pack_fields(cls, args, seq, sysid, comp) == \
                    pack_frame(msg, seq, sysid, comp), spec.name
                n += 1
    assert n == len(snaps) * 21 - 4     # 21 frames of 13 streams; 4 fewer NVF in one


def test_the_guards_memory_test_is_finite_tree_bitwise():
    """The guard's per-period test (``_all_finite``) says what ``finite_tree`` says, on the
    laws' memories and on every kind finite_tree walks, finite or not, at every depth."""
    def nest(v, d):
        for _ in range(d):
            v = (v,)
        return v

    bad_values = [math.nan, math.inf, -math.inf, np.float64(math.nan), np.array([1.0, math.nan])]
    cases = [None, 1.0, 3, True, "x", Mode.HOLD, np.array([1, 2]), np.array([1.0, 2.0]),
             (AUVPFMemory(1.0, (0.0, 0.1, 0.2, 0.3)), CoordMemory(0.0), 1.5, 0.5),
             {"a": 1.0, "b": [2.0, (3.0,)]}, [AUVPFMemory(2.0)]]
    for b in bad_values:
        cases += [b, (1.0, b), [0.0, {"k": b}], AUVPFMemory(1.0, (0.0, b, 0.0, 0.0)),
                  (AUVPFMemory(1.0), CoordMemory(b) if isinstance(b, float) else b)]
        cases += [nest(b, d) for d in range(9)]
        cases += [nest(AUVPFMemory(1.0, (0.0, b)), d) for d in range(8)]
    n_bad = 0
    for c in cases:
        bad = finite_tree(c)
        assert _all_finite(c) == (bad is None), (c, bad)
        n_bad += bad is not None
    assert n_bad == 5 * 5 + 5 * 7 + 5 * 5       # nothing is looked at beyond 6 levels


def test_fast_init_builds_the_same_frozen_objects():
    """fast_init keeps a frozen dataclass's constructor: parameters, defaults, a fresh
    default-factory value each time, __post_init__, frozenness, equality, hash, replace."""
    @dataclasses.dataclass(frozen=True, slots=True)
    class Plain:
        a: float
        b: float = 2.0
        c: dict = dataclasses.field(default_factory=dict, compare=False)

    @fast_init
    @dataclasses.dataclass(frozen=True, slots=True)
    class Fast:
        a: float
        b: float = 2.0
        c: dict = dataclasses.field(default_factory=dict, compare=False)

        def __post_init__(self):
            if self.a < 0:
                raise ValueError("a < 0")

    assert [p.name for p in inspect.signature(Fast).parameters.values()] == ["a", "b", "c"]
    x, y = Fast(1.0), Fast(1.0, c={"k": 1})
    assert (x.a, x.b, x.c, y.c) == (1.0, 2.0, {}, {"k": 1})
    assert Fast(1.0).c is not Fast(1.0).c
    assert x == Fast(a=1.0, b=2.0) and hash(x) == hash(Fast(1.0, 2.0))
    assert repr(Fast(1.0, 3.0)) == repr(Plain(1.0, 3.0)).replace("Plain", "Fast")
    assert dataclasses.replace(x, b=5.0) == Fast(1.0, 5.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        x.a = 3.0
    with pytest.raises(ValueError, match="a < 0"):
        Fast(-1.0)
    with pytest.raises(TypeError):
        Fast()
    @dataclasses.dataclass(slots=True)
    class Mutable:
        a: float

    with pytest.raises(TypeError, match="not a frozen dataclass with slots"):
        fast_init(Mutable)
    # the hot value objects kept their constructors
    assert VehicleState(1.0, 2.0, 0.5, 1.0).r == 0.0
    assert Reference(t=1.0, u_d=2.0).tau_d_ddot == 0.0
    out = ControlOutput(1.0, 0.0, 2.0)
    assert math.isnan(out.lyapunov) and out.extras == {} and out.extras is not \
        ControlOutput(1.0, 0.0, 2.0).extras
    assert ControlOutput.__init__.__qualname__ == "ControlOutput.__init__"


def test_path_scale_reads_ubar_and_its_rate_as_point_does():
    """``Path.ubar_and_rate`` is ``point(tau).ubar, .ubar_p`` bitwise on every path kind
    (lines, circles, sinusoids, offset paths, formation paths on a line and on a circle),
    and the coordination laws' ``path_scale`` gives what it gave from the two points."""
    line, ring = StraightLine((1.0, -2.0), 0.3, 1.5), Circle((5.0, 5.0), 40.0)
    paths = [line, ring, Sinusoid(), OffsetPath(ring, lateral_m=3.0, along_m=1.0)]
    for base, pattern in ((line, in_line([1, 2, 3], 8.0)), (ring, circle([1, 2, 3], 6.0)),
                          (ring, {1: Offset(2.0, -4.0), 2: Offset(0.0, 0.0)})):
        f = Formation(base, pattern)
        paths += [f.path(v, 0.0) for v in pattern]
    rng = random.Random(2)
    for p in paths:
        for tau in [0.0, 1.0] + [rng.uniform(0.0, 200.0) for _ in range(40)]:
            pt = p.point(tau)
            assert p.ubar_and_rate(tau) == (pt.ubar, pt.ubar_p), (p, tau)
            for base in (line, ring, p):
                p0 = base.point(tau) if base is not p else pt
                ub0 = float(p0.ubar)
                want = (float(pt.ubar) / ub0,
                        (float(pt.ubar_p) * ub0 - float(pt.ubar) * float(p0.ubar_p)) / (ub0 * ub0),
                        ub0)
                assert path_scale(p, base, tau) == want


# --------------------------------------------------------------------------------------
# UnicyclePT.step: its dual numbers written out, against the dual-number form it replaced
# --------------------------------------------------------------------------------------
def _tanh(a):
    t = math.tanh(a.v)
    return _D(t, (1.0 - t * t) * a.d)


def _sinc_like(a, b):
    return _cos(0.5 * (a + b)) * _sinc(0.5 * (a - b))


def _delta_dual(ye: _D, direction: float, theta_a: float, k_delta: float) -> tuple[_D, _D]:
    """Approach angle ``delta`` (4.8, 4.22) and its slope ``D = d delta/d ye`` as duals.

    The value is :func:`autopilot.guidance.approach_angle`'s; ``delta.d = D ye.d`` and
    ``D.d = (d^2 delta/d ye^2) ye.d``.
    """
    # (4.8), (4.22)
    delta_v, slope = approach_angle(ye.v, 1.0, direction, theta_a, k_delta)
    th = math.tanh(k_delta * ye.v)
    sgn = -1.0 if direction < 0.0 else 1.0
    curv = 2.0 * sgn * theta_a * k_delta * k_delta * th * (1.0 - th * th)  # d2 delta/d ye2
    return _D(delta_v, slope * ye.d), _D(slope, curv * ye.d)


def _pt_step_on_duals(law, state, path, ref, memory, dt):
    """``UnicyclePT.step`` as it was written on :class:`autopilot.unicycle._D` (session 6)."""
    _check_dt(dt)
    g = law.gains
    xr, yr, thr, ub, wb, _cc, _gc, ub_p, wb_p = _point(path, memory.tau)
    u, r = state.u, state.r
    m, inertia = law.model.m_u, law.model.m_r
    tdd = ref.tau_d_dot
    bounded = g.variant is Variant.BOUNDED
    # BOUNDED (ii): the reference rate the kinematic law uses, capped so that the
    # speed it asks along the path, ubar taud_dot_r, is at most u_max
    tdd_r = tdd
    capped = bounded and ub > 0.0 and tdd > g.u_max_m_s / ub
    if capped:
        tdd_r = g.u_max_m_s / ub
    c, s = math.cos(state.psi), math.sin(state.psi)
    dx, dy = xr - state.x, yr - state.y
    # (4.15)
    xe = c * dx + s * dy
    ye = -s * dx + c * dy
    the = _wrap(thr - state.psi)
    cth, sth = math.cos(the), math.sin(the)
    tau_err = memory.tau - ref.tau_d
    delta, _ = approach_angle(ye, 0.0, tdd_r, g.theta_a, g.k_delta)
    phi = xe * ub * cth + ye * ub * sth + (the - delta) * wb / g.gamma + g.k_tau * tau_err
    w = memory.w_tau
    if g.tau_law is TauLaw.STATIC:
        # (4.28)
        tau_dot = tdd_r - g.k_v * math.tanh(phi)
        w_dot = 0.0
    else:
        tau_dot = tdd_r + w
        # (4.38)
        w_dot = -g.lambda_f * (w + g.mu * phi)
    # Duals seeded with the true rates (4.18), measured u and r.
    xe_d, ye_d, th_d = tracking_error_rates(r, xe, ye, u, ub, tau_dot, cth, sth, wb)
    XE = _D(xe, xe_d)
    YE = _D(ye, ye_d)
    TH = _D(the, th_d)
    UB = _D(ub, ub_p * tau_dot)
    WB = _D(wb, wb_p * tau_dot)
    if capped:
        # d/dt (u_max/ubar(tau)) = -(u_max/ubar) ubar' taudot / ubar
        TDD = _D(tdd_r, -tdd_r * ub_p * tau_dot / ub)
    else:
        TDD = _D(tdd, ref.tau_d_ddot)
    DEL, DS = _delta_dual(YE, tdd_r, g.theta_a, g.k_delta)
    CTH, STH = _cos(TH), _sin(TH)
    if g.tau_law is TauLaw.STATIC:
        PHI = (XE * UB * CTH + YE * UB * STH + (TH - DEL) * WB / g.gamma
               + g.k_tau * _D(tau_err, tau_dot - tdd))
        TD = TDD - g.k_v * _tanh(PHI)
    else:
        TD = _D(tau_dot, TDD.d + w_dot)
    CF = 1.0 - DS * XE
    if CF.v < g.c_min:
        CF = _D(g.c_min, 0.0)
    EH = TH - DEL
    B = WB * TDD + g.gamma * YE * UB * TDD * _sinc_like(TH, DEL) + g.k_theta * EH
    AW = (B - DS * UB * TD * STH) / CF
    if g.surge_law is SurgeLaw.LINEAR:
        # (4.31)
        AU = g.k_x * XE + UB * TDD * CTH
    else:
        # (4.32)
        AU = g.k_x * _tanh(XE) + UB * TDD * CTH
    AU = _clip(AU, g.u_min_m_s, g.u_max_m_s)
    AW = _clip(AW, -g.r_max_rad_s, g.r_max_rad_s)
    zu, zw = u - AU.v, r - AW.v
    eh = EH.v
    # (4.23)
    V = 0.5 * (xe * xe + ye * ye + eh * eh / g.gamma + g.k_tau * tau_err * tau_err)
    k3, k4 = g.k3, g.k4
    if bounded:
        # rate-aware gains (module doc, BOUNDED (iii))
        k3, k4 = _rate_gain(k3, m, dt), _rate_gain(k4, inertia, dt)
    # (4.40), with c = 1 - D xe in N (module doc)
    F = m * AU.d + xe - k3 * zu
    N = inertia * AW.d + CF.v * eh / g.gamma - k4 * zw
    if bounded:
        # forces held inside the limits (BOUNDED (i))
        F = _hold(F, u, g.u_min_m_s, g.u_max_m_s, m, k3)
        N = _hold(N, r, -g.r_max_rad_s, g.r_max_rad_s, inertia, k4)
    if g.tau_law is TauLaw.STATIC:
        lyap = V
        w_new = 0.0
    else:
        # (4.34)
        lyap = V + w * w / (2.0 * g.lambda_f * g.mu)
        w_new = (w + g.mu * phi) * math.exp(-g.lambda_f * dt) - g.mu * phi
    tau_new = memory.tau + tau_dot * dt
    out = ControlOutput(
        tau_u=F, tau_v=0.0, tau_r=N, xe=xe, ye=ye, psie=the,
        path_param=tau_new, path_param_ref=ref.tau_d, lyapunov=lyap,
        u_cmd=AU.v, r_cmd=AW.v,
        extras={"V": V, "V_dyn": lyap + 0.5 * (m * zu * zu + inertia * zw * zw),
                "phi_e": phi, "delta": delta, "tau_dot": tau_dot, "w_tau_dot": w_dot,
                "tau_d_dot_r": tdd_r,
                "c": CF.v, "alpha_u_dot": AU.d, "alpha_r_dot": AW.d, "z_u": zu, "z_r": zw},
    )
    return out, UnicyclePTMemory(tau=tau_new, w_tau=w_new)


def _bits(x):
    return float(x).hex()


def _same_bits(out, want):
    """Every field of two ControlOutputs, and every entry of their extras, bit for bit."""
    for f in dataclasses.fields(out):
        a, b = getattr(out, f.name), getattr(want, f.name)
        if f.name == "extras":
            assert a.keys() == b.keys()
            assert [_bits(a[k]) for k in a] == [_bits(b[k]) for k in a], f.name
        else:
            assert _bits(a) == _bits(b), (f.name, a, b)


def _pt_cases():
    rng = random.Random(5)
    paths = [StraightLine((0.0, 0.0), 0.0, 1.0), StraightLine((1.0, -2.0), 0.3, 1.5),
             Circle((5.0, 5.0), 40.0), Sinusoid()]
    gains = []
    for variant in Variant:
        for tau_law in TauLaw:
            for surge in SurgeLaw:
                gains.append(UnicyclePTGains(variant=variant, tau_law=tau_law,
                                             surge_law=surge))
    gains.append(UnicyclePTGains(tau_law=TauLaw.FILTERED, lambda_f=2.0, mu=0.6,
                                 u_min_m_s=-math.inf, u_max_m_s=math.inf,
                                 r_max_rad_s=math.inf))
    gains.append(UnicyclePTGains(k_delta=2.0, c_min=0.9, theta_a=0.3))
    for k in range(1200):
        g = gains[k % len(gains)]
        model = (UNICYCLE_CH4, UNICYCLE_CH6)[k % 2]
        path = paths[(k // 2) % len(paths)]
        tau = rng.uniform(0.0, 60.0)
        p = path.point(tau)
        if k % 7 == 0:      # on the PT point, heading along the path: th_e = delta = 0
            x, y, psi = float(p.x), float(p.y), float(p.psi)
        else:
            x = float(p.x) + rng.uniform(-8.0, 8.0)
            y = float(p.y) + rng.uniform(-8.0, 8.0)
            psi = float(p.psi) + rng.uniform(-3.5, 3.5)
        state = VehicleState(x=x, y=y, psi=psi, u=rng.uniform(-0.5, 2.0),
                             r=rng.uniform(-2.0, 2.0))
        tdd = rng.choice([0.0, 0.02, 0.5, 3.0, -0.4, rng.uniform(-2.0, 2.0)])
        ref = Reference(t=rng.uniform(0.0, 100.0), tau_d=tau + rng.uniform(-5.0, 5.0),
                        tau_d_dot=tdd, tau_d_ddot=rng.choice([0.0, rng.uniform(-1.0, 1.0)]))
        mem = UnicyclePTMemory(tau=tau, w_tau=rng.choice([0.0, rng.uniform(-1.0, 1.0)]))
        yield UnicyclePT(model, g), state, path, ref, mem, rng.choice([0.0, 0.02, 0.1, 0.2])


def test_unicycle_pt_step_is_its_dual_number_form_bitwise():
    """The path-tracking law's written-out duals give every output's bits of the dual
    objects they replaced: all variants, both tau laws, both surge laws, limits on and
    off, capped and negative reference rates, the sinc's series branch (th_e = delta),
    the floor of c, four path kinds, two robots, dt = 0 included."""
    n = series = floored = clipped = 0
    for law, state, path, ref, mem, dt in _pt_cases():
        out, new = law.step(state, path, ref, mem, dt)
        want, want_new = _pt_step_on_duals(law, state, path, ref, mem, dt)
        _same_bits(out, want)
        assert (_bits(new.tau), _bits(new.w_tau)) == (_bits(want_new.tau),
                                                      _bits(want_new.w_tau))
        n += 1
        series += abs(0.5 * (out.psie - out.extras["delta"])) < 1e-4
        floored += out.extras["c"] == law.gains.c_min
        clipped += out.u_cmd in (law.gains.u_min_m_s, law.gains.u_max_m_s)
    assert n == 1200 and series >= 100 and floored >= 10 and clipped >= 100, \
        (series, floored, clipped)


def _pf_step_on_duals(law, state, path, ref, memory, dt):
    """``UnicyclePF.step`` as it was written on :class:`autopilot.unicycle._D` (session 6)."""
    _check_dt(dt)
    g = law.gains
    xf, yf, psf, ub, _wb, cc, gc, _ub_p, _wb_p = _point(path, memory.tau)
    u, r = state.u, state.r
    m, inertia = law.model.m_u, law.model.m_r
    cf, sf = math.cos(psf), math.sin(psf)
    dx, dy = state.x - xf, state.y - yf
    # (4.5)
    xe = cf * dx + sf * dy
    ye = -sf * dx + cf * dy
    pse = _wrap(state.psi - psf)
    cpe, spe = math.cos(pse), math.sin(pse)
    # (4.10), measured u
    sd, _xe_d, ye_d, pse_d = frenet_error_rates(g.k_x, cc, xe, ye, u, cpe, spe, r)
    # Surge: alpha_u = u_d (4.11), F (4.13).
    AU = _clip(_D(ref.u_d, ref.u_d_dot), g.u_min_m_s, g.u_max_m_s)
    zu = u - AU.v
    bounded = g.variant is Variant.BOUNDED
    k3 = _rate_gain(g.k3, m, dt) if bounded else g.k3
    k4 = _rate_gain(g.k4, inertia, dt) if bounded else g.k4
    F = m * AU.d - k3 * zu
    if bounded:
        F = _hold(F, u, g.u_min_m_s, g.u_max_m_s, m, k3)
    # Yaw: alpha_r (4.9) on duals; udot = F/m closes alphadot_r.
    U = _D(u, F / m)
    # (4.6), on duals: xe_dot as printed there; frenet_error_rates' AUV arrangement
    # (5.2) rounds differently, and this one is what the figures were made with
    XE = _D(xe, cc * sd * ye - sd + u * cpe)
    YE = _D(ye, ye_d)
    PSI = _D(pse, pse_d)
    CC = _D(cc, gc * sd)
    SD = U * _cos(PSI) + g.k_x * XE
    YED = -(CC * SD * XE) + U * _sin(PSI)
    DEL, DS = _delta_dual(YE, u, g.theta_a, g.k_delta)
    AR = CC * SD + DS * YED - g.k_theta * (PSI - DEL)
    AR = _clip(AR, -g.r_max_rad_s, g.r_max_rad_s)
    zr = r - AR.v
    eh = pse - DEL.v
    N = inertia * AR.d - eh - k4 * zr
    if bounded:
        N = _hold(N, r, -g.r_max_rad_s, g.r_max_rad_s, inertia, k4)
    # (4.12), V1 + V2
    v1 = 0.5 * eh * eh
    v2 = 0.5 * (xe * xe + ye * ye)
    tau_dot = sd / ub
    tau_new = memory.tau + tau_dot * dt
    out = ControlOutput(
        tau_u=F, tau_v=0.0, tau_r=N, xe=xe, ye=ye, psie=pse,
        path_param=tau_new, path_param_ref=tau_new, lyapunov=v1 + v2,
        u_cmd=AU.v, r_cmd=AR.v,
        extras={"V1": v1, "V2": v2,
                "V_dyn": v1 + v2 + 0.5 * (m * zu * zu + inertia * zr * zr),
                "delta": DEL.v, "s_dot": sd, "tau_dot": tau_dot, "alpha_r_dot": AR.d,
                "z_u": zu, "z_r": zr},
    )
    return out, UnicyclePFMemory(tau=tau_new)


def test_unicycle_pf_step_is_its_dual_number_form_bitwise():
    """The path-following law's written-out duals give every output's bits of the dual
    objects they replaced: both variants, limits on and off, speeds below, inside and
    above the limits (clipped commands), reversing, four path kinds, two robots."""
    rng = random.Random(9)
    paths = [StraightLine((0.0, 0.0), 0.0, 1.0), StraightLine((1.0, -2.0), 0.3, 1.5),
             Circle((5.0, 5.0), 40.0), Sinusoid()]
    gains = [UnicyclePFGains(variant=v) for v in Variant]
    gains.append(UnicyclePFGains(u_min_m_s=-math.inf, u_max_m_s=math.inf, r_max_rad_s=math.inf))
    gains.append(UnicyclePFGains(k_delta=2.0, theta_a=0.3, variant=Variant.THESIS))
    gains.append(UnicyclePFGains(r_max_rad_s=0.3))
    n = clipped_u = clipped_r = 0
    for k in range(1200):
        law = UnicyclePF((UNICYCLE_CH4, UNICYCLE_CH6)[k % 2], gains[k % len(gains)])
        path = paths[(k // 2) % len(paths)]
        tau = rng.uniform(0.0, 60.0)
        p = path.point(tau)
        state = VehicleState(x=float(p.x) + rng.uniform(-8.0, 8.0),
                             y=float(p.y) + rng.uniform(-8.0, 8.0),
                             psi=float(p.psi) + rng.uniform(-3.5, 3.5),
                             u=rng.choice([rng.uniform(-0.5, 2.0), 0.0, -0.2]),
                             r=rng.uniform(-6.0, 6.0))
        ref = Reference(t=rng.uniform(0.0, 100.0), u_d=rng.choice([0.5, 1.0, 2.0, -0.1]),
                        u_d_dot=rng.choice([0.0, rng.uniform(-0.5, 0.5)]))
        mem = UnicyclePFMemory(tau=tau)
        dt = rng.choice([0.0, 0.02, 0.1])
        out, new = law.step(state, path, ref, mem, dt)
        want, want_new = _pf_step_on_duals(law, state, path, ref, mem, dt)
        _same_bits(out, want)
        assert _bits(new.tau) == _bits(want_new.tau)
        n += 1
        clipped_u += out.u_cmd in (law.gains.u_min_m_s, law.gains.u_max_m_s)
        clipped_r += abs(out.r_cmd) == law.gains.r_max_rad_s
    assert n == 1200 and clipped_u >= 100 and clipped_r >= 100, (clipped_u, clipped_r)
