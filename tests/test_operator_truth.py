"""What the operator sees is true (issue 12): one test per finding.

The fleet-run tests share one real ``fleet run`` of the pipeline (three SITL processes
over MAVLink and zenoh, 12 s at speed-up 10, about 5 s of CPU) and one ``fleet sim`` of
the same mission; every process is stopped by the supervisor on every exit path and the
subprocess itself is killed by the fixture if it outlives its deadline.
"""
from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from autopilot.allocation import default_table  # noqa: E402
from autopilot.loop import Mode  # noqa: E402
from fleet import report  # noqa: E402
from fleet.fleet_status import format_status, status_rows  # noqa: E402
from fleet.supervisor import servo_forces  # noqa: E402
from vehicle_sim.mission import load_mission  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PIPELINE = ROOT / "examples" / "fleet_pipeline.toml"
DURATION = 12.0


def _fleet(*args, cwd=None, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "fleet", *args], cwd=cwd or ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


def _rows(path: Path) -> dict[tuple[float, int], dict]:
    with open(path / "telemetry.csv", newline="") as fh:
        return {(round(float(r["t"]), 3), int(r["id"])): r for r in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    base = tmp_path_factory.mktemp("pipeline")
    run_dir, sim_dir = base / "run", base / "sim"
    rc, out, err = _fleet("run", str(PIPELINE), "--speedup", "10", "--duration", str(DURATION),
                          "--base-port", "auto", "--no-plots", "--quiet", "--out", str(run_dir))
    assert rc == 0, err
    rc2, _, err2 = _fleet("sim", str(PIPELINE), "--duration", str(DURATION), "--no-plots",
                          "--quiet", "--out", str(sim_dir))
    assert rc2 == 0, err2
    return types.SimpleNamespace(run=run_dir, sim=sim_dir, out=out, err=err,
                                 run_rows=_rows(run_dir), sim_rows=_rows(sim_dir))


# ---------------------------------------------------------------- 1. invented forces
def test_1_run_forces_are_the_laws_forces_not_decoded_zero_pwm(pipeline):
    """PWM 0 (no thrusters) decoded as (0 - 1500)/400 of the reverse limit gave
    tau_u = -97,923.88 N; the forces are the law's command (TAU_* on the wire), within a
    stated bound of fleet sim's from t = 5 s (the run's vehicles start a few control
    periods apart on a loaded machine)."""
    run, sim = pipeline.run_rows, pipeline.sim_rows
    keys = [k for k in run if k in sim and k[0] >= 5.0]
    assert len(keys) > 100
    for col, rel, absb in (("tau_u", 0.15, 20.0), ("tau_r", 0.5, 20.0)):
        peak = max(abs(float(sim[k][col])) for k in keys)
        worst = max(abs(float(run[k][col]) - float(sim[k][col])) for k in keys)
        assert worst <= rel * peak + absb, (col, worst, peak)
    # underactuated: no sway force, exactly as in fleet sim
    assert all(float(run[k]["tau_v"]) == 0.0 for k in keys)
    assert max(abs(float(r["tau_u"])) for r in run.values()) < 2000.0
    # no thrusters: nothing saturates (fleet sim's 0.0, not "-")
    s = json.loads((pipeline.run / "summary.json").read_text())
    assert all(v["saturation_time_s"] == 0.0 for v in s["vehicles"].values())
    assert all(v["peak_tau_u_n"] < 2000.0 for v in s["vehicles"].values())


#: Every numeric column both runners write, and the bound (same units) on |run - sim| over
#: the 12 s (angles wrapped). Measured on a loaded 2-core machine: x 0.19, y 0.26, ye 0.28,
#: formation_error 0.28, path_param 0.037, coord_error 0.014 m over the whole run; from
#: t = 5 s psi 0.014, psie 0.003, beta 0.017 rad, r 0.005 rad/s, u 0.019, v 0.002, u_cmd
#: 0.012 m/s (the first seconds differ more: the vehicles start a few control periods
#: apart across processes, and the AUVs turn at up to 1.5 rad/s then). Session 5, 13 runs
#: on a quiet machine and one CI run: the worst |run - sim| of ye, formation_error and
#: dist_target (they move together) is at the last row, t = 12 s, 0.07 to 0.87 m, and
#: 1.18 m once in CI, while ye still changes at ~1.6 m/s in the transient (the runs'
#: separate processes and zenoh records against the in-process ideal channel); the
#: pre-session tree gave 0.41 to 0.54 m in 3 runs. Their bound is 1.5 m.
_BOUNDS_ALL = {"x": 1.0, "y": 1.0, "xe": 0.3, "ye": 1.5, "path_param": 0.3,
               "path_param_ref": 0.3, "formation_error": 1.5, "dist_target": 1.5,
               "coord_error": 0.3, "tau_v": 0.0, "saturated": 0.0}
_BOUNDS_AFTER_5S = {"psi": 0.1, "psie": 0.1, "beta": 0.1, "r": 0.05, "u": 0.1, "v": 0.05,
                    "u_cmd": 0.1}


def test_1_every_column_of_run_against_sim(pipeline):
    run, sim = pipeline.run_rows, pipeline.sim_rows
    common = set(next(iter(run.values()))) & set(next(iter(sim.values())))
    checked = set(_BOUNDS_ALL) | set(_BOUNDS_AFTER_5S) | {"tau_u", "tau_r"}
    assert common - {"t", "id", "mode"} <= checked, common - checked    # none unbounded
    keys = [k for k in run if k in sim]
    assert len(keys) >= 3 * 120
    for col, bound, t_from in ([(c, b, 0.0) for c, b in _BOUNDS_ALL.items()]
                               + [(c, b, 5.0) for c, b in _BOUNDS_AFTER_5S.items()]):
        worst = 0.0
        for k in keys:
            if k[0] < t_from:
                continue
            d = float(run[k][col]) - float(sim[k][col])
            if col in ("psi", "psie"):
                d = (d + math.pi) % (2 * math.pi) - math.pi
            assert math.isfinite(d), (col, k)
            worst = max(worst, abs(d))
        assert worst <= bound, (col, worst, bound)
    for k in keys:
        assert run[k]["mode"] == sim[k]["mode"] == "COORDINATED", k


def test_1_pwm_zero_is_no_output():
    """The decoder never turns PWM 0 into a force; 1500 is zero force, 1900 a limit."""
    model = load_mission(ROOT / "examples" / "auv_pf_case1.toml").vehicles[0].model
    table = default_table(model)
    grid, u = np.array([0.0, 1.0]), np.zeros(2)
    assert servo_forces(table, [(0.0, (0,) * 16)], 0.0, u, grid) == (None,) * 4
    n = table.n
    rows = [(0.0, (1500,) * n + (0,) * (16 - n)), (1.0, (1900,) + (1500,) * (n - 1)
                                                   + (0,) * (16 - n))]
    tu, tv, tr, sat = servo_forces(table, rows, 0.0, u, grid)
    assert (tu[0], tv[0], tr[0]) == (0.0, 0.0, 0.0)
    assert list(sat) == [0.0, 1.0]


# ---------------------------------------------------------------- 2. coord err
class _V:
    def __init__(self, mode, named):
        self.custom_mode = mode
        self.named = named
        self.armed = True
        self.state = types.SimpleNamespace(value="ok")
        self.sim_time_s = 1.0

    def get(self, name):
        return None

    def link_quality(self):
        return 1.0

    def last_heard_ago_s(self, now):
        return 0.1


def test_2_status_columns_have_one_meaning_each():
    """fleet status showed COORD_ERR (0 for PF) under "coord err", fleet run tau_i - mean
    tau: now coord_error is tau_i - mean tau of the coordinated vehicles everywhere, and
    the vehicle's own view is its NBR_ERR (neighbour_error)."""
    c = Mode.COORDINATED.value
    vs = {1: _V(c, {"PATH_TAU": 10.0, "COORD_ERR": 0.0, "NBR_ERR": -2.0}),
          2: _V(c, {"PATH_TAU": 12.0, "COORD_ERR": 0.0, "NBR_ERR": 1.0}),
          3: _V(c, {"PATH_TAU": 14.0, "COORD_ERR": 0.0, "NBR_ERR": 2.0})}
    gcs = types.SimpleNamespace(vehicle=lambda vid: vs[vid])
    rows = status_rows(gcs, [1, 2, 3])
    assert [r["coord_error"] for r in rows] == [-2.0, 0.0, 2.0]
    assert [r["neighbour_error"] for r in rows] == [-2.0, 1.0, 2.0]
    assert [r["ref_error"] for r in rows] == [0.0, 0.0, 0.0]
    table = format_status(rows)
    assert "coord err" in table and "nbr err" in table
    assert table.splitlines()[1].split()[7:10] == ["10.000", "-2.000", "-2.000"]


def test_2_pf_vehicle_reports_a_neighbour_error(pipeline):
    """A coordinated PF vehicle's NBR_ERR is finite and not identically 0 (its COORD_ERR
    is 0 for PF, which is what fleet status showed)."""
    m = mavutil.mavlink_connection(str(pipeline.run / "vehicle_2.tlog"))
    vals = []
    while True:
        msg = m.recv_match(type="NAMED_VALUE_FLOAT")
        if msg is None:
            break
        if msg.name == "NBR_ERR" and math.isfinite(msg.value):
            vals.append(msg.value)
    assert len(vals) > 50
    assert max(abs(v) for v in vals) > 0.5        # vehicle 2 starts ~10 tau ahead


# ---------------------------------------------------------------- 3. the t = 0 row
def test_3_t0_row_is_the_start_state(pipeline):
    mission = load_mission(PIPELINE)
    for v in mission.vehicles:
        r = pipeline.run_rows[(0.0, v.id)]
        assert float(r["x"]) == pytest.approx(v.start.x, abs=1e-4)
        assert float(r["y"]) == pytest.approx(v.start.y, abs=1e-4)
        assert float(r["psi"]) == pytest.approx(v.start.psi, abs=1e-5)
        assert float(r["u"]) == pytest.approx(v.start.u, abs=1e-4)
        for col in ("path_param", "xe", "ye", "psie"):
            assert math.isfinite(float(r[col])), col
        s = pipeline.sim_rows[(0.0, v.id)]
        assert float(r["path_param"]) == pytest.approx(float(s["path_param"]), abs=0.2)


# ---------------------------------------------------------------- 4. convergence
def test_4_converged_on_a_moving_path():
    """On the target (1e-5 m), heading along the target's motion, 0.15 rad off the
    tangent because the path moves across it (the shrinking circle of ch6): converged."""
    mission = load_mission(ROOT / "examples" / "ch6_circle_10_unicycles.toml")
    n = 200
    t = np.arange(n, dtype=float)
    vt = np.array([0.1, 0.015])                       # target velocity: along + across
    x, y = t * vt[0], t * vt[1]
    psie = np.full(n, math.atan2(vt[1], vt[0]))       # tangent along x: psi_F = 0
    cols = {"t": t, "id": np.ones(n, int), "x": x, "y": y, "psi": psie.copy(),
            "u": np.full(n, 0.1), "v": np.zeros(n), "r": np.zeros(n), "beta": np.zeros(n),
            "xe": np.full(n, 1e-5), "ye": np.full(n, 1e-5), "psie": psie,
            "path_param": t, "path_param_ref": t, "tau_u": np.zeros(n), "tau_v": np.zeros(n),
            "tau_r": np.zeros(n), "mode": np.array(["COORDINATED"] * n, dtype=object),
            "dist_target": np.zeros(n)}
    out = report._vehicle_summary(cols, np.ones(n, bool), mission, mission.vehicles[0])
    assert out["final_psie_rad"] == pytest.approx(0.1489, abs=1e-3)
    assert out["converged"] is True and out["time_to_converge_s"] == 0.0
    # a heading off both the tangent and the target's motion is still not converged
    cols["psi"] = psie + 0.3
    cols["psie"] = psie + 0.3
    out = report._vehicle_summary(cols, np.ones(n, bool), mission, mission.vehicles[0])
    assert out["converged"] is False


# ---------------------------------------------------------------- 5. ignored input
def test_5_validate_names_keys_without_effect_and_describes_the_formation(tmp_path):
    text = PIPELINE.read_text().replace("[defaults.reference]\nspeed_m_s = 1.0",
                                        "[defaults.reference]\nspeed_m_s = 1.5")
    f = tmp_path / "m.toml"
    f.write_text(text)
    rc, out, err = _fleet("validate", str(f), timeout=60)
    assert rc == 0
    assert "[defaults.reference] speed_m_s = 1.5 has no effect" in err
    assert "[formation.gains]" in err
    assert "coordination: decentralized-pf" in out
    assert "graph: 2 edge(s) 1-2 2-3" in out
    assert "channel: one 16-byte record every 2 s (8 B/s per vehicle)" in out
    assert "formation change at t = 150 s over 20 s (in-line)" in out


# ---------------------------------------------------------------- 6. summary line
def test_6_summary_line_says_which_window_the_max_is_over():
    co = {"law": "decentralized-pf", "final_disagreement": 0.005,
          "final_formation_error_m": 0.007, "max_formation_error_after_transient_m": 42.993,
          "transient_s": 0.0, "bytes_per_message": 16, "mean_bytes_per_s_per_vehicle": 8.0}
    line = report.format_summary_table({"vehicles": {}, "fleet": {"coordination": co}})
    assert "max 42.993 m over the whole run, start included" in line
    assert "after 0 s" not in line
    co["transient_s"] = 200.0
    line = report.format_summary_table({"vehicles": {}, "fleet": {"coordination": co}})
    assert "max 42.993 m for t >= 200 s, after the transient" in line


# ---------------------------------------------------------------- 7. plots
def test_7_robust_limits_mark_the_spike():
    fig, ax = plt.subplots()
    t = np.linspace(0, 100, 1001)
    r = np.sin(t)
    r_cmd = r.copy()
    r_cmd[0] = 101.74
    ax.plot(t, r)
    ax.plot(t, r_cmd)
    report._robust_limits(ax, [r, r_cmd], [t, t])
    lo, hi = ax.get_ylim()
    assert hi < 2.0 and lo > -2.0
    assert any("max 101.7 at t = 0 s" in txt.get_text() for txt in ax.texts)
    plt.close(fig)


def test_7_plot_helpers(tmp_path):
    mission = load_mission(PIPELINE)
    ev = report._event_times(mission, {"t": np.array([0.0, 1.0]), "id": np.array([1, 1]),
                                       "mode": np.array(["IDLE", "COORDINATED"], object)})
    assert [t for t, k in ev if k == "formation"] == [150.0, 170.0, 230.0, 250.0]
    assert [t for t, k in ev if k == "mode"] == [1.0]
    line = load_mission(ROOT / "examples" / "line_tt_pf_pt.toml")
    for v in line.vehicles:      # every vehicle starts 3 m off the line, in one frame
        c = {"x": np.array([v.start.x]), "y": np.array([v.start.y]),
             "path_param": np.array([0.0]), "path_param_ref": np.array([0.0])}
        assert report._path_cross_track(line, c)[0] == pytest.approx(-3.0, abs=0.05)
    # thrusters.png draws the table's limits
    thr = tmp_path / "thr.toml"
    case1 = (ROOT / "examples" / "auv_pf_case1.toml").read_text()
    # the example has its thrusters on since issue 10 (thrusters = { enabled = true ... })
    thr.write_text(case1 if "thrusters = { enabled = true" in case1
                   else case1 + "\n[world.thrusters]\nenabled = true\n")
    lim = report._thruster_limits(load_mission(thr))
    assert lim and all(lo < 0 < hi for lo, hi in lim.values())


def test_7_run_has_u_cmd(pipeline):
    """fleet run's speeds.png promised "(-- u_cmd)" and drew none: u_cmd is now
    u + NAV_CONTROLLER_OUTPUT's aspd_error."""
    r = pipeline.run_rows[(10.0, 1)]
    s = pipeline.sim_rows[(10.0, 1)]
    assert float(r["u_cmd"]) == pytest.approx(float(s["u_cmd"]), abs=0.2)


# ---------------------------------------------------------------- 8. CLI
def test_8_quiet_is_quiet(pipeline):
    assert pipeline.out == ""
    assert pipeline.err == ""


def test_8_help_texts():
    from fleet.cli import build_parser
    p = build_parser()
    sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
    launch = sub.choices["launch"].format_help()
    assert "simulation speed over the wall clock" in launch and "listens on P + N" in launch
    assert "default 0.5" in sub.choices["watch"].format_help()
    assert "disarm after entering HOLD" in sub.choices["stop"].format_help()
    assert "no events" in sub.choices["run"].format_help()


def test_8_outputs_line_names_full_paths(tmp_path):
    rc, out, err = _fleet("sim", str(ROOT / "examples" / "line_tt_pf_pt.toml"), "--duration",
                          "2", "--no-plots", "--out", "outdir", cwd=tmp_path, timeout=60)
    assert rc == 0, err
    line = next(ln for ln in out.splitlines() if ln.startswith("outputs:"))
    d = (tmp_path / "outdir").resolve()
    assert f"{d / 'telemetry.csv'}, {d / 'summary.json'}" in line
