"""The guard sweep (issue 10, acceptance): "a seeded sweep of at least 200 starts x control
rates {10, 20, 50, 100} Hz x {SIRENE, INFANTE, unicycle} x every law: every run either
converges or ends in the safe mode with a reason; no NaN reaches the plant and nothing
crashes."

What this covers (``bench/sweep_guards.py`` holds the sweep and a longer version): 200
runs in all, spread over the 84 cells of SIRENE and INFANTE x {auv-pf, auv-pt, auv-tt} x
{under, full, transition} and the chapter-4 unicycle x {unicycle-pf, unicycle-pt,
unicycle-tt}, each at 10, 20, 50 and 100 Hz (the first 32 cells get 3 seeded starts, the
others 2); straight-line path, dynamic plant, thrusters on (default tables, 0.1 s lag),
default gains, 90 s of simulation each for the AUVs and 60 s for the unicycle, the
in-process loop (no I/O). A run has converged when ``hypot(xe, ye) <= 1 m`` over the last
2 s of its horizon. The plant input (the command the world integrates) is checked before
every world step.

Why these horizons: the robust AUV path following (the default since issue 10) bounds the
yaw rate and the yaw acceleration, so from a start facing away from the line it turns back
slowly (first drifting away: INFANTE fully actuated at 10 Hz from (3.0, 13.6, 2.89 rad,
0.42 m/s) goes out to 26.5 m at 25 s, then in monotonically: 2.3 m at 75 s, 0.92 m at 80 s,
0.26 m at 90 s, 0.01 m at 140 s). At 30 s, 54 of the 200 runs were still > 1 m off (e.g.
SIRENE auv-pf under at 100 Hz, 5.4 m), none diverging: the 52 AUV runs among them are within
1 m by 90 s (with 80 s, the run above is not), the 2 unicycle-tt runs by 60 s (4e-5 m).
Measured: 200 converged, 0 in HOLD, 0 unconverged, 0 crash, 0 non-finite commands at the
plant, since the robust path tracking is the default (docs/robust-laws.md section 5.1; with
the literal PT and TT laws it was 84 converged and 116 in HOLD; with the robust PT before
its sway force was bounded by the tunnel thruster's, 196 and 4: INFANTE fully actuated
asked 2460 N of sway force, 10 x its 246 N, tests/test_pt_robust_default.py). CPU: 115 s
user time for the file on this loaded machine (56-65 s before: the 116 literal PT/TT runs
tripped at t ~ 0 and cost nothing; the 116 robust ones run their 90 s, ~75 s of CPU; at a
45 s horizon 4 TT runs are not yet within 1 m).
"""
from __future__ import annotations

import importlib.util
import math
import sys
from collections import Counter

import pytest

from autopilot.loop import Mode

_spec = importlib.util.spec_from_file_location(
    "sweep_guards", __file__.rsplit("/tests/", 1)[0] + "/bench/sweep_guards.py")
sweep_guards = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("sweep_guards", sweep_guards)
_spec.loader.exec_module(sweep_guards)

TOTAL_RUNS = 200
DURATION_S = 90.0               # the AUVs
UNICYCLE_DURATION_S = 60.0      # the unicycle converges faster


@pytest.fixture(scope="module")
def results():
    return sweep_guards.sweep(None, DURATION_S, seed=0, total_runs=TOTAL_RUNS,
                             model_duration_s={"unicycle-ch4": UNICYCLE_DURATION_S})


@pytest.mark.slow
def test_the_sweep_covers_every_vehicle_law_and_rate_with_200_seeded_starts(results):
    assert len(results) == TOTAL_RUNS
    cells = Counter((r.model, r.law, r.actuation, r.rate_hz) for r in results)
    assert len(cells) == 84 and set(cells.values()) == {2, 3}
    assert {r.model for r in results} == {"sirene", "infante", "unicycle-ch4"}
    assert {r.rate_hz for r in results} == {10, 20, 50, 100}
    assert sweep_guards.starts(3, 7) == sweep_guards.starts(3, 7)   # seeded


@pytest.mark.slow
def test_every_run_converges_or_holds_with_a_reason_and_no_nan_reaches_the_plant(results):
    print("\n" + sweep_guards.counts(results))
    crashes = [r for r in results if r.outcome == "crash"]
    assert not crashes, [(r.model, r.law, r.actuation, r.rate_hz, r.start, r.reason)
                         for r in crashes[:5]]
    assert sum(r.nan_at_plant for r in results) == 0
    for r in results:
        if r.outcome == "safe":
            assert r.mode == "HOLD"
            assert r.reason and any(r.reason.startswith(p) for p in (
                "law raised", "non-finite command", "non-finite law memory",
                "command out of envelope")), r
    stuck = [r for r in results if r.outcome == "unconverged"]
    assert not stuck, [(r.model, r.law, r.actuation, r.rate_hz, r.start, r.final_error_m)
                       for r in stuck[:5]]
    tot = Counter(r.outcome for r in results)
    assert tot["converged"] + tot["safe"] == TOTAL_RUNS
    assert tot["converged"] >= 195        # measured 200 (84 with the literal PT/TT laws)
    # the converged runs are within the tolerance at the end
    assert all(r.final_error_m <= sweep_guards.CONVERGED_M for r in results
               if r.outcome == "converged")


def test_a_tripped_run_ends_in_hold_and_its_plant_got_only_finite_commands():
    """One cell in detail: INFANTE auv-pf (underactuated) at 20 Hz with the thesis's
    literal law (``variant = "thesis"``; the robust default does not trip from here),
    whose yaw moment leaves 10 x INFANTE's 1.508e4 N m from this start (on a dynamic plant
    the guard checks the forces; u_cmd and r_cmd are virtual controls there)."""
    xs = [(19.5, -14.56, -1.858, 0.937)]
    [r] = sweep_guards.run_combo("infante", "auv-pf", "under", 20, 5.0, xs, "thesis")
    assert r.outcome == "safe" and r.nan_at_plant == 0
    assert r.reason.startswith("command out of envelope: |tau_r| = ")
    assert r.reason.endswith(" N m > 10 x 1.508e+04 N m")
    assert float(r.reason.split("= ")[1].split(" ")[0]) > 1.5e5       # measured 1.521e5
    # it trips within the last 2 s (the convergence window): the error then was 17.0 m
    assert r.mode == Mode.HOLD.name and r.final_error_m > 10.0
