"""The telemetry store of ``fleet run``: MAVLink samples per vehicle, and their resampling.

:class:`TelemetryLog` is a :meth:`comms.gcs.GroundStation.add_listener` callback: it
keeps, per vehicle and in the vehicle's own simulation time, the samples the report
needs (LOCAL_POSITION_NED, ATTITUDE, NAMED_VALUE_FLOAT, NAV_CONTROLLER_OUTPUT,
SERVO_OUTPUT_RAW, the HEARTBEAT's mode), each kind in one compact ``array('d')``
(:class:`_Rows`), with the wall instant each position arrived. :meth:`TelemetryLog.resample`
puts them on the mission's log grid of mission time (the fleet's common clock, see its
docstring); a restarted process is a new segment of samples.
"""
from __future__ import annotations

import math
import threading
import time
from array import array

import numpy as np

__all__ = ["TelemetryLog"]


class _Rows:
    """Samples of a fixed width kept in one ``array('d')``: 8 bytes a value, 305 bytes
    per vehicle log tick instead of 1388 as lists of tuples (32 vehicles for an hour at
    10 Hz: 0.35 GB instead of 1.6 GB; ``bench/bench_fleet_sitl.py --only memory``).
    ``append`` takes a row tuple (a ``None`` time is kept as NaN); indexing and iteration
    give the rows back as tuples. ``servo`` rows are
    ``(t, (pwm1, ..., pwm16))``."""

    __slots__ = ("w", "a", "servo")

    def __init__(self, width: int, servo: bool = False) -> None:
        self.w = width
        self.a = array("d")
        self.servo = servo

    def append(self, row: tuple) -> None:
        a = self.a
        t = row[0]
        a.append(math.nan if t is None else t)
        if self.servo:
            a.extend(row[1])
        else:
            a.extend(row[1:])

    def __len__(self) -> int:
        return len(self.a) // self.w

    def __bool__(self) -> bool:
        return len(self.a) > 0

    def __getitem__(self, i: int) -> tuple:
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError("sample index out of range")
        b = i * self.w
        r = self.a[b:b + self.w]
        if self.servo:
            return (r[0], tuple(int(v) for v in r[1:]))
        return tuple(r)

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]


class _Series:
    __slots__ = ("pos", "att", "named", "nav", "servo", "mode", "start", "last_t", "pending",
                 "sync", "segments")

    def __init__(self) -> None:
        self.pos = _Rows(5)             # t, x, y, vn, ve
        self.att = _Rows(3)             # t, psi, r
        self.named: dict[str, _Rows] = {}   # name -> (t, value)
        self.nav = _Rows(3)             # t, xtrack, aspd_error (u_cmd - u)
        self.servo = _Rows(17, servo=True)  # t, pwm tuple
        self.mode = _Rows(3)            # t, custom mode, armed
        self.start: list[tuple] = []    # (t_sim of start, mission time at start)
        self.last_t: float | None = None
        self.pending: tuple | None = None   # a HEARTBEAT's mode, until the next timed message
        self.sync = _Rows(2)            # (t_sim, wall at reception) of LOCAL_POSITION_NED
        self.segments = 0               # process restarts seen (sim time went back)


class TelemetryLog:
    """MAVLink samples per vehicle (a :meth:`comms.gcs.GroundStation.add_listener`
    callback), in the vehicle's simulation time; :meth:`resample` puts them on the
    mission's log grid of mission time."""

    def __init__(self, speedup: float = 1.0) -> None:
        self._s: dict[int, _Series] = {}
        self._lock = threading.Lock()
        self.samples = 0
        self.speedup = float(speedup)

    def series(self, vid: int) -> _Series:
        s = self._s.get(vid)
        if s is None:
            with self._lock:
                s = self._s.setdefault(vid, _Series())
        return s

    def __call__(self, sysid: int, m, t_wall: float) -> None:
        s = self.series(sysid)
        mt = m.get_type()
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None:
            t = tb * 1e-3
            s.last_t = t
            if s.pending is not None:
                # a HEARTBEAT leads its burst: it belongs to the tick of the next timed one
                s.mode.append((t, *s.pending))
                s.pending = None
        else:
            t = s.last_t
        if mt == "LOCAL_POSITION_NED":
            if s.sync and t < s.sync[-1][0] - 1e-6:
                s.segments += 1
            s.pos.append((t, m.x, m.y, m.vx, m.vy))
            s.sync.append((t, t_wall))
        elif mt == "ATTITUDE":
            s.att.append((t, m.yaw, m.yawspeed))
        elif mt == "NAMED_VALUE_FLOAT":
            name = m.name if isinstance(m.name, str) else m.name.decode("ascii", "replace")
            name = name.split("\0", 1)[0]
            rows = s.named.get(name)
            if rows is None:
                rows = s.named[name] = _Rows(2)
            rows.append((t, m.value))
        elif mt == "NAV_CONTROLLER_OUTPUT" and t is not None:
            s.nav.append((t, m.xtrack_error, m.aspd_error))
        elif mt == "SERVO_OUTPUT_RAW":
            s.servo.append((m.time_usec * 1e-6, tuple(getattr(m, f"servo{i}_raw")
                                                      for i in range(1, 17))))
        elif mt == "HEARTBEAT" and m.get_srcComponent() == 1:
            s.pending = (m.custom_mode, bool(m.base_mode & 128))
        self.samples += 1

    def mark_start(self, vid: int, t_sim: float, t_mission: float = 0.0) -> None:
        """Vehicle ``vid``'s mission time ``t_mission`` began at its sim time ``t_sim``
        (a restart adds a new segment)."""
        self.series(vid).start.append((t_sim, t_mission))

    def mission_time(self, vid: int, now: bool = False) -> float | None:
        """The latest mission time reported by ``vid`` (``now``: carried forward to this
        instant at the speed-up, from the wall time its last position arrived)."""
        s = self._s.get(vid)
        if s is None or not s.start or s.last_t is None or s.segments >= len(s.start):
            return None             # not started, or a restarted process not started yet
        t0, tm0 = s.start[-1]
        tm = tm0 + (s.last_t - t0)
        if now and s.sync:
            t_last, wall = s.sync[-1]
            tm = tm0 + (t_last - t0) + max(0.0, time.monotonic() - wall) * self.speedup
        return tm

    # ------------------------------------------------------------------ resampling
    # ------------------------------------------------------------------ common clock
    @staticmethod
    def _split(samples: list[tuple]) -> list[list[tuple]]:
        """Samples split by process (a restarted process's sim time starts again)."""
        pieces: list[list[tuple]] = [[]]
        last = -math.inf
        for smp in samples:
            if smp[0] is None or smp[0] != smp[0]:     # no time yet (NaN in _Rows)
                continue
            if smp[0] < last - 1e-6:
                pieces.append([])
            last = smp[0]
            pieces[-1].append(smp)
        return pieces

    def _wall0(self, vid: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per process segment: sim times and the wall instant of sim time 0 there.

        A paced vehicle runs ``t_sim = K (wall - wall0)``; each sample arrives a little
        after its tick, so ``wall - t_sim / K`` over-estimates ``wall0`` by the
        transport and scheduling delay. Its minimum over a sliding window of 1001 samples
        (100 s of simulation at 10 Hz) is the estimate; the window follows a vehicle
        whose pacing slips."""
        s = self._s.get(vid)
        out = []
        if s is None:
            return out
        K = self.speedup if self.speedup > 0 else 1.0
        for piece in self._split(s.sync):
            if not piece:
                out.append((np.array([]), np.array([])))
                continue
            ts = np.array([p[0] for p in piece], dtype=float)
            w = np.array([p[1] for p in piece], dtype=float) - ts / K
            h = 500
            pad = np.concatenate([np.full(h, np.inf), w, np.full(h, np.inf)])
            win = np.lib.stride_tricks.sliding_window_view(pad, 2 * h + 1)
            out.append((ts, win.min(axis=1)))
        return out

    def start_wall(self, vid: int) -> float | None:
        """Wall instant (``time.monotonic()``) of the vehicle's first start."""
        s = self._s.get(vid)
        segs = self._wall0(vid)
        if s is None or not s.start or not segs or segs[0][0].size == 0:
            return None
        ts, w0 = segs[0]
        t0 = s.start[0][0]
        return float(np.interp(t0, ts, w0)) + t0 / (self.speedup or 1.0)

    def _starts(self, s: _Series) -> list[tuple[float, float]]:
        """``(t_sim, t_mission)`` of each segment's start: the SYSTEM_TIME read back after
        MISSION_START, or the first period the law ran (the first finite PATH_TAU, up to
        1 s of simulation earlier) when the vehicle answered the time request some
        control periods after it handled MISSION_START (a loaded machine: the two
        commands reach it in different service windows). The t = 0 row is then the
        start state, not the state some periods into the law."""
        out = list(s.start)
        rows = s.named.get("PATH_TAU")
        if not rows:
            return out
        pieces = self._split(list(rows))
        for i, (t0, tm0) in enumerate(out):
            if i >= len(pieces):
                break
            for t, v in pieces[i]:
                if t > t0 + 1e-9:
                    break
                if t >= t0 - 1.0 and math.isfinite(v):
                    out[i] = (float(t), tm0)
                    break
        return out

    def resample(self, vid: int, grid: np.ndarray,
                 wall_ref: float | None = None) -> dict[str, np.ndarray]:
        """Columns for vehicle ``vid`` on the mission-time ``grid`` (NaN where no data).

        Mission time is the fleet's clock ``K (wall - wall_ref)`` at the scheduled wall
        instant of each sample's control period (``wall_ref``: the instant the fleet's
        MISSION_START burst left; see :meth:`_wall0`), the clock the coordinated
        vehicles stamp their records with, so that vehicles are compared at the same
        instant even when they handled MISSION_START a few milliseconds apart. Without
        ``wall_ref`` (or wall data) each vehicle's own start is its time 0.
        """
        s = self._s.get(vid)
        n = grid.size
        nan = np.full(n, np.nan)
        out = {k: nan.copy() for k in ("x", "y", "psi", "u", "v", "r", "beta", "ye",
                                        "aspd_err", "path_param", "coord_err",
                                        "neighbour_err", "tau_u", "tau_v", "tau_r",
                                        "mode", "armed")}
        if s is None or not s.start:
            return out
        K = self.speedup if self.speedup > 0 else 1.0
        walls = self._wall0(vid) if wall_ref is not None else []

        starts = self._starts(s)

        def segs(samples: list[tuple], state: bool = False
                 ) -> list[tuple[np.ndarray, list, float]]:
            """Samples by process segment, on mission time, from the segment's start.

            Samples before the start (the launch rig, a restarted process's
            configuration) are not the mission's; with ``state`` (the plant's position
            and attitude) the last of them is the state at the start (the SITL holds its
            plant at the start state until its first path mode) and stands at the
            start's mission time, so the t = 0 row is the start even when the vehicle's
            streams were not re-phased on its start. A vehicle whose clock put its start
            before the segment's start on the fleet's clock (it was behind its schedule
            when MISSION_START reached it) has its samples before it dropped
            (docs/fleet-run.md, "The t = 0 row")."""
            if not samples:
                return []
            res = []
            for i, piece in enumerate(self._split(samples)):
                if not piece or i >= len(starts):
                    continue
                t0, tm0 = starts[i]
                t = np.array([p[0] for p in piece], dtype=float)
                keep = t >= t0 - 1e-9
                pre = np.flatnonzero(~keep)
                pinned = state and pre.size > 0
                if pinned:
                    keep[pre[-1]] = True
                if not keep.all():
                    t = t[keep]
                    piece = [p for p, k in zip(piece, keep) if k]
                if i < len(walls) and walls[i][0].size:
                    ts, w0 = walls[i]
                    tm = t + K * (np.interp(t, ts, w0) - wall_ref)
                else:
                    tm = tm0 + (t - t0)
                if tm.size and (pinned or tm[0] < tm0 - 1e-9):
                    keep = tm > tm0 + 1e-9
                    keep[0] = True
                    tm = tm[keep]
                    tm[0] = tm0
                    piece = [p for p, k in zip(piece, keep) if k]
                res.append((tm, piece, tm0))
            return res

        def interp(samples: list[tuple], col: int, angle: bool = False,
                   state: bool = False) -> np.ndarray:
            y = nan.copy()
            for tm, piece, tm0 in segs(samples, state):
                if tm.size == 0:
                    continue
                vals = np.array([p[col] for p in piece], dtype=float)
                fin = np.isfinite(vals)
                if not state and fin.any() and not fin[0]:
                    # a value not defined yet at the start (PATH_TAU before the law's
                    # first sample): its first value stands from the start
                    k0 = int(np.argmax(fin))
                    tm, vals = tm[k0:], vals[k0:]
                if angle:
                    vals = np.unwrap(vals)
                # from the segment's start: its first sample (the start state) stands for
                # the instants between the start and its arrival on the fleet's clock
                inside = (grid >= min(tm[0], tm0) - 1e-9) & (grid <= tm[-1] + 1e-9)
                if tm.size == 1:
                    y[inside] = vals[0]
                else:
                    y[inside] = np.interp(grid[inside], tm, vals)
                if angle:
                    y[inside] = (y[inside] + np.pi) % (2 * np.pi) - np.pi
            return y

        def hold(samples: list[tuple], col: int) -> np.ndarray:
            y = nan.copy()
            for tm, piece, tm0 in segs(samples):
                if tm.size == 0:
                    continue
                vals = np.array([p[col] for p in piece], dtype=float)
                idx = np.searchsorted(tm, grid + 1e-9, side="right") - 1
                idx[(idx < 0) & (grid >= tm0 - 1e-9)] = 0     # from the start (see interp)
                ok = idx >= 0           # held to the end (a later segment overwrites)
                y[ok] = vals[idx[ok]]
            return y

        out["x"] = interp(s.pos, 1, state=True)
        out["y"] = interp(s.pos, 2, state=True)
        vn, ve = interp(s.pos, 3, state=True), interp(s.pos, 4, state=True)
        out["psi"] = interp(s.att, 1, angle=True, state=True)
        out["r"] = interp(s.att, 2, state=True)
        c, sn = np.cos(out["psi"]), np.sin(out["psi"])
        out["u"] = c * vn + sn * ve
        out["v"] = -sn * vn + c * ve
        out["ye"] = interp(s.nav, 1)
        out["aspd_err"] = interp(s.nav, 2)
        for name, key in (("PATH_TAU", "path_param"), ("BETA", "beta"),
                          ("COORD_ERR", "coord_err"), ("NBR_ERR", "neighbour_err"),
                          ("TAU_U", "tau_u"), ("TAU_V", "tau_v"), ("TAU_R", "tau_r")):
            if name in s.named:
                out[key] = interp(s.named[name], 1)
        out["mode"] = hold(s.mode, 1)
        out["armed"] = hold(s.mode, 2)
        if s.servo:
            out["_servo"] = s.servo
        return out
