"""The ``fleet`` command line: exit codes, messages, and the output directory contract
(nothing written on a bad mission or a failed run; a previous DIR left untouched)."""
import csv
import io
import json
import math
import os
import types
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

from fleet import cli, report
from vehicle_sim.mission import load_mission
from fleet.progress import Progress

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")


def run_cli(*argv):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = cli.main(list(argv))
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


BAD = """
[mission]
name = "bad"
duration_s = 5.0

[path]
type = "circle"
radius_m = 0.0

[defaults]
model = "sirene"
controller = "auv-pf"

[[vehicle]]
id = 1
start = { x = 0.0, y = 0.0 }
"""


def synthetic_telemetry(mission, duration_s=None, log_dt=0.1):
    """Telemetry shaped like the runner's: errors decaying from the vehicles' starts."""
    T = mission.duration_s if duration_s is None else duration_s
    t = np.arange(0.0, T + 1e-9, log_dt)
    cols = {k: [] for k in report.TELEMETRY_COLUMNS + ("dist_target", "u_cmd", "r_cmd",
                                                       "thrust_0", "saturated")}
    for k, v in enumerate(mission.vehicles):
        e = np.exp(-t / (4.0 + k))
        p = mission.path.position(t)
        vals = dict(t=t, id=np.full(t.size, v.id), x=p[0] + 3 * e, y=p[1] - 2 * e,
                    psi=np.zeros_like(t), u=np.ones_like(t), v=0.05 * e, r=0.1 * e,
                    beta=0.05 * e, xe=3 * e, ye=-2 * e, psie=0.3 * e, path_param=t,
                    path_param_ref=t, tau_u=200 * e, tau_v=0 * t, tau_r=20 * e,
                    mode=[v.mode.name] * t.size, dist_target=np.hypot(3 * e, 2 * e),
                    u_cmd=np.ones_like(t), r_cmd=0.1 * e, thrust_0=100 * e,
                    saturated=(t < 1.0).astype(int))
        for name in cols:
            cols[name].extend(list(vals[name]))
    return {k: (v if k == "mode" else np.asarray(v)) for k, v in cols.items()}


@pytest.fixture
def fake_runner(monkeypatch):
    """Install a stand-in for fleet.sim.run_mission (as fleet.cli holds it) returning
    synthetic telemetry."""
    calls = {}

    def run_mission(mission, progress=None):
        calls["mission"] = mission
        if calls.get("fail"):
            raise RuntimeError("plant diverged at t = 1.0 s")
        if progress:
            progress(0.5 * mission.duration_s, mission.duration_s)
            progress(mission.duration_s)
        return types.SimpleNamespace(telemetry=synthetic_telemetry(mission),
                                     summary_extra={"fleet": {"wall_time_s": 0.01},
                                                    "vehicles": {1: {"control_steps": 42}}})

    monkeypatch.setattr(cli, "run_mission", run_mission)
    return calls


# --- invalid missions: exit 2, message names the problem, nothing written ----------
def test_sim_on_bad_mission_exits_2_and_writes_nothing(tmp_path, fake_runner):
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD)
    out = tmp_path / "out"
    code, stdout, stderr = run_cli("sim", str(bad), "--out", str(out))
    assert code == 2
    assert f"{bad}: path.radius_m = 0.0: out of range; expected a number > 0 (m)" in stderr
    assert not out.exists() and stdout == ""
    assert "mission" not in fake_runner, "the runner never started"
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"], "no temporary directory left"


def test_bad_mission_leaves_a_previous_dir_untouched(tmp_path, fake_runner):
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD.replace("radius_m = 0.0", "radius_m = 5.0").replace(
        "id = 1", "id = 1\ncolour = 'red'"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}')
    (out / "notes.txt").write_text("mine")
    code, _, stderr = run_cli("sim", str(bad), "--out", str(out))
    assert code == 2 and "vehicle[0].colour: unknown key" in stderr
    assert sorted(os.listdir(out)) == ["notes.txt", "summary.json"]
    assert (out / "summary.json").read_text() == '{"old": true}'


def test_bad_override_and_bad_out_dir_exit_2(tmp_path, fake_runner):
    mission = os.path.join(EX, "auv_pf_case1.toml")
    code, _, stderr = run_cli("sim", mission, "--out", str(tmp_path / "o"), "--duration", "-3")
    assert code == 2 and "mission.duration_s = -3.0" in stderr
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("x")
    code, _, stderr = run_cli("sim", mission, "--out", str(busy))
    assert code == 2 and "not empty" in stderr
    assert os.listdir(busy) == ["thesis.tex"] and "mission" not in fake_runner
    code, _, stderr = run_cli("sim", mission)
    assert code == 2 and "--out" in stderr


def test_failed_run_exits_1_and_leaves_previous_outputs(tmp_path, fake_runner):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}')
    fake_runner["fail"] = True
    code, _, stderr = run_cli("sim", os.path.join(EX, "auv_pf_case1.toml"), "--out", str(out),
                              "--quiet")
    assert code == 1 and "plant diverged at t = 1.0 s" in stderr
    assert os.listdir(out) == ["summary.json"]
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_failure_while_writing_leaves_nothing_half_written(tmp_path, fake_runner, monkeypatch):
    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(report, "write_plots", broken)
    out = tmp_path / "out"
    code, _, stderr = run_cli("sim", os.path.join(EX, "auv_pf_case1.toml"), "--out", str(out),
                              "--quiet")
    assert code == 1 and "disk full" in stderr
    assert not out.exists() and os.listdir(tmp_path) == []


# --- validate ------------------------------------------------------------------------
def test_validate_ok_and_json(tmp_path):
    code, stdout, stderr = run_cli("validate", os.path.join(EX, "auv_pt_case2.toml"))
    assert code == 0 and "error" not in stderr  # warnings only while a law is not installed
    assert "mission 'auv-pt-case2', 3 vehicle(s), 100 s" in stdout
    assert stdout.count("auv-pt (PATH_TRACKING)") == 3
    code, stdout, _ = run_cli("validate", "--json", os.path.join(EX, "line_tt_pf_pt.toml"))
    desc = json.loads(stdout)
    assert code == 0 and desc["plant"] == "kinematic" and desc["pace_quantum_s"] == 0.1
    assert [v["controller"] for v in desc["vehicles"]] == ["unicycle-pt", "unicycle-pf",
                                                           "unicycle-pt"]


def test_stdout_closed_early_exits_1_without_a_traceback():
    """``fleet validate M.toml | head -0``: the reader has gone before the first line;
    the command ends with status 1 and says nothing on stderr (it printed a
    BrokenPipeError traceback before)."""
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "fleet", "validate",
                          os.path.join(EX, "fleet_pipeline.toml")], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()                    # before the interpreter has started up
    try:
        err = p.stderr.read().decode()
        rc = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.stderr.close()
    assert rc == 1, (rc, err)
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_validate_bad_mission(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD)
    code, stdout, stderr = run_cli("validate", str(bad))
    assert code == 2 and stdout == "" and "path.radius_m" in stderr
    code, _, stderr = run_cli("validate", str(tmp_path / "missing.toml"))
    assert code == 2 and "no such file" in stderr


def test_only_sim_validate_and_ground_station_commands_are_offered():
    code, _, stderr = run_cli("fly", "x.toml")
    assert code == 2 and "invalid choice" in stderr
    choices = cli.build_parser()._subparsers._group_actions[0].choices
    assert sorted(choices) == sorted(["sim", "validate", "run", "launch", "status", "arm",
                                      "disarm", "mode", "start", "stop", "upload", "param",
                                      "watch", "view", "agent"])


# --- a full (stand-in) run: outputs and their contract -----------------------------
def test_sim_writes_contract_outputs(tmp_path, fake_runner):
    out = tmp_path / "case1"
    code, stdout, stderr = run_cli("sim", os.path.join(EX, "auv_pt_case2.toml"), "--out",
                                   str(out), "--seed", "4", "--duration", "20")
    assert code == 0, stderr
    assert fake_runner["mission"].seed == 4 and fake_runner["mission"].duration_s == 20.0
    assert "lambda 0.99" in stdout and "fleet: 3 vehicle(s)" in stdout
    check_outputs(out, n_vehicles=3)
    s = json.loads((out / "summary.json").read_text())
    assert s["vehicles"]["1"]["control_steps"] == 42 and s["fleet"]["wall_time_s"] == 0.01
    assert s["vehicles"]["1"]["saturation_time_s"] == pytest.approx(1.0)
    # a second run into the same DIR replaces the previous outputs as a whole
    code, stdout, _ = run_cli("sim", os.path.join(EX, "auv_pt_case2.toml"), "--out", str(out),
                              "--duration", "10", "--json")
    assert code == 0 and json.loads(stdout)["mission"]["duration_s"] == 10.0
    assert sorted(os.listdir(tmp_path)) == ["case1"]


def check_outputs(out, n_vehicles, expect_thrusters=True):
    assert sorted(os.listdir(out)) == ["mission.toml", "plots", "summary.json", "telemetry.csv"]
    with open(out / "telemetry.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert tuple(header[:len(report.TELEMETRY_COLUMNS)]) == report.TELEMETRY_COLUMNS
    ids = {r[1] for r in rows[1:]}
    assert len(ids) == n_vehicles
    for r in rows[1:]:
        assert len(r) == len(header)
        float(r[0]), int(r[1])
        assert r[header.index("mode")].isupper()
    s = json.loads((out / "summary.json").read_text())
    assert s["schema"] == report.SUMMARY_SCHEMA and len(s["vehicles"]) == n_vehicles
    for v in s["vehicles"].values():
        for key in ("final_position_error_m", "rms_ye_m", "time_to_converge_s", "peak_beta_rad",
                    "final_dist_target_m", "peak_r_rad_s", "saturation_time_s"):
            assert key in v
    pngs = sorted(os.listdir(out / "plots"))
    must = {"trajectories.png", "errors.png", "speeds.png", "forces.png"}
    assert must <= set(pngs)
    if expect_thrusters:
        assert "thrusters.png" in pngs
    for p in pngs:
        assert (out / "plots" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return s


def test_summary_figures_on_known_telemetry():
    m = load_mission(os.path.join(EX, "auv_pf_case1.toml"))
    tel = synthetic_telemetry(m, duration_s=30.0)
    s = report.compute_summary(tel, m)
    v = s["vehicles"]["1"]
    # |e| = sqrt(13) exp(-t/4) <= 0.25 m from t = 4 ln(sqrt(13)/0.25) = 10.68 s;
    # |psie| = 0.3 exp(-t/4) <= 0.1 rad from 4.39 s: position decides, next log tick 10.7 s
    assert v["time_to_converge_s"] == pytest.approx(10.7, abs=1e-9)
    assert v["converged"] is True and s["fleet"]["all_converged"] is True
    assert v["final_position_error_m"] == pytest.approx(math.sqrt(13) * math.exp(-30 / 4))
    assert v["peak_beta_rad"] == pytest.approx(0.05) and v["t_peak_beta_s"] == 0.0
    assert v["max_dist_target_m"] == pytest.approx(math.sqrt(13))
    ye = -2 * np.exp(-np.arange(0, 30.0 + 1e-9, 0.1) / 4)
    assert v["rms_ye_m"] == pytest.approx(float(np.sqrt(np.mean(ye ** 2))))
    assert v["saturation_time_s"] == pytest.approx(1.0)


def test_missing_contract_column_is_refused(tmp_path):
    m = load_mission(os.path.join(EX, "auv_pf_case1.toml"))
    tel = synthetic_telemetry(m, duration_s=2.0)
    del tel["beta"]
    with pytest.raises(ValueError, match=r"missing contract columns \['beta'\]"):
        report.write_outputs(tmp_path / "o", m, tel, {})
    assert os.listdir(tmp_path) == []


def test_progress_bar_only_on_a_tty_or_forced():
    quiet = io.StringIO()
    p = Progress(10.0, stream=quiet)
    p(5.0)
    p.close()
    assert quiet.getvalue() == ""
    forced = io.StringIO()
    with Progress(10.0, "m", stream=forced, enabled=True) as p:
        p(5.0)
        p(10.0, 10.0)
    text = forced.getvalue()
    assert "50.0%" in text and "100.0%" in text and text.endswith("\n")


# --- end to end with the real runner --------------------------------------------------
@pytest.mark.parametrize("example, duration_s", [("unicycle_pt_dynamic.toml", 4.0),
                                                 ("auv_pf_case1.toml", 4.0)])
def test_end_to_end_fleet_sim(tmp_path, example, duration_s):
    """The real runner through the CLI (auv_pf_case1 is the README's demo)."""
    pytest.importorskip("fleet.sim", reason="fleet.sim (the in-process runner) not there yet")
    out = tmp_path / "e2e"
    code, stdout, stderr = run_cli("sim", os.path.join(EX, example), "--out", str(out),
                                   "--duration", str(duration_s), "--quiet")
    assert code == 0, stderr
    assert stdout == ""
    s = check_outputs(out, n_vehicles=1, expect_thrusters=False)
    v = s["vehicles"]["1"]
    assert v["t_end_s"] == pytest.approx(duration_s, abs=0.11)
    assert v["samples"] == int(round(duration_s * 10)) + 1  # 10 Hz log, both ends
    with open(out / "telemetry.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert all(math.isfinite(float(r["x"])) and math.isfinite(float(r["tau_r"])) for r in rows)
    assert float(rows[0]["x"]) == load_mission(os.path.join(EX, example)).vehicles[0].start.x
