"""The fleet's live map in the browser: ``fleet run --web``, ``fleet watch --web``, and
``fleet view OUT_DIR`` (the replay of a finished run).

A :class:`WebMap` serves one page on 127.0.0.1 (the standard library's threading HTTP
server; nothing is fetched from outside the machine: the drawing library, plotly.js, is
served from the installed ``plotly`` package). The page polls ``/state.json`` four times a
second and draws the path (and each vehicle's formation path), every vehicle's position,
heading and trail, the formation's target geometry (each vehicle's slot at the fleet's
mean path parameter), the status table (mode, armed, link, errors, late steps) and the
coordination error over time. Two sources feed it:

* :class:`LiveSource`: what a :class:`comms.gcs.GroundStation` hears (``fleet run`` and
  ``fleet watch``): positions from LOCAL_POSITION_NED, heading from ATTITUDE, the rest
  from :func:`fleet.fleet_status.status_rows`;
* :class:`ReplaySource`: an output directory's ``telemetry.csv`` (and ``mission.toml``),
  at any mission time the page asks for (``/state.json?t=12.5``), with a slider and a
  play button on the page.

The map's axes follow the report's ``trajectories.png``: x (north) horizontal, y (east)
vertical, equal scales. The page writes what it drew into its DOM (``data-*`` attributes
of ``#map`` and the table rows) so that a headless browser test can compare the picture
with the telemetry.
"""
from __future__ import annotations

import csv
import json
import math
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any, Sequence
from urllib.parse import parse_qs, urlparse

import numpy as np
import plotly

from fleet.fleet_status import status_rows
from vehicle_sim.mission import MissionError, load_mission

__all__ = ["WebMap", "LiveSource", "ReplaySource", "mission_scene", "WebMapError"]

#: Colours of the vehicles, in id order (the page and the tests use the same list).
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2",
           "#8c564b", "#bcbd22", "#7f7f7f")
TRAIL_S = 60.0          # seconds of track drawn behind each vehicle
TRAIL_POINTS = 240      # at most, per vehicle
COORD_POINTS = 2000     # points of the coordination-error series kept
POLL_MS = 250           # the page's update period, ms (4 Hz)
SAMPLE_S = 0.25         # the live source's sampling period, s


class WebMapError(ValueError):
    """A web map that cannot be served (bad port, unreadable output directory)."""


def _num(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _clean(obj):
    """``obj`` with every non-finite float as None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def to_json(obj) -> bytes:
    """Strict JSON (a page's ``JSON.parse`` refuses NaN): non-finite numbers become null."""
    try:
        return json.dumps(obj, allow_nan=False).encode()
    except ValueError:
        return json.dumps(_clean(obj), allow_nan=False).encode()


def mission_scene(mission, tau_range: tuple[float, float] | None = None, t: float = 0.0,
                  n: int = 600) -> dict:
    """What does not move (or moves slowly): the mission's name, its path and each
    vehicle's formation path at time ``t`` as polylines ``[[x...], [y...]]`` (m), over the
    path parameters ``tau_range`` (default: the path's own range, clipped to 2000 units
    from its start: an endless line would otherwise be drawn 600 points over kilometres)."""
    scene: dict[str, Any] = {"name": getattr(mission, "name", "fleet"), "path": None,
                             "vehicle_paths": {}}
    path = getattr(mission, "path", None) if mission is not None else None
    if path is None:
        return scene
    p_lo, p_hi = float(path.tau_min), float(path.tau_max)
    if tau_range is None:
        lo, hi = p_lo, min(p_hi, p_lo + 2000.0)
    else:
        lo, hi = max(p_lo, tau_range[0]), min(p_hi, tau_range[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        return scene
    taus = np.linspace(lo, hi, n)
    p = path.position(taus)
    scene["path"] = [np.round(p[0], 3).tolist(), np.round(p[1], 3).tolist()]
    coord = getattr(mission, "coordination", None)
    if coord is not None:
        for v in mission.vehicles:
            try:
                q = coord.formation.path(v.id, t).position(taus)
            except (KeyError, ValueError):
                continue
            scene["vehicle_paths"][str(v.id)] = [np.round(q[0], 3).tolist(),
                                                 np.round(q[1], 3).tolist()]
    return scene


def _widen(lo: float, hi: float) -> tuple[float, float]:
    """A parameter window around ``[lo, hi]`` with a margin of a fifth of its span (and
    at least 20 parameter units)."""
    m = max(0.2 * (hi - lo), 20.0)
    return lo - m, hi + m


def _slots(mission, ids: Sequence[int], t: float, taus: dict[int, float]) -> list[dict]:
    """Each vehicle's formation slot at the fleet's mean path parameter (the formation's
    target geometry), or [] without a formation or parameters."""
    coord = getattr(mission, "coordination", None) if mission is not None else None
    vals = [x for x in taus.values() if x is not None and math.isfinite(x)]
    if coord is None or not vals:
        return []
    tau_bar = sum(vals) / len(vals)
    out = []
    for vid in ids:
        try:
            sx, sy = coord.formation.slot(vid, t, tau_bar)
        except (KeyError, ValueError):
            continue
        out.append({"id": vid, "x": round(sx, 3), "y": round(sy, 3)})
    return out


# --------------------------------------------------------------------------------------
# Sources
# --------------------------------------------------------------------------------------
class LiveSource:
    """The state of a running fleet from what a ground station hears.

    Parameters
    ----------
    gcs : comms.gcs.GroundStation
        Started, with the vehicles registered.
    ids : sequence of int
        The vehicles shown.
    mission : Mission or None
        For the path and the formation (None: positions and trails only).
    log : fleet.telemetry_store.TelemetryLog or None
        ``fleet run``'s store, for each vehicle's mission time.
    fleet_mean : bool
        The coordination error as ``tau_i - mean tau`` (a coordinated fleet, as in
        ``fleet run``'s live table) rather than the vehicle's COORD_ERR.
    """

    replay = False

    def __init__(self, gcs, ids: Sequence[int], mission=None, log=None,
                 fleet_mean: bool = False) -> None:
        self.gcs = gcs
        self.ids = list(ids)
        self.mission = mission
        self.log = log
        self.fleet_mean = fleet_mean
        self.scene = mission_scene(mission) if mission is not None else {
            "name": "fleet", "path": None, "vehicle_paths": {}}
        self.scene_version = 0
        self._window: tuple[float, float] | None = None
        self._lock = threading.Lock()
        self._trails = {vid: deque(maxlen=TRAIL_POINTS) for vid in self.ids}
        self._last_pt: dict[int, float] = {}
        self._coord = deque(maxlen=COORD_POINTS)
        self._t0 = time.monotonic()
        self._rows: list[dict] = []
        self._stop = threading.Event()
        gcs.add_listener(self._on_message)
        self._sample()
        self._sampler = threading.Thread(target=self._sample_loop, name="web-map-sampler",
                                         daemon=True)
        self._sampler.start()

    def close(self) -> None:
        self._stop.set()
        self._sampler.join(timeout=2.0)
        self.gcs.remove_listener(self._on_message)

    def _sample(self) -> None:
        """The status rows now, and the coordination error's next point."""
        rows = status_rows(self.gcs, self.ids, self.log, fleet_mean=self.fleet_mean)
        now = self._time()
        errs = [abs(r["coord_error"]) for r in rows if r["coord_error"] is not None]
        with self._lock:
            self._rows = rows
            self._now = now
            if errs and (not self._coord or now > self._coord[-1][0]):
                self._coord.append((round(now, 3), max(errs)))

    def _sample_loop(self) -> None:
        # four points a second, whether or not a page is open
        while not self._stop.wait(SAMPLE_S):
            try:
                self._sample()
            except Exception:  # noqa: BLE001 - a half-registered vehicle: next time
                continue

    def _on_message(self, sysid: int, m, t_wall: float) -> None:
        if sysid not in self._trails or m.get_type() != "LOCAL_POSITION_NED":
            return
        if t_wall - self._last_pt.get(sysid, -1e9) < TRAIL_S / TRAIL_POINTS:
            return
        self._last_pt[sysid] = t_wall
        with self._lock:
            self._trails[sysid].append((round(float(m.x), 3), round(float(m.y), 3)))

    def _time(self) -> float:
        if self.log is not None:
            ts = [self.log.mission_time(v) for v in self.ids]
            ts = [x for x in ts if x is not None]
            if ts:
                return min(ts)
        return time.monotonic() - self._t0

    def _follow(self, taus: dict[int, float | None], now: float) -> None:
        """Redraw the path around the fleet's path parameters when they leave the drawn
        window (a new :attr:`scene` and :attr:`scene_version`)."""
        vals = [x for x in taus.values() if x is not None and math.isfinite(x)]
        if self.mission is None or not vals:
            return
        lo, hi = min(vals), max(vals)
        w = self._window
        if w is not None and w[0] <= lo and hi <= w[1]:
            return
        if w is not None:
            lo, hi = min(lo, w[0]), max(hi, w[1])
        self._window = _widen(lo, hi)
        self.scene = mission_scene(self.mission, self._window, now)
        self.scene_version += 1

    def state(self, t: float | None = None) -> dict:
        with self._lock:
            rows, now = list(self._rows), self._now
        vehicles = []
        taus = {}
        for r in rows:
            vid = r["id"]
            att = self.gcs.vehicle(vid).get("ATTITUDE")
            with self._lock:
                trail = list(self._trails.get(vid, ()))
            taus[vid] = r["path_param"]
            vehicles.append({
                "id": vid, "x": _num(r["x_m"]), "y": _num(r["y_m"]),
                "psi": _num(att.yaw) if att is not None else None,
                "mode": r["mode"], "armed": r["armed"], "link": r["link"],
                "xtrack_m": _num(r["xtrack_m"]), "path_param": _num(r["path_param"]),
                "coord_error": _num(r["coord_error"]),
                "late_steps_share": _num(r["late_steps_share"]),
                "trail": [[p[0] for p in trail], [p[1] for p in trail]],
            })
        self._follow(taus, now)
        with self._lock:
            coord = list(self._coord)
        return {"t": round(now, 3), "vehicles": vehicles, "scene_version": self.scene_version,
                "targets": _slots(self.mission, self.ids, now, taus),
                "coord": {"t": [c[0] for c in coord], "err": [c[1] for c in coord]}}


class ReplaySource:
    """A finished run's output directory (``telemetry.csv``; ``mission.toml`` for the
    path and the formation), at any mission time.

    Raises
    ------
    WebMapError
        No readable ``telemetry.csv`` with the columns ``t, id, x, y, psi``.
    """

    replay = True

    def __init__(self, out_dir: str | Path) -> None:
        out = Path(out_dir)
        tel = out / "telemetry.csv"
        if not tel.is_file():
            raise WebMapError(f"{out}: no telemetry.csv (is it the --out directory of "
                              f"'fleet sim' or 'fleet run'?)")
        try:
            with open(tel, newline="", encoding="utf-8") as fh:
                rows = list(csv.DictReader(fh))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise WebMapError(f"{tel}: cannot be read: {exc}") from None
        need = ("t", "id", "x", "y", "psi")
        if not rows or any(k not in rows[0] for k in need):
            raise WebMapError(f"{tel}: expected the columns {', '.join(need)} and at "
                              f"least one row")
        self.mission = None
        mfile = out / "mission.toml"
        if mfile.is_file():
            try:
                self.mission = load_mission(str(mfile))
            except MissionError:
                self.mission = None     # the map still shows the tracks
        self.scene = mission_scene(self.mission) if self.mission is not None else {
            "name": out.name, "path": None, "vehicle_paths": {}}
        self.cols: dict[int, dict[str, np.ndarray]] = {}
        by_id: dict[int, list[dict]] = {}
        try:
            for r in rows:
                by_id.setdefault(int(float(r["id"])), []).append(r)
        except ValueError as exc:
            raise WebMapError(f"{tel}: bad vehicle id: {exc}") from None
        names = ("t", "x", "y", "psi", "ye", "path_param", "coord_error")
        for vid, rs in by_id.items():
            c = {n: np.array([_num(r.get(n)) if _num(r.get(n)) is not None else np.nan
                              for r in rs], dtype=float) for n in names}
            c["mode"] = np.array([r.get("mode", "") for r in rs], dtype=object)
            self.cols[vid] = c
        self.ids = sorted(self.cols)
        taus = np.concatenate([c["path_param"] for c in self.cols.values()])
        taus = taus[np.isfinite(taus)]
        if self.mission is not None and taus.size:
            t_end = float(max(np.nanmax(c["t"]) for c in self.cols.values()))
            self.scene = mission_scene(self.mission, _widen(float(taus.min()),
                                                            float(taus.max())), t_end)
        self.scene_version = 0
        self.duration = float(max(np.nanmax(c["t"]) for c in self.cols.values()))
        ts = np.unique(np.concatenate([c["t"] for c in self.cols.values()]))
        ce = []
        for t in ts:
            vals = []
            for c in self.cols.values():
                k = np.searchsorted(c["t"], t, side="right") - 1
                if k >= 0 and math.isfinite(c["coord_error"][k]):
                    vals.append(abs(c["coord_error"][k]))
            ce.append(max(vals) if vals else np.nan)
        self.coord_t, self.coord_e = ts, np.array(ce)

    def close(self) -> None:
        pass

    def state(self, t: float | None = None) -> dict:
        t = self.duration if t is None else min(max(float(t), 0.0), self.duration)
        vehicles = []
        taus = {}
        for vid in self.ids:
            c = self.cols[vid]
            k = int(np.searchsorted(c["t"], t + 1e-9, side="right") - 1)
            if k < 0:
                continue
            j = int(np.searchsorted(c["t"], t - TRAIL_S, side="left"))
            step = max(1, (k + 1 - j) // TRAIL_POINTS)
            taus[vid] = _num(c["path_param"][k])
            vehicles.append({
                "id": vid, "x": _num(c["x"][k]), "y": _num(c["y"][k]),
                "psi": _num(c["psi"][k]), "mode": str(c["mode"][k]), "armed": None,
                "link": "replay", "xtrack_m": _num(c["ye"][k]),
                "path_param": taus[vid], "coord_error": _num(c["coord_error"][k]),
                "late_steps_share": None,
                "trail": [np.round(c["x"][j:k + 1:step], 3).tolist(),
                          np.round(c["y"][j:k + 1:step], 3).tolist()],
            })
        sel = self.coord_t <= t + 1e-9
        ct, ce = self.coord_t[sel], self.coord_e[sel]
        ok = np.isfinite(ce)
        ct, ce = ct[ok], ce[ok]
        if ct.size > COORD_POINTS:
            idx = np.linspace(0, ct.size - 1, COORD_POINTS).astype(int)
            ct, ce = ct[idx], ce[idx]
        return {"t": round(t, 3), "vehicles": vehicles, "scene_version": 0,
                "targets": _slots(self.mission, self.ids, t, taus),
                "coord": {"t": ct.tolist(), "err": ce.tolist()}}


# --------------------------------------------------------------------------------------
# The server
# --------------------------------------------------------------------------------------
def _page() -> bytes:
    return (resources.files("fleet") / "web" / "index.html").read_bytes()


def _plotly_js() -> bytes:
    return (Path(plotly.__file__).parent / "package_data" / "plotly.min.js").read_bytes()


class WebMap:
    """Serve the map of ``source`` on ``http://127.0.0.1:PORT/`` (a context manager).

    Parameters
    ----------
    source : LiveSource or ReplaySource
    port : int
        0: a free port (see :attr:`url`).
    host : str
        A loopback address only (127.0.0.1 or ::1 would be the choices; the project
        serves on 127.0.0.1).
    """

    def __init__(self, source, port: int = 0, host: str = "127.0.0.1") -> None:
        if host not in ("127.0.0.1", "localhost"):
            raise WebMapError(f"web map host {host!r}: only 127.0.0.1 is served")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise WebMapError(f"--web-port {port!r}: expected 0..65535")
        self.source = source
        page, js = _page(), _plotly_js()
        src = source

        def meta() -> bytes:
            return to_json({"scene": src.scene, "scene_version": src.scene_version,
                            "replay": bool(src.replay),
                            "duration": getattr(src, "duration", None),
                            "ids": list(src.ids), "palette": list(PALETTE),
                            "poll_ms": POLL_MS})

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, fmt, *args):     # quiet: the CLI prints its own lines
                pass

            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):       # noqa: N802 - the http.server interface
                u = urlparse(self.path)
                if u.path in ("/", "/index.html"):
                    return self._send(200, page, "text/html; charset=utf-8")
                if u.path == "/plotly.min.js":
                    return self._send(200, js, "application/javascript")
                if u.path == "/meta.json":
                    return self._send(200, meta(), "application/json")
                if u.path == "/state.json":
                    q = parse_qs(u.query)
                    t = None
                    if "t" in q:
                        t = _num(q["t"][0])
                        if t is None:
                            return self._send(400, b'{"error": "t: expected a number"}',
                                              "application/json")
                    try:
                        body = to_json(src.state(t))
                    except Exception as exc:  # noqa: BLE001 - the page shows it
                        return self._send(500, json.dumps({"error": str(exc)}).encode(),
                                          "application/json")
                    return self._send(200, body, "application/json")
                return self._send(404, b"not found", "text/plain")

        try:
            self.httpd = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        except OSError as exc:
            raise WebMapError(f"web map: cannot listen on 127.0.0.1:{port}: "
                              f"{exc.strerror or exc}") from None
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}/"
        self._thread = threading.Thread(target=self.httpd.serve_forever,
                                        kwargs={"poll_interval": 0.2},
                                        name="web-map", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=2.0)
        self.source.close()

    def __enter__(self) -> "WebMap":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
