"""The live map in the browser (fleet/web_map.py): ``fleet view`` of a finished run,
``fleet run --web`` and ``fleet watch --web`` of running fleets, served on 127.0.0.1 and
looked at in a real headless Chromium (Debian's package; the browser tests are skipped,
with the reason printed, where it is not installed). The screenshot is compared with
the telemetry: each vehicle's colour must be drawn where its telemetry puts it.
"""
from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from fleet.cli import main as fleet_main
from fleet.web_map import PALETTE, POLL_MS, ReplaySource, WebMap, WebMapError
from vehicle_sim.process import free_udp_port

ROOT = Path(__file__).resolve().parent.parent
PIPELINE = ROOT / "examples" / "fleet_pipeline.toml"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_browser = pytest.mark.skipif(
    CHROMIUM is None, reason="no Chromium on this machine (Debian package 'chromium'; "
                             ".ci/run installs it): the browser tests are skipped")
if CHROMIUM is None:
    print("tests/test_web_map.py: no Chromium found; the browser tests are skipped",
          file=sys.stderr)


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    return env


def _get(url: str, timeout: float = 5.0):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.status, r.read()


def _chromium(url: str, out_dir: Path, *, budget_ms: int, screenshot: Path | None = None
              ) -> str:
    """Load ``url`` headless (no network beyond loopback: the background services are
    off) and return the DOM after ``budget_ms`` of virtual time (or write a screenshot)."""
    args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--hide-scrollbars",
            f"--user-data-dir={out_dir / 'chromium-profile'}",
            "--force-device-scale-factor=1", "--window-size=1280,900",
            f"--virtual-time-budget={budget_ms}"]
    args += [f"--screenshot={screenshot}"] if screenshot else ["--dump-dom"]
    p = subprocess.run(args + [url], capture_output=True, text=True, timeout=90)
    assert p.returncode == 0, p.stderr[-2000:]
    return p.stdout


def _attr(dom: str, name: str) -> str:
    key = f'{name}="'
    i = dom.index(key) + len(key)
    return dom[i:dom.index('"', i)]


def _json_attr(dom: str, name: str):
    return json.loads(_attr(dom, name).replace("&quot;", '"'))


@pytest.fixture(scope="module")
def sim_out(tmp_path_factory):
    """A finished 60 s run of the pipeline fleet (fleet sim, in process)."""
    out = tmp_path_factory.mktemp("web") / "sim"
    rc = fleet_main(["sim", str(PIPELINE), "--out", str(out), "--duration", "60",
                     "--quiet", "--no-plots"])
    assert rc == 0
    return out


def _telemetry(out: Path) -> dict[int, list[dict]]:
    rows: dict[int, list[dict]] = {}
    with open(out / "telemetry.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(int(r["id"]), []).append(r)
    return rows


# --------------------------------------------------------------------------------------
# The replay source and the server, without a browser
# --------------------------------------------------------------------------------------
def test_replay_state_is_the_telemetry_at_that_time(sim_out):
    src = ReplaySource(sim_out)
    assert src.ids == [1, 2, 3]
    assert src.duration == pytest.approx(60.0)
    st = src.state(30.0)
    tel = _telemetry(sim_out)
    for v in st["vehicles"]:
        row = next(r for r in tel[v["id"]] if abs(float(r["t"]) - 30.0) < 1e-9)
        assert v["x"] == pytest.approx(float(row["x"]), abs=1e-6)
        assert v["y"] == pytest.approx(float(row["y"]), abs=1e-6)
        assert v["psi"] == pytest.approx(float(row["psi"]), abs=1e-6)
        assert v["mode"] == row["mode"] == "COORDINATED"
        # the trail ends at the vehicle and reaches back at most 60 s
        assert v["trail"][0][-1] == pytest.approx(v["x"], abs=1e-3)
    # three formation slots, each from the mission's formation at the mean parameter
    assert [s["id"] for s in st["targets"]] == [1, 2, 3]
    # the coordination error series stops at the asked time and is max |coord_error|
    assert max(st["coord"]["t"]) <= 30.0 + 1e-9
    last = max(abs(float(next(r for r in tel[i] if abs(float(r["t"]) - 30.0) < 1e-9)
                             ["coord_error"])) for i in (1, 2, 3))
    assert st["coord"]["err"][-1] == pytest.approx(last, rel=1e-6)
    # times outside the run are clamped to it
    assert src.state(-5.0)["t"] == 0.0 and src.state(1e9)["t"] == pytest.approx(60.0)


def test_replay_refuses_a_directory_without_telemetry(tmp_path):
    with pytest.raises(WebMapError, match="no telemetry.csv"):
        ReplaySource(tmp_path)
    (tmp_path / "telemetry.csv").write_text("a,b\n1,2\n")
    with pytest.raises(WebMapError, match="expected the columns t, id, x, y, psi"):
        ReplaySource(tmp_path)


def test_server_routes_and_errors(sim_out):
    with WebMap(ReplaySource(sim_out)) as m:
        assert m.url.startswith("http://127.0.0.1:")
        code, body = _get(m.url)
        assert code == 200 and b"/plotly.min.js" in body
        code, js = _get(m.url + "plotly.min.js")
        assert code == 200 and len(js) > 1_000_000          # served from the plotly package
        meta = json.loads(_get(m.url + "meta.json")[1])
        assert meta["replay"] is True and meta["ids"] == [1, 2, 3]
        assert meta["poll_ms"] == POLL_MS <= 500             # 2 Hz or more
        assert len(meta["scene"]["path"][0]) == 600
        st = json.loads(_get(m.url + "state.json?t=12.5")[1])
        assert st["t"] == 12.5 and len(st["vehicles"]) == 3
        with pytest.raises(urllib.error.HTTPError) as e:
            _get(m.url + "state.json?t=abc")
        assert e.value.code == 400 and b"t: expected a number" in e.value.read()
        with pytest.raises(urllib.error.HTTPError) as e:
            _get(m.url + "nothing-here")
        assert e.value.code == 404


def test_web_port_and_host_are_checked(sim_out):
    src = ReplaySource(sim_out)
    with pytest.raises(WebMapError, match="only 127.0.0.1"):
        WebMap(src, host="0.0.0.0")
    with WebMap(src) as m:
        with pytest.raises(WebMapError, match=f"cannot listen on 127.0.0.1:{m.port}"):
            WebMap(src, port=m.port)
    p = subprocess.run([sys.executable, "-m", "fleet", "view", str(sim_out), "--port",
                        "70000"], capture_output=True, text=True, env=_env(), timeout=60)
    assert p.returncode == 2 and "70000: expected a port number 0..65535" in p.stderr


# --------------------------------------------------------------------------------------
# In the browser
# --------------------------------------------------------------------------------------
def _hex(c: str) -> np.ndarray:
    return np.array([int(c[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)


@needs_browser
def test_replay_page_draws_each_vehicle_where_the_telemetry_says(sim_out, tmp_path):
    """`fleet view OUT` (a real process); the page at t = 40 s: its table has every
    vehicle at its telemetry position, and the screenshot has each vehicle's colour at
    the pixel that position maps to."""
    p = subprocess.Popen([sys.executable, "-m", "fleet", "view", str(sim_out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=_env())
    try:
        line = p.stdout.readline()
        assert line.startswith("web map: http://127.0.0.1:") and "replay of" in line
        url = line.split()[2] + "?t=40"
        dom = _chromium(url, tmp_path, budget_ms=3000)
        tel = {vid: next(r for r in rows if abs(float(r["t"]) - 40.0) < 1e-9)
               for vid, rows in _telemetry(sim_out).items()}
        rows = {int(m[0]): (float(m[1]), float(m[2])) for m in
                re.findall(r'data-vid="(\d+)" data-x="([^"]+)" data-y="([^"]+)"', dom)}
        assert sorted(rows) == [1, 2, 3]
        for vid, row in tel.items():
            assert rows[vid] == pytest.approx((float(row["x"]), float(row["y"])), abs=1e-6)
        assert _attr(dom, "data-t") == "40"
        drawn = {v[0]: (v[1], v[2]) for v in _json_attr(dom, "data-vehicles")}
        assert sorted(drawn) == [1, 2, 3]
        xr, yr = _json_attr(dom, "data-xrange"), _json_attr(dom, "data-yrange")
        left, top, w, h = _json_attr(dom, "data-plotbox")

        shot = tmp_path / "replay.png"
        _chromium(url, tmp_path, budget_ms=3000, screenshot=shot)
        img = mpimg.imread(str(shot))[:, :, :3] * 255.0
        for k, (vid, row) in enumerate(sorted(tel.items())):
            x, y = float(row["x"]), float(row["y"])
            assert drawn[vid][0] == pytest.approx(x, abs=1e-6)
            px = left + (x - xr[0]) / (xr[1] - xr[0]) * w
            py = top + (1.0 - (y - yr[0]) / (yr[1] - yr[0])) * h
            i, j = int(round(py)), int(round(px))
            patch = img[i - 3:i + 4, j - 3:j + 4].reshape(-1, 3)
            d = np.min(np.linalg.norm(patch - _hex(PALETTE[k]), axis=1))
            assert d < 40.0, (vid, (px, py), d)
    finally:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    assert p.returncode == 0


@needs_browser
def test_fleet_run_web_serves_a_live_map_that_updates(tmp_path):
    """`fleet run --web` of the pipeline fleet (three SITL processes, zenoh, MAVLink) at
    speed-up 2: the page shows the three vehicles, armed and COORDINATED, and redraws at
    4 Hz with the mission clock advancing; the run still writes its outputs."""
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "fleet", "run", str(PIPELINE), "--out",
                          str(out), "--duration", "40", "--speedup", "2", "--web",
                          "--base-port", "auto", "--no-plots", "--no-tlogs"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=_env())
    try:
        url = None
        deadline = time.monotonic() + 60
        err_lines = []
        while url is None and time.monotonic() < deadline:
            line = p.stderr.readline()
            if not line:
                break
            err_lines.append(line)
            if "live map at http://127.0.0.1:" in line:
                url = line.rsplit(" ", 1)[1].strip()
        assert url, "".join(err_lines)
        a = json.loads(_get(url + "state.json")[1])
        dom = _chromium(url, tmp_path, budget_ms=3000)
        b = json.loads(_get(url + "state.json")[1])
        assert [v["id"] for v in b["vehicles"]] == [1, 2, 3]
        assert b["t"] > a["t"]                          # the mission clock advances
        assert all(v["armed"] is True and v["mode"] == "COORDINATED" for v in b["vehicles"])
        assert all(len(v["trail"][0]) >= 2 for v in b["vehicles"])
        assert len(b["targets"]) == 3 and len(b["coord"]["t"]) >= 2
        for vid in (1, 2, 3):
            assert f'data-vid="{vid}"' in dom
        # 3 s of the page's clock at 4 Hz: at least 2 Hz of redraws, with the time moving
        assert int(_attr(dom, "data-updates")) >= 6
        assert float(_attr(dom, "data-t")) > a["t"]
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, stderr[-3000:]
    assert (out / "telemetry.csv").is_file()
    assert f"replay the map: fleet view {out}" in stdout


@needs_browser
def test_fleet_watch_web_of_a_running_vehicle(tmp_path):
    """`fleet watch --web` of one `auv-sitl` (its own process): the page's table shows it."""
    port = free_udp_port()
    v = subprocess.Popen([sys.executable, "-m", "vehicle_sim", "--id", "1", "--mavlink",
                          f"udpin:127.0.0.1:{port}"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, env=_env())
    w = None
    try:
        w = subprocess.Popen([sys.executable, "-m", "fleet", "watch", "--vehicles",
                              f"1=127.0.0.1:{port}", "--web", "--count", "120",
                              "--timeout", "20",
                              "--interval", "0.25"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             env=_env())
        line = w.stderr.readline()
        assert line.startswith("web map: http://127.0.0.1:") and "(live)" in line, line
        url = line.split()[2]
        deadline = time.monotonic() + 20
        st = json.loads(_get(url + "state.json")[1])
        while st["vehicles"][0]["link"] != "ok" and time.monotonic() < deadline:
            time.sleep(0.2)
            st = json.loads(_get(url + "state.json")[1])
        assert [x["id"] for x in st["vehicles"]] == [1] and st["vehicles"][0]["link"] == "ok"
        assert st["vehicles"][0]["x"] == 0.0 and st["vehicles"][0]["armed"] is False
        dom = _chromium(url, tmp_path, budget_ms=3000)
        assert 'data-vid="1" data-x="0" data-y="0"' in dom
        assert int(_attr(dom, "data-updates")) >= 6
    finally:
        for proc in (w, v):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
