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
