"""The speed-up of a fleet of SITL processes: the range ``fleet run`` and ``fleet launch``
accept, and the least wall time between a vehicle's heartbeats that follows from it."""
from __future__ import annotations

import math

from vehicle_sim.mission import PACE_QUANTUM_S

__all__ = ["SPEEDUP_RANGE", "SPEEDUP_EXPECTED", "check_speedup", "heartbeat_floor_s"]

#: The speed-ups accepted, (min, max). Above 100 a vehicle's 0.1 s wake-up
#: (``PACE_QUANTUM_S``) runs more than 10 s of simulation at a time, and one vehicle alone
#: holds about 150 (BENCHMARKS.md); below 0.1 a heartbeat period is more than 10 s of
#: wall time and a lost vehicle goes unnoticed for 18 s.
SPEEDUP_RANGE = (0.1, 100.0)
SPEEDUP_EXPECTED = (f"a speed-up from {SPEEDUP_RANGE[0]:g} to {SPEEDUP_RANGE[1]:g} "
                    "(simulation seconds per wall second)")


def check_speedup(value, what: str = "--speedup") -> float:
    """``value`` as a speed-up within :data:`SPEEDUP_RANGE` (ValueError naming ``what``,
    the value and the range otherwise)."""
    lo, hi = SPEEDUP_RANGE
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value) and lo <= value <= hi
    if not ok:
        raise ValueError(f"{what} {value!r}: expected {SPEEDUP_EXPECTED}")
    return float(value)


def heartbeat_floor_s(speedup: float, pace_quantum_s: float = PACE_QUANTUM_S) -> float:
    """The least wall time between a SITL's heartbeats at ``speedup``, s: its heartbeat is
    1 Hz of simulation time, sent from wake-ups ``pace_quantum_s`` apart (the mission's
    ``[sim] pace_quantum_s``, ``PACE_QUANTUM_S`` by default). The ground
    station's period estimate is never taken below it (``comms.gcs.GroundStation``'s
    ``min_heartbeat_period_s``), so a vehicle catching up after a freeze or a stall (its
    heartbeats in a burst) does not shrink the estimate and then look LOST at its
    normal pace."""
    return max(1.0 / speedup, pace_quantum_s)
