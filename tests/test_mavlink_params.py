"""Parameter protocol: the table (unit level) and a SITL vehicle (message level)."""
from __future__ import annotations

import math
import struct

import pytest

from comms.gcs import mavlink, vehicle_session
from comms.mavlink_params import ParamSpec, ParamTable, ParamType
from vehicle_sim.process import SitlProcess

M = mavlink
VID = 22
REAL, INT = M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32


# --- the table ---------------------------------------------------------------------------
def _table(log):
    def apply(name, value):
        log.append((name, value))
        return "the law says no" if value == 13.0 else None
    return ParamTable([ParamSpec("GAIN", ParamType.REAL32, 1.0, 0.0, 100.0, "1/s", "a gain"),
                       ParamSpec("CHOICE", ParamType.INT32, 0, 0, 2, "enum", "",
                                 ("a", "b", "c"))], apply=apply)


@pytest.mark.parametrize("name, value, ptype, reason", [
    ("GAIN", 101.0, REAL, "GAIN: 101 out of range [0, 100] 1/s"),
    ("GAIN", -0.5, REAL, "out of range"),
    ("GAIN", math.nan, REAL, "not a finite number"),
    ("GAIN", math.inf, REAL, "not a finite number"),
    ("GAIN", 2.0, 0, "GAIN: unknown param_type 0"),
    ("GAIN", 2.0, 11, "GAIN: unknown param_type 11"),
    ("CHOICE", 1.5, INT, "CHOICE: 1.5 is not an integer"),
    ("CHOICE", 1.5, REAL, "CHOICE: 1.5 is not an integer"),
    # MAVSDK's encoding for a non-ArduPilot autopilot: the int32 1's bytes as a float
    ("CHOICE", struct.unpack("<f", struct.pack("<i", 1))[0], INT,
     "(bytewise-encoded 1? this vehicle carries integers C-cast)"),
    ("CHOICE", 3.0, INT, "out of range 0 a, 1 b, 2 c"),
    ("GAIN", 13.0, REAL, "GAIN: the law says no"),
    ("NOPE", 1.0, REAL, "unknown parameter 'NOPE'"),
])
def test_refused_sets_keep_the_old_value_and_say_why(name, value, ptype, reason):
    log = []
    t = _table(log)
    before = t.values()
    out = t.set(name, value, ptype)
    assert not out.accepted
    assert reason in out.reason
    assert t.values() == before
    if name in t:
        assert out.value == before[name]
    # the law's check runs only for values that passed the table's own checks
    assert log == ([("GAIN", 13.0)] if value == 13.0 else [])


def test_accepted_set_and_wire_form():
    log = []
    t = _table(log)
    assert t.set("GAIN", 2.5, REAL).accepted and t.get("GAIN") == 2.5
    assert t.set("CHOICE", 2.0, None).accepted and t.get("CHOICE") == 2
    m = t.value_message(1)
    assert (m.param_id, m.param_value, m.param_type, m.param_count, m.param_index) == \
        ("CHOICE", 2.0, INT, 2, 1)
    assert t.read_message("GAIN", -1).param_index == 0
    assert t.read_message("", 1).param_id == "CHOICE"
    assert t.read_message("NOPE", -1) is None and t.read_message("", 7) is None


def test_spec_validation():
    with pytest.raises(ValueError, match="16 characters"):
        ParamSpec("A_NAME_TOO_LONG_X", ParamType.REAL32, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="outside"):
        ParamSpec("X", ParamType.REAL32, 2.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="twice"):
        ParamTable([ParamSpec("X", ParamType.REAL32, 0, 0, 1)] * 2)


# --- a vehicle ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def gcs():
    with SitlProcess(VID, speedup=20.0) as proc:
        with vehicle_session(proc.addr, VID, heartbeat_hz=5) as g:
            g.wait("HEARTBEAT", timeout=5)
            yield g


def test_list_has_index_and_count_and_the_documented_names(gcs):
    params = gcs.param_list()
    counts = {m.param_count for m in params.values()}
    assert len(counts) == 1 and counts.pop() == len(params)
    assert sorted(m.param_index for m in params.values()) == list(range(len(params)))
    for name in ("CRUISE_SPEED", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_GCS_ACTION",
                 "FENCE_ENABLE", "FENCE_RADIUS", "FS_SAT_ENABLE", "FS_SAT_TIME",
                 "FORM_LAT_OFS", "FORM_ALONG_OFS", "HOLD_K_PSI", "PF_K_X", "PT_K_V", "TT_K1",
                 "PF_U_MAX_M_S"):
        assert name in params, name
    assert params["FS_GCS_ACTION"].param_type == INT
    assert params["FS_GCS_ACTION"].param_value == 0.0          # default: warn
    assert params["FS_GCS_TIMEOUT"].param_value == 5.0


def test_set_read_back_and_refuse_out_of_range(gcs):
    pv = gcs.param_set("FS_GCS_TIMEOUT", 7.5)
    assert pv.param_value == 7.5
    assert gcs.param_get("FS_GCS_TIMEOUT").param_value == 7.5
    n = len(gcs.statustexts)
    pv = gcs.param_set("FS_GCS_TIMEOUT", 0.0)                 # below 0.1 s
    assert pv.param_value == 7.5
    assert "FS_GCS_TIMEOUT: 0 out of range [0.1, 3600] s" in gcs.wait_statustext(
        "Parameter refused", since=n)
    assert gcs.param_get("FS_GCS_TIMEOUT").param_value == 7.5


def test_c_cast_whatever_the_setter_names_and_non_integer_refused(gcs):
    # as ArduPilot: the value is the float, whatever param_type the setter names
    # (MAVProxy and pymavlink name REAL32 for every parameter of an ArduPilot vehicle)
    pv = gcs.param_set("FS_GCS_ACTION", 1.0, REAL)
    assert pv.param_value == 1.0 and pv.param_type == INT
    assert gcs.param_set("FS_GCS_TIMEOUT", 6.0, INT).param_value == 6.0
    pv = gcs.param_set("FS_GCS_ACTION", 1.5, INT)
    assert pv.param_value == 1.0
    assert "1.5 is not an integer" in gcs.wait_statustext("FS_GCS_ACTION")
    pv = gcs.param_set("FS_GCS_ACTION", 2.0, INT)
    assert pv.param_value == 2.0
    assert gcs.param_set("FS_GCS_ACTION", 0.0, INT).param_value == 0.0


def test_nan_refused_and_counted(gcs):
    before = gcs.wait("SYS_STATUS", timeout=3)
    pv = gcs.param_set("FENCE_RADIUS", math.nan)
    assert pv.param_value == 1000.0
    after = gcs.wait("SYS_STATUS", lambda m: m.errors_count4 > before.errors_count4, timeout=3)
    assert after.errors_comm >= before.errors_comm + 1


def test_gain_goes_through_the_laws_validation(gcs):
    n = len(gcs.statustexts)
    pv = gcs.param_set("PF_K_X", -1.0)            # inside the envelope, refused by the law
    assert pv.param_value == 1.5
    txt = gcs.wait_statustext("PF_K_X", since=n)
    assert "refused by UnicyclePF" in txt and "k_x" in txt
    assert gcs.param_set("PF_K_X", 2.0).param_value == 2.0
    assert gcs.param_get("PF_K_X").param_value == 2.0
    pv = gcs.param_set("PT_TAU_LAW", 1.0, INT)    # an enum gain: 1 = FILTERED
    assert pv.param_value == 1.0


def test_read_by_index_and_unknown_names(gcs):
    gcs.send(M.MAVLink_param_request_read_message(VID, 1, b"", 0))
    assert gcs.wait("PARAM_VALUE", timeout=3).param_index == 0
    n = len(gcs.statustexts)
    gcs.send(M.MAVLink_param_set_message(VID, 1, b"NO_SUCH", 1.0, REAL))
    assert "unknown parameter 'NO_SUCH'" in gcs.wait_statustext("PARAM_SET", since=n)
