"""The mission file: every class of bad input gives a MissionError naming the file, the
key, the value and what was expected; the thesis example missions load."""
import glob
import math
import os
import re

import pytest

from autopilot.auv_pt import AUVPathTracking, AUVPTGains
from autopilot.loop import Mode
from autopilot.transition import Actuation
from vehicle_sim import mission as M
from vehicle_sim.mission import MissionError, load_mission

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = sorted(glob.glob(os.path.join(ROOT, "examples", "*.toml")))

BASE = """
[mission]
name = "t"
duration_s = 10.0

[path]
type = "line"

[defaults]
model = "sirene"
controller = "auv-pf"

[defaults.reference]
speed_m_s = 1.5

[[vehicle]]
id = 1
start = { x = 60.0, y = -20.0, psi = 1.5707963267948966, u = 0.1 }
"""


def write(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def load_text(tmp_path, text):
    return load_mission(write(tmp_path, text))


def error_of(tmp_path, text) -> MissionError:
    p = write(tmp_path, text)
    with pytest.raises(MissionError) as info:
        load_mission(p)
    err = info.value
    assert str(p) in str(err), "the message names the file"
    return err


def laws_available(*kinds):
    return all(M._law_classes(k) is not None for k in kinds)


# --- the good path -------------------------------------------------------------------
def test_base_mission_loads_with_defaults_filled(tmp_path):
    m = load_text(tmp_path, BASE)
    assert m.name == "t" and m.duration_s == 10.0 and m.seed == 0
    assert (m.sim.physics_dt_s, m.sim.control_rate_hz, m.sim.log_rate_hz) == (0.01, 50.0, 10.0)
    assert m.sim.plant is M.PlantKind.DYNAMIC
    assert m.sim.physics_steps_per_control == 2 and m.sim.physics_steps_per_log == 10
    v = m.vehicles[0]
    assert v.id == 1 and v.name == "v1" and v.mode is Mode.PATH_FOLLOWING
    assert v.start.x == 60.0 and v.start.psi == pytest.approx(math.pi / 2) and v.start.v == 0.0
    assert v.model.name == "SIRENE" and v.plant_model == v.model
    assert v.reference.speed.value(3.0) == (1.5, 0.0)
    assert v.reference.schedule.tau0 == 0.0 and v.reference.schedule.tau_dot == 1.0
    assert v.tau0 is None and v.actuation is Actuation.UNDER
    assert m.world.current_m_s == (0.0, 0.0) and m.world.thrusters.enabled is False
    pt = m.path.point(5.0)
    assert (float(pt.x), float(pt.y)) == (5.0, 0.0)


@pytest.mark.parametrize("path", EXAMPLES, ids=os.path.basename)
def test_each_example_loads_and_builds(path):
    m = load_mission(path)
    assert m.warnings == ()  or not laws_available(*M.ControllerKind)
    assert len(m.vehicles) >= 1 and m.duration_s > 0
    for v in m.vehicles:
        if M._law_classes(v.controller) is not None:
            ctrl = v.build_controller()
            assert type(ctrl).__name__ == v.law.cls
            task = M.build_task(m, v)
            assert v.mode in task.controllers


def test_examples_cover_the_thesis_cases():
    names = {os.path.basename(p) for p in EXAMPLES}
    assert {"line_tt_pf_pt.toml", "sinusoid_tt_vs_pf.toml", "unicycle_pt_dynamic.toml",
            "auv_pf_case1.toml", "auv_pt_case2.toml", "auv_speed_sweep.toml"} <= names
    case2 = load_mission(os.path.join(ROOT, "examples", "auv_pt_case2.toml"))
    assert [v.gains["lam"] for v in case2.vehicles] == [0.1, 0.5, 0.99]
    assert all(v.gains["k_v"] == 0.3 and v.gains["k_tau"] == 0.5 for v in case2.vehicles)
    assert {(v.start.x, v.start.y, v.start.u) for v in case2.vehicles} == {(-10.0, 10.0, 1.0)}
    case1 = load_mission(os.path.join(ROOT, "examples", "auv_pf_case1.toml"))
    v = case1.vehicles[0]
    assert (v.start.x, v.start.y, v.start.u, v.reference.speed.value(0.0)[0]) == (60.0, -20.0,
                                                                                   0.1, 1.5)
    line = load_mission(os.path.join(ROOT, "examples", "line_tt_pf_pt.toml"))
    assert line.sim.plant is M.PlantKind.KINEMATIC
    assert [v.gains.get("k_v") for v in line.vehicles] == [0.0, None, 0.6]
    assert all(v.reference.schedule.tau_dot == 0.8 for v in line.vehicles)


def test_per_vehicle_overrides_and_inheritance(tmp_path):
    text = BASE.replace("[defaults.reference]", "[defaults.gains]\nk1 = 0.7\n\n[defaults.reference]")
    text += """
[[vehicle]]
id = 2
name = "pt"
controller = "auv-pt"
actuation = "full"
reference = { tau_dot = 0.5, tau0 = 3.0 }
options = { target_start = "nearest" }
gains = { lam = 0.99 }
start = { x = 0.0, y = 0.0 }

[[vehicle]]
id = 3
model = "unicycle-ch4"
controller = "unicycle-pf"
mismatch = { mass_kg = 1.2 }
tau0 = 2.5
start = { x = 0.0, y = 0.0 }
"""
    m = load_text(tmp_path, text)
    v1, v2, v3 = m.vehicles
    assert v1.gains["k1"] == 0.7
    # [defaults.gains] belongs to auv-pf: not inherited by the auv-pt vehicle
    assert "k1" not in v2.gains and v2.gains["lam"] == 0.99
    assert v2.actuation is Actuation.FULL and v2.mode is Mode.PATH_TRACKING
    assert v2.reference.schedule.tau_dot == 0.5 and v2.reference.schedule.tau0 == 3.0
    assert v2.tau0 is None and v1.tau0 is None
    assert v2.reference.speed.value(0.0)[0] == 1.5  # speed still inherited
    assert v3.tau0 == 2.5
    assert v3.model.mass_kg == 1.0 and v3.plant_model.mass_kg == pytest.approx(1.2)
    if laws_available(M.ControllerKind.AUV_PT):
        from autopilot.auv_pt import TargetStart
        assert v2.options == {"target_start": TargetStart.NEAREST}
        assert v2.build_controller().actuation is Actuation.FULL


def test_enum_gain_is_converted_from_string(tmp_path):
    if not laws_available(M.ControllerKind.AUV_PF):
        pytest.skip("autopilot.auv_pf not installed")
    from autopilot.auv_pf import SideSlip
    m = load_text(tmp_path, BASE.replace("[defaults.reference]",
                                         '[defaults.gains]\nside_slip = "zero_beta_ddot"\n\n'
                                         "[defaults.reference]"))
    assert m.vehicles[0].gains["side_slip"] is SideSlip.ZERO_BETA_DDOT
    err = error_of(tmp_path, BASE.replace("[defaults.reference]",
                                          '[defaults.gains]\nside_slip = "measured"\n\n'
                                          "[defaults.reference]"))
    assert err.key == "defaults.gains.side_slip" and '"model"' in str(err)


def test_speed_profile_and_overrides(tmp_path):
    m = load_text(tmp_path, BASE.replace("speed_m_s = 1.5",
                                         "speed_profile = [[0, 0.2], [10, 1.2]]"))
    assert m.vehicles[0].reference.speed.value(5.0) == pytest.approx((0.7, 0.1))
    m2 = m.with_overrides(seed=7, duration_s=2.5)
    assert (m2.seed, m2.duration_s, m.seed) == (7, 2.5, 0)
    with pytest.raises(MissionError, match=r"mission\.duration_s = -1"):
        m.with_overrides(duration_s=-1)


# --- bad input -----------------------------------------------------------------------
def test_unknown_key_is_named_with_a_suggestion(tmp_path):
    err = error_of(tmp_path, BASE.replace("start = {", "strat = {"))
    assert err.key == "vehicle[0].start" and "found 'strat': misspelled?" in str(err)
    err = error_of(tmp_path, BASE + "colour = 'red'\n")
    assert err.key == "vehicle[0].colour"
    text = BASE.replace("[path]\ntype", "[path]\nheadng_rad = 1.0\ntype")
    err = error_of(tmp_path, text)
    assert err.key == "path.headng_rad"
    assert "did you mean 'heading_rad'?" in str(err)
    err = error_of(tmp_path, BASE.replace("duration_s = 10.0", "duration_s = 10.0\nseeed = 1"))
    assert err.key == "mission.seeed" and "did you mean 'seed'?" in str(err)


def test_misspelled_start_key_suggests_the_right_one(tmp_path):
    text = BASE.replace("psi = 1.5707963267948966", "pis = 1.5707963267948966")
    err = error_of(tmp_path, text)
    assert err.key == "vehicle[0].start.pis"
    assert "did you mean 'psi'?" in str(err) and "vehicle id 1" in str(err)


def test_unknown_gain_is_named_with_a_suggestion(tmp_path):
    if not laws_available(M.ControllerKind.AUV_PF):
        pytest.skip("autopilot.auv_pf not installed")
    text = BASE + "gains = { k_1 = 0.5 }\n"
    err = error_of(tmp_path, text)
    assert err.key == "vehicle[0].gains.k_1"
    assert "did you mean 'k1'?" in str(err) and "auv-pf" in str(err)


def test_gain_refused_by_the_gains_class_names_the_gain(tmp_path):
    if not laws_available(M.ControllerKind.AUV_PF):
        pytest.skip("autopilot.auv_pf not installed")
    err = error_of(tmp_path, BASE.replace("[defaults.reference]",
                                          "[defaults.gains]\nk2 = -0.1\n\n[defaults.reference]"))
    assert err.key == "defaults.gains.k2" and "= -0.1" in str(err) and "> 0" in str(err)


def test_wrong_type(tmp_path):
    err = error_of(tmp_path, BASE.replace("x = 60.0", 'x = "sixty"'))
    assert err.key == "vehicle[0].start.x"
    assert 'vehicle[0].start.x = "sixty"' in str(err)
    assert "expected a number (m)" in str(err)
    err = error_of(tmp_path, BASE.replace("id = 1", "id = 1.5"))
    assert err.key == "vehicle[0].id" and "expected an integer in [1, 250]" in str(err)
    err = error_of(tmp_path, BASE.replace("duration_s = 10.0", "duration_s = true"))
    assert err.key == "mission.duration_s" and "wrong type (boolean)" in str(err)


def test_out_of_range(tmp_path):
    err = error_of(tmp_path, BASE.replace("duration_s = 10.0", "duration_s = -5"))
    assert str(err).endswith("mission.duration_s = -5: out of range; expected a number in "
                             "(0, 86400] (s)")
    err = error_of(tmp_path, BASE.replace("id = 1", "id = 300"))
    assert err.key == "vehicle[0].id" and err.value == 300
    err = error_of(tmp_path, BASE.replace("x = 60.0", "x = nan"))
    assert err.key == "vehicle[0].start.x" and "not finite" in str(err)
    err = error_of(tmp_path, BASE + "[sim]\ncontrol_rate_hz = 30\n")
    assert err.key == "sim.control_rate_hz" and "whole number of physics steps" in str(err)


def test_pace_quantum_default_range_and_errors(tmp_path):
    """``[sim] pace_quantum_s``: the SITL's wake-up period (0.1 s unless set), in [0, 1] s;
    anything else names the key, the value and the range."""
    assert load_mission(write(tmp_path, BASE)).sim.pace_quantum_s == 0.1
    m = load_mission(write(tmp_path, BASE + "[sim]\npace_quantum_s = 0.5\n"))
    assert m.sim.pace_quantum_s == 0.5
    assert load_mission(write(tmp_path, BASE + "[sim]\npace_quantum_s = 0\n")) \
        .sim.pace_quantum_s == 0.0
    for bad, why in (("1.5", "out of range"), ("-0.1", "out of range"),
                     ('"fast"', "wrong type")):
        err = error_of(tmp_path, BASE + f"[sim]\npace_quantum_s = {bad}\n")
        assert err.key == "sim.pace_quantum_s" and why in str(err), str(err)
        assert str(err).endswith("expected a number in [0, 1] (s of wall time)"), str(err)
    err = error_of(tmp_path, BASE + "[sim]\npace_quantum = 0.5\n")
    assert err.key == "sim.pace_quantum" and "did you mean 'pace_quantum_s'?" in str(err)


def test_unknown_choice_suggests(tmp_path):
    err = error_of(tmp_path, BASE.replace('controller = "auv-pf"', 'controller = "auv-pff"'))
    assert err.key == "defaults.controller" and 'did you mean "auv-pf"?' in str(err)
    err = error_of(tmp_path, BASE.replace('model = "sirene"', 'model = "siren"'))
    assert err.key == "defaults.model" and 'did you mean "sirene"?' in str(err)


def test_missing_required_key(tmp_path):
    err = error_of(tmp_path, BASE.replace("duration_s = 10.0\n", ""))
    assert err.key == "mission.duration_s" and "missing required key" in str(err)
    err = error_of(tmp_path, BASE.replace("start = { x = 60.0, y = -20.0, psi = 1.5707963267948966, "
                                          "u = 0.1 }\n", ""))
    assert err.key == "vehicle[0].start" and "missing" in str(err)
    err = error_of(tmp_path, BASE.replace('[path]\ntype = "line"\n', ""))
    assert err.key == "path"
    err = error_of(tmp_path, BASE.replace('model = "sirene"\n', ""))
    assert err.key == "vehicle[0].model" and "[defaults]" in str(err)
    err = error_of(tmp_path, BASE.split("[[vehicle]]")[0])
    assert err.key == "vehicle"


def test_duplicate_vehicle_id(tmp_path):
    text = BASE + "\n[[vehicle]]\nid = 1\nstart = { x = 0.0, y = 0.0 }\n"
    err = error_of(tmp_path, text)
    assert err.key == "vehicle[1].id" and "duplicate vehicle id (also vehicle[0].id)" in str(err)


def test_non_stern_dominant_model_for_an_auv_law(tmp_path):
    text = BASE + "model_overrides = { X_udot = -400.0 }\n"
    err = error_of(tmp_path, text)
    assert err.key == "vehicle[0].model_overrides"
    msg = str(err)
    assert "vehicle id 1" in msg and "m_u = 4400 kg >= m_v = 4310 kg" in msg
    assert "stern-dominant" in msg and "1.0209" in msg


def test_controller_must_fit_the_model(tmp_path):
    err = error_of(tmp_path, BASE + 'controller = "unicycle-pf"\n')
    assert err.key == "vehicle[0].controller" and "designed for unicycle models" in str(err)
    text = BASE + 'model = "unicycle-ch4"\ncontroller = "unicycle-pf"\nactuation = "full"\n'
    err = error_of(tmp_path, text)
    assert err.key == "vehicle[0].actuation" and "no sway force" in str(err)


@pytest.mark.parametrize("path_table, key, words", [
    ('type = "circle"\nradius_m = 0.0', "path.radius_m", "out of range"),
    ('type = "line"\nstart_m = [1.0, 2.0]\nend_m = [1.0, 2.0]', "path.end_m", "zero-length"),
    ('type = "line"\nubar_m = 0.0', "path.ubar_m", "out of range"),
    ('type = "waypoints"\npoints_m = [[0, 0], [10, 0], [10, 0], [20, 5]]', "path.points_m[2]",
     "repeats points_m[1]"),
    ('type = "waypoints"\npoints_m = [[0, 0]]', "path.points_m", "too short"),
    ('type = "polynomial"\na = [0.0, 0.0]\nb = [1.0]', "path", "not regular"),
    ('type = "s-path"\ntau_range = [5.0, 5.0]', "path.tau_range", "empty range"),
    ('type = "circle"\nradius_m = 5.0\ndirection = 2', "path.direction", "1 or -1"),
    ('type = "helix"', "path.type", "unknown value"),
])
def test_degenerate_or_bad_path(tmp_path, path_table, key, words):
    text = BASE.replace('[path]\ntype = "line"', "[path]\n" + path_table)
    err = error_of(tmp_path, text)
    assert err.key == key, str(err)
    assert words in str(err)


def test_path_key_of_another_shape_is_unknown(tmp_path):
    text = BASE.replace('[path]\ntype = "line"', '[path]\ntype = "line"\nradius_m = 5.0')
    err = error_of(tmp_path, text)
    assert err.key == "path.radius_m" and "for path type 'line'" in str(err)


def test_communication_tables_without_formation_are_refused(tmp_path):
    for table in ("graph", "channel"):
        err = error_of(tmp_path, BASE + f"\n[{table}]\nx = 1\n")
        assert err.key == table and "without [formation]" in str(err)
    err = error_of(tmp_path, BASE.replace("[[vehicle]]\nid = 1",
                                          "[[vehicle]]\nid = 1\nformation_offset = { lateral_m = 1.0 }", 1))
    assert err.key == "vehicle[0].formation_offset" and "without [formation]" in str(err)


COORD = BASE + """
[[vehicle]]
id = 2
start = { x = 0.0, y = 5.0 }

[[vehicle]]
id = 3
start = { x = 0.0, y = -5.0 }
"""


@pytest.mark.parametrize("tables,key,words", [
    ('[formation]\nlaw = "decentralized-pf"', "graph", "missing required table"),
    ('[formation]\nlaw = "swarm"', "formation.law", "unknown value"),
    ('[formation]\nlaw = "decentralized-pt"\n[graph]\ntopology = "line"', "formation.law",
     "drives path-tracking laws"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\nedges = [[1, 2], [2, 9]]', "graph.edges",
     "names vehicle 9, which is not in the fleet"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\nedges = [[1, 2]]', "graph.edges",
     "not connected"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\ntopology = "mesh"', "graph.topology",
     "unknown value"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\ntopology = "ring"\nedges = [[1, 2]]',
     "graph.edges", "give one of"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\ntopology = "star"\nhub = 7', "graph.hub",
     "no such vehicle"),
    ('[formation]\nlaw = "leader-follower-pf"\nleader = 1\n[graph]\ntopology = "line"',
     "graph.topology", "followers [3] have no link to the leader 1"),
    ('[formation]\nlaw = "decentralized-pf"\n[formation.gains]\nspeed_m_s = 1.0\n'
     'u_min_m_s = 0.5\nu_max_m_s = 2.0\n[graph]\ntopology = "line"', "formation.gains.u_max_m_s",
     "must equal the nominal speed 1 m/s (6.14)"),
    ('[formation]\nlaw = "decentralized-pf"\n[formation.gains]\nk_cc = 1.0\n[graph]\n'
     'topology = "line"', "formation.gains.k_cc", "did you mean 'k_c'"),
    ('[formation]\nlaw = "decentralized-pf"\npattern = "triangle"\nspacing_m = 7.0\n[graph]\n'
     'topology = "line"', "formation.l0_m", "missing required key"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\ntopology = "line"\n[channel]\n'
     'loss = 1.5', "channel.loss", "out of range"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\ntopology = "line"\n[channel]\n'
     'message_period_s = 0.03', "channel.message_period_s", "whole number of control periods"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\ntopology = "line"\n[channel]\n'
     'loss_model = "gilbert-elliott"\nloss = 0.3', "channel.mean_burst", "missing required key"),
    ('[formation]\nlaw = "decentralized-pf"\n[graph]\ntopology = "line"\n[channel]\n'
     'delay = 1.0', "channel.delay", "did you mean 'delay_s'"),
    ('[formation]\nlaw = "decentralized-pf"\n[[formation.change]]\nt_s = 10.0\n[graph]\n'
     'topology = "line"', "formation.change[0].pattern", "missing required key"),
])
def test_coordination_tables_are_validated(tmp_path, tables, key, words):
    if not laws_available(M.ControllerKind.AUV_PF):
        pytest.skip("AUV PF law not installed")
    err = error_of(tmp_path, COORD + "\n" + tables + "\n")
    assert err.key == key, str(err)
    assert words in str(err), str(err)


def test_coordination_tables_make_a_coordinated_mission(tmp_path):
    if not laws_available(M.ControllerKind.AUV_PF):
        pytest.skip("AUV PF law not installed")
    text = COORD + """
[formation]
law = "decentralized-pf"
pattern = "triangle"
spacing_m = 7.0
l0_m = 5.0
[[formation.change]]
t_s = 100.0
duration_s = 20.0
pattern = "in-line"
spacing_m = 7.0
[graph]
topology = "line"
[channel]
message_period_s = 2.0
loss = 0.3
delay_s = 1.0
"""
    m = load_mission(write(tmp_path, text))
    c = m.coordination
    assert c is not None and c.law.value == "decentralized-pf"
    assert c.graph.edges == ((1, 2), (2, 3))
    assert c.channel.message_period_s == 2.0 and c.channel.link.delay_s == 1.0
    assert c.channel.link.mean_loss == pytest.approx(0.3)
    off = c.formation.offsets
    assert (off[1].along_m, off[1].lateral_m) == (0.0, 0.0)
    assert (off[2].along_m, off[2].lateral_m) == (-5.0, 7.0)
    assert (off[3].along_m, off[3].lateral_m) == (-5.0, -7.0)
    assert c.formation.offset(2, 200.0).along_m == 0.0
    # a plain mission has none
    assert load_mission(write(tmp_path, BASE)).coordination is None


def test_speed_profile_times_must_increase(tmp_path):
    err = error_of(tmp_path, BASE.replace("speed_m_s = 1.5",
                                          "speed_profile = [[0, 0.2], [10, 1.0], [10, 2.0]]"))
    assert err.key == "defaults.reference.speed_profile[2]" and "increase" in str(err)
    err = error_of(tmp_path, BASE.replace("speed_m_s = 1.5",
                                          "speed_m_s = 1.5\nspeed_profile = [[0, 1.0]]"))
    assert err.key == "defaults.reference.speed_profile" and "not both" in str(err)


def test_auv_tt_fixes_k_v(tmp_path):
    if not laws_available(M.ControllerKind.AUV_TT):
        pytest.skip("autopilot.auv_pt not installed")
    m = load_text(tmp_path, BASE + 'controller = "auv-tt"\n')
    assert m.vehicles[0].gains["k_v"] == 0.0
    assert m.vehicles[0].mode is Mode.TRAJECTORY_TRACKING
    err = error_of(tmp_path, BASE + 'controller = "auv-tt"\ngains = { k_v = 0.3 }\n')
    assert err.key == "vehicle[0].gains.k_v" and "fixes this gain" in str(err)


def test_file_level_errors(tmp_path):
    err = error_of(tmp_path, BASE + "\n[mission\n")
    assert err.key is None and "not valid TOML" in str(err)
    missing = tmp_path / "nope.toml"
    with pytest.raises(MissionError, match=re.escape(f"{missing}: no such file")):
        load_mission(missing)
    with pytest.raises(MissionError, match="is a directory"):
        load_mission(tmp_path)


def test_defaults_are_checked_even_when_no_vehicle_inherits(tmp_path):
    if not laws_available(M.ControllerKind.AUV_PF):
        pytest.skip("autopilot.auv_pf not installed")
    text = BASE.replace("[defaults.reference]", "[defaults.gains]\nk9 = 1.0\n\n[defaults.reference]")
    text += 'controller = "auv-pt"\n'
    err = error_of(tmp_path, text)
    assert err.key == "defaults.gains.k9"


def test_mismatch_factors_merge_vehicle_over_defaults(tmp_path):
    text = BASE.replace("[defaults.reference]",
                        "[defaults.mismatch]\nX_uu = 1.2\nY_vdot = 0.9\n\n[defaults.reference]")
    text += "mismatch = { X_uu = 1.5 }\n"
    v = load_text(tmp_path, text).vehicles[0]
    assert v.mismatch == {"X_uu": 1.5, "Y_vdot": 0.9}
    assert v.plant_model.X_uu == pytest.approx(-805.0 * 1.5)
    assert v.plant_model.Y_vdot == pytest.approx(-310.0 * 0.9)
    assert v.model.X_uu == -805.0
    err = error_of(tmp_path, BASE + "mismatch = { X_uu = 0.0 }\n")
    assert err.key == "vehicle[0].mismatch.X_uu" and "> 0" in str(err)
    err = error_of(tmp_path, BASE + "mismatch = { X_uuu = 1.1 }\n")
    assert err.key == "vehicle[0].mismatch.X_uuu" and "did you mean 'X_uu'?" in str(err)


def test_a_channel_key_is_reported_once_with_its_own_message(tmp_path):
    # before the split, LinkConfig's try also caught the key's own MissionError and wrapped
    # it again: "m.toml: channel: m.toml: channel.delay_s = ..."
    err = error_of(tmp_path, COORD + '[formation]\nlaw = "decentralized-pf"\n[graph]\n'
                   'topology = "line"\n[channel]\ndelay_s = "bogus"\n')
    assert err.key == "channel.delay_s"
    assert str(err) == (f"{err.file}: channel.delay_s = \"bogus\": wrong type (string); "
                        "expected a number >= 0 (s)")


def test_a_rotation_point_that_is_not_an_array_is_a_mission_error(tmp_path):
    # before the split, a number in rotation_rad raised TypeError (len of a float)
    err = error_of(tmp_path, COORD + '[formation]\nlaw = "decentralized-pf"\n'
                   'rotation_rad = [1.0]\n[graph]\ntopology = "line"\n')
    assert err.key == "formation.rotation_rad[0]"
    assert str(err) == (f"{err.file}: formation.rotation_rad[0] = 1.0: not a point; "
                        "expected an array of [t_s, rad] points")


def test_law_registry_holds_the_classes_and_their_names():
    info = M.LAWS[M.ControllerKind.AUV_TT]
    assert (info.law_cls, info.gains_type) == (AUVPathTracking, AUVPTGains)
    assert (info.module, info.cls, info.gains_cls) == ("autopilot.auv_pt", "AUVPathTracking",
                                                       "AUVPTGains")
    assert M._law_classes(M.ControllerKind.AUV_TT) == (AUVPathTracking, AUVPTGains)
