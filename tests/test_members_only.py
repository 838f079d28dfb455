"""Only members get in (issue 14, item 2): a fleet's zenoh mesh is its supervisor's router
with user/password authentication and access control. A process without the fleet's
credentials can neither hear nor publish its records; a member can publish on its own
key only; nobody but the supervisor publishes the FRP. ``--zenoh-open`` is the old open
mesh, where the same intruder hears and injects records (the control case: it shows the
intruder below is a real one).
"""
from __future__ import annotations

import os
import stat
import threading
import time

import pytest

from comms.coordination import CoordRecord, encode
from comms.zenoh_transport import (CoordTransport, ZenohAuth, ZenohMode, fleet_acl,
                                   write_fleet_credentials)
from fleet.launcher import open_rendezvous
from fleet.supervisor import RunOptions, Supervisor
from vehicle_sim.mission import load_mission
from vehicle_sim.process import free_tcp_port

FLEET = "fleet-pipeline"


def _wait(pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def test_credentials_files_are_private_and_random(tmp_path):
    cr = write_fleet_credentials(str(tmp_path / "z"), FLEET, [1, 2, 3])
    assert stat.S_IMODE(os.stat(cr.directory).st_mode) == 0o700
    for p in [cr.dictionary, *cr.vehicle_files.values()]:
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    auths = [ZenohAuth.read(cr.vehicle_files[v]) for v in (1, 2, 3)]
    assert [a.user for a in auths] == [f"{FLEET}-v1", f"{FLEET}-v2", f"{FLEET}-v3"]
    assert len({a.password for a in auths}) == 3 and all(len(a.password) >= 40 for a in auths)
    lines = open(cr.dictionary).read().split()
    assert lines == [f"{a.user}:{a.password}" for a in auths]
    (tmp_path / "bad").write_text("no-colon-here\n")
    with pytest.raises(ValueError, match="expected one line USER:PASSWORD"):
        ZenohAuth.read(str(tmp_path / "bad"))
    acl = fleet_acl(FLEET, [1, 2])
    assert acl["default_permission"] == "deny"
    own = {r["id"]: r["key_exprs"] for r in acl["rules"] if r["id"].startswith("own-")}
    assert own == {"own-1": [f"fleet/{FLEET}/1/coord"], "own-2": [f"fleet/{FLEET}/2/coord"]}


def test_router_lets_in_members_only_and_each_publishes_its_own_key_only(tmp_path):
    cr = write_fleet_credentials(str(tmp_path / "z"), FLEET, [1, 2])
    heard = {"sup": [], 1: [], 2: [], "intruder": []}
    rz, ep = open_rendezvous(FLEET, [1, 2], credentials=cr,
                             on_record=lambda it: heard["sup"].append(
                                 (it.record.sender, it.record.value)))
    with rz:
        members = {
            vid: CoordTransport(FLEET, vid, connect=[ep], mode=ZenohMode.CLIENT,
                                hear_other_fleets=False, senders=[3 - vid],
                                auth=ZenohAuth.read(cr.vehicle_files[vid]),
                                on_record=lambda it, v=vid: heard[v].append(
                                    (it.kind.value, it.record.sender)))
            for vid in (1, 2)}
        # an intruder: the right user name, a guessed password (a peer: it opens without
        # a link; as a client it would wait for one forever)
        intruder = CoordTransport(FLEET, 3, connect=[ep], mode=ZenohMode.PEER,
                                  hear_other_fleets=False, auth=ZenohAuth(f"{FLEET}-v1", "guess"),
                                  on_record=lambda it: heard["intruder"].append(it.record.sender))
        try:
            time.sleep(0.5)
            for k in range(5):
                members[1].publish(CoordRecord.at(1, k, k, 1.0 + k, 0.0))
                members[2].publish(CoordRecord.at(2, k, k, 2.0 + k, 0.0))
                rz.publish_frp(CoordRecord.at(rz.vehicle_id, k, k, 9.0, 0.0))
                # vehicle 2 forges vehicle 1's record on vehicle 1's key; the intruder the
                # issue's FRP forgery and a neighbour record
                members[2]._session.put(f"fleet/{FLEET}/1/coord",
                                        encode(CoordRecord.at(1, 1000 + k, k, -500.0, 0.0)))
                intruder._session.put(f"fleet/{FLEET}/frp",
                                      encode(CoordRecord(250, k, 2**32 - 20001, 0.0, 0.0)))
                intruder.publish(CoordRecord.at(3, k, k, 3.0, 0.0))
                time.sleep(0.05)
            assert _wait(lambda: len(heard["sup"]) >= 10 and len(heard[1]) >= 10
                         and len(heard[2]) >= 10)
            time.sleep(0.5)
        finally:
            intruder.close()
            for m in members.values():
                m.close()
    # the supervisor heard the two members' true records, nothing forged
    assert sorted(heard["sup"]) == sorted([(1, 1.0 + k) for k in range(5)]
                                          + [(2, 2.0 + k) for k in range(5)])
    # each member heard its neighbour and the true FRP only
    assert sorted(heard[1]) == sorted([("coord", 2)] * 5 + [("frp", rz.vehicle_id)] * 5)
    assert sorted(heard[2]) == sorted([("coord", 1)] * 5 + [("frp", rz.vehicle_id)] * 5)
    assert heard["intruder"] == []


def _run_with_intruder(tmp_path, zenoh_open: bool):
    """`fleet run`'s supervisor (three SITL processes) at speed-up 10 for 130 s, and an
    intruder on the supervisor's zenoh endpoint without credentials that listens to the
    fleet's keys and publishes the issue's forgeries every 0.2 s."""
    mission = load_mission("examples/fleet_pipeline.toml").with_overrides(duration_s=130.0)
    sup = Supervisor(mission, RunOptions(speedup=10.0, base_port=None, live=False,
                                         tlogs=False, zenoh_open=zenoh_open))
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("res", sup.run()), daemon=True)
    heard = []
    th.start()
    intruder = None
    try:
        assert _wait(lambda: sup.zenoh_endpoint is not None and sup.w0_wall is not None, 60)
        intruder = CoordTransport(FLEET, 200, connect=[sup.zenoh_endpoint],
                                  hear_other_fleets=False,
                                  on_record=lambda it: heard.append(it.record.sender))
        k = 0
        while th.is_alive():
            intruder._session.put(f"fleet/{FLEET}/frp",
                                  encode(CoordRecord(250, k % 65536, 2**32 - 20001, 0.0, 0.0)))
            intruder._session.put(f"fleet/{FLEET}/1/coord",
                                  encode(CoordRecord.at(1, (1000 + k) % 65536, 1.0, -500.0, 0.0)))
            k += 1
            time.sleep(0.2)
        th.join(timeout=60)
    finally:
        if intruder is not None:
            intruder.close()
        sup.cleanup()
    return out["res"], heard, sup


@pytest.mark.slow
def test_an_intruder_without_credentials_hears_nothing_and_changes_nothing(tmp_path):
    res, heard, sup = _run_with_intruder(tmp_path, zenoh_open=False)
    assert heard == []
    assert sup.records_implausible == {}
    fe = res.summary_extra["fleet"]["coordination"]["final_formation_error_m"]
    assert fe < 0.25, fe    # as tests/test_fleet_run.py (no intruder): fleet sim 0.071 m
    # every vehicle published its records, and the supervisor heard each about once per
    # message period (2 s) of the 130 s
    assert {v: n for v, (n, _) in sup.records.items()} == pytest.approx(
        {1: 65, 2: 65, 3: 65}, abs=6)


@pytest.mark.slow
def test_the_open_mesh_lets_the_same_intruder_in(tmp_path):
    res, heard, sup = _run_with_intruder(tmp_path, zenoh_open=True)
    assert len(heard) > 20                      # it hears the fleet's records
    # and its forgeries reach the supervisor, which counts them apart (seq jumps)
    assert sum(sup.records_implausible.get(1, {}).values()) > 5
