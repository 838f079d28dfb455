"""Coordination over a poor acoustic link (beyond the thesis: its future-work list):
loss, delay, a slow message rate, reordering, silence and rejoining, and the traffic
budget (16 B per record, 8 B/s per vehicle).

Measured on this machine (recorded for the report): the lossy pipeline example (30 %
loss, 1 s delay, 80 bit/s links, a record per vehicle every 2 s) keeps the formation
error below 0.080 m after t = 170 s (0.5 m asked; 198 of 600 link offers lost); with a
40 s outage (180-220 s) the vehicles run nominally from 189-189.5 s to 220-221 s, the
formation error peaks at 0.12 m and is 0.022 m at 260 s; a 3 s jitter on 1 s records
makes the receivers drop 209 overtaken records of 794 delivered.
"""
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vehicle_sim.mission import parse_mission
from fleet.sim import run_mission

EX = Path(__file__).resolve().parent.parent / "examples"


def run(name, edit=None):
    data = tomllib.loads((EX / name).read_text())
    if edit is not None:
        edit(data)
    m = parse_mission(data, name)
    return m, run_mission(m)


def coord(res):
    return res.summary_extra["fleet"]["coordination"]


def series(res):
    return {k: np.asarray(v) for k, v in coord(res)["series"].items()}


@pytest.mark.slow
def test_pipeline_formation_with_loss_delay_and_one_record_every_two_seconds():
    m, res = run("ch6_pipeline_lossy_channel.toml")
    ch = m.coordination.channel
    assert ch.message_period_s == 2.0 and ch.link.delay_s == 1.0
    assert ch.link.mean_loss == pytest.approx(0.3)
    s = series(res)
    assert np.max(s["formation_error_max"][s["t"] >= 170.0]) < 0.5
    c = coord(res)
    # traffic: 16 bytes per record, at most 8 bytes per second per vehicle
    assert c["bytes_per_message"] == 16
    assert c["mean_bytes_per_s_per_vehicle"] <= 8.0
    for v in res.summary_extra["vehicles"].values():
        assert v["bytes_per_s"] <= 8.0 and v["messages_sent"] == 150     # 300 s / 2 s
    # the loss process dropped about 30 % of the link offers; nothing else was lost
    drops = c["link_dropped"]
    assert drops["loss"] / c["link_offers"] == pytest.approx(0.3, abs=0.06)
    assert drops["rate"] == 0 and drops["range"] == 0
    assert c["link_delivered"] + drops["loss"] == c["link_offers"]


def test_silence_makes_vehicles_nominal_and_they_rejoin():
    def edit(d):
        d["mission"]["duration_s"] = 260.0
        d["channel"] = {"message_period_s": 2.0, "delay_s": 0.5, "silence_s": 10.0,
                        "outage_s": [[180.0, 220.0]]}
    m, res = run("ch6_pipeline_decentralized.toml", edit)
    tel = res.telemetry
    t = tel["t"]
    nominal = tel["coord_nominal"]
    quiet = (t > 192.0) & (t < 220.0)
    assert np.all(nominal[quiet] == 1.0)               # hears nobody fresh: nominal
    assert np.all(nominal[(t > 150.0) & (t < 180.0)] == 0.0)
    assert np.all(nominal[t > 224.0] == 0.0)           # rejoined within a period or two
    # nominal means u_d = kappa u_d0 (1 m/s on the baseline)
    sel = quiet & (tel["id"] == 1)
    assert np.allclose(tel["u_d"][sel] / np.cos(tel["beta"][sel]), 1.0, atol=0.01)
    for v in res.summary_extra["vehicles"].values():
        assert v["outage_skipped"] == 20
        assert v["nominal_time_s"] > 25.0
    s = series(res)
    assert s["formation_error_max"][-1] < 0.1


def test_reordered_and_stale_records_are_dropped_and_counted():
    def edit(d):
        d["mission"]["duration_s"] = 200.0
        d["formation"].pop("change", None)
        d["channel"] = {"message_period_s": 1.0, "delay_s": 0.5, "jitter_s": 3.0}
    _, res = run("ch6_pipeline_decentralized.toml", edit)
    dropped = {k: 0 for k in ("reordered", "stale", "duplicate")}
    accepted = 0
    for v in res.summary_extra["vehicles"].values():
        for k in dropped:
            dropped[k] += v["received_dropped"][k]
        accepted += v["received_accepted"]
        assert v["decode_errors"] == 0
    # jitter of 3 s on 1 s messages overtakes records: they are dropped, never applied
    assert dropped["reordered"] > 50
    assert accepted + dropped["reordered"] + dropped["stale"] + dropped["duplicate"] == \
        coord(res)["link_delivered"]
    s = series(res)
    assert np.max(s["formation_error_max"][s["t"] >= 170.0]) < 0.5


def test_frp_copies_stay_together_over_a_lossy_link():
    """(6.33) alone lets the on-board FRP copies drift apart under loss and delay; the
    synchronization term (k_sync) keeps them together."""
    def edit(k_sync):
        def f(d):
            d["mission"]["duration_s"] = 120.0
            d["formation"]["law"] = "frp-pt"
            d["formation"]["gains"] = {"omega0": 1.0, "k_f": 0.5, "k_sync": k_sync}
            d["defaults"]["gains"]["tau_law"] = "static"
            d["graph"] = {"topology": "all"}
            d["channel"] = {"message_period_s": 2.0, "loss": 0.3, "delay_s": 1.0}
        return f
    _, plain = run("ch6_triangle_3_unicycles.toml", edit(0.0))
    _, synced = run("ch6_triangle_3_unicycles.toml", edit(0.5))
    assert coord(plain)["final_disagreement"] > 0.5          # measured 1.8
    assert coord(synced)["final_disagreement"] < 0.01        # measured 3.8e-3
    assert coord(synced)["max_formation_error_after_transient_m"] < 0.05
