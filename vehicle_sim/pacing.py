"""Pacing: when the paced loop runs its control periods on the wall clock.

Period ``k`` (simulation time ``t = k dt``) is due at wall time ``wall0 + t / K`` for
speed-up ``K``. The loop wakes every ``Q = max(pace_quantum_s, dt / K)`` of wall time and
runs the periods due before the next wake (:meth:`Pacer.horizon`), so the simulation runs
ahead of the wall clock by at most ``Q``; in between it waits (:meth:`Pacer.wait`). When
the loop is more than ``max_lag_s`` late it re-anchors the schedule instead of sprinting
(``overruns``). Every paced period is counted (``paced_steps``), and so is every period
that started more than one control period (``dt / K`` of wall time) after its scheduled
instant (``late_steps``). ``load_permille`` is the busy share of the wall clock over the
last second or so. ``K = 0`` runs unpaced: batches of 10 periods, no waiting.
"""
from __future__ import annotations

from typing import Callable

__all__ = ["Pacer"]


class Pacer:
    """The schedule of one paced loop (see the module docstring).

    Parameters
    ----------
    speedup : float
        K (> 0); 0 = unpaced.
    dt : float
        Control period, s (simulation time).
    quantum_s, max_lag_s : float
        Wake-up period and the lag after which the schedule re-anchors, s (wall).
    clock : callable
        Wall clock, s.

    Attributes
    ----------
    paced_steps, late_steps, overruns : int
    load_permille : int
    """

    def __init__(self, speedup: float, dt: float, quantum_s: float, max_lag_s: float,
                 clock: Callable[[], float]) -> None:
        self.K = speedup
        self.dt = dt
        self.quantum = max(quantum_s, dt / speedup) if speedup > 0 else 0.0
        self.max_lag = max_lag_s
        self.clock = clock
        self.late_s = dt / speedup if speedup > 0 else 0.0
        self.paced_steps = 0      # control periods run by the paced loop (K > 0)
        self.late_steps = 0       # ... that started more than one period after schedule
        self.overruns = 0
        self.load_permille = 0
        self.wall0 = self.wake = self._win_start = 0.0
        self._win_idle = 0.0

    def start(self) -> None:
        """Anchor the schedule: simulation time 0 is now."""
        self.wall0 = self.wake = self._win_start = self.clock()
        self._win_idle = 0.0

    def horizon(self, t: float) -> float:
        """Simulation time up to which the batch starting at ``t`` runs."""
        if self.K > 0:
            return (self.wake + self.quantum - self.wall0) * self.K
        return t + 10 * self.dt

    def count(self, t: float) -> None:
        """A paced period at ``t`` starts now (call only when ``K > 0``)."""
        self.paced_steps += 1
        if self.clock() - (self.wall0 + t / self.K) > self.late_s:
            self.late_steps += 1

    def wait(self, service: Callable[[float], float]) -> None:
        """Wait for the next wake, in ``service(until)`` (it returns the time it spent
        idle), re-anchoring first when more than ``max_lag_s`` late; then update the load
        window."""
        clock = self.clock
        if self.K > 0:
            self.wake += self.quantum
            now = clock()
            if now - self.wake > self.max_lag:
                self.overruns += 1
                self.wall0 += now - self.wake
                self.wake = now
            self._win_idle += service(self.wake)
        else:
            service(clock())
        now = clock()
        if now - self._win_start >= 1.0:
            busy = max(0.0, (now - self._win_start) - self._win_idle)
            self.load_permille = int(min(1000.0, 1000.0 * busy / (now - self._win_start)))
            self._win_start, self._win_idle = now, 0.0
