"""The panel in real headless Chromium (Debian's, driven by Playwright) against ``mts-gcs serve --sitl 3``.

Chromium must be installed (``apt-get install -y chromium``, done by ``.ci/run``):
without it this test fails, it is never skipped.  The screenshot is written to
``tests/artifacts/panel_scenario2.png`` (and the test's tmp dir).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from gcs.geo.local_frame import GeoOrigin, LocalFrame

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "tests" / "artifacts"
SEEDS = (3, 5, 1)
#: scenario-2's geo.origin (CMAC): the frame the panel's map must reproduce
FRAME = LocalFrame(GeoOrigin(-35.363262, 149.165237, 584.0))  # a run that ends without detection (planner dead end) is retried with the next seed

MODES_AUTO = """() => [...document.querySelectorAll('#vehicle-table td.mode')]
                 .filter(td => td.textContent === 'AUTO').length === 3"""
RUN_OVER = """() => !!document.querySelector('#event-log li.detection')
                 || (window.mtsPanel.run && ['done', 'failed'].includes(window.mtsPanel.run.phase))"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(port: int, runs_dir: Path, *extra: str) -> subprocess.Popen[str]:
    exe = shutil.which("mts-gcs")
    cmd = [exe] if exe else [sys.executable, "-m", "gcs.cli.main"]
    return subprocess.Popen([*cmd, "serve", "--sitl", "3", "--port", str(port), "--speedup", "50",
                             "--runs-dir", str(runs_dir), *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=_env())


def _env() -> dict[str, str]:
    """This checkout first on the path (whatever checkout an editable install points at)."""
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": str(ROOT) + (os.pathsep + path if path else "")}


def _stop(proc: subprocess.Popen[str]) -> None:
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def _wait_healthy(url: str, proc: subprocess.Popen[str], timeout_s: float = 40.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        assert proc.poll() is None, f"mts-gcs serve exited with {proc.returncode}: {proc.stdout.read() if proc.stdout else ''}"
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url + "health", timeout=1.0).status_code == 200:
                return
        time.sleep(0.2)
    raise AssertionError(f"mts-gcs serve not answering at {url} after {timeout_s} s")


def _markers(page) -> dict[str, tuple[float, float, float, float]]:
    """Visible vehicle markers on the Leaflet map: name -> (lat, lon, x_m, y_m) as the panel placed them."""
    return page.evaluate("""() => Object.fromEntries([...document.querySelectorAll('#map .vehicle')]
        .filter(g => g.dataset.visible === '1')
        .map(g => [g.dataset.name, [Number(g.dataset.lat), Number(g.dataset.lon),
                                    Number(g.dataset.x), Number(g.dataset.y)]]))""")


def _looks_enabled(page, sel: str) -> bool:
    """Whether a button is enabled and drawn so (full opacity): a disabled one is greyed out."""
    return bool(page.evaluate("""(sel) => { const b = document.querySelector(sel), cs = getComputedStyle(b);
        return !b.disabled && Number(cs.opacity) === 1 && cs.cursor !== 'not-allowed'; }""", sel))


def _assert_run_shown(page) -> None:
    """During a run: its plan in the planner line, mission time as the one time base, Start greyed out."""
    status = page.inner_text("#plan-status")
    m = re.search(r"(\d+) segments? planned", status)
    assert m and int(m.group(1)) >= 1 and "no plan yet" not in status, status
    assert re.match(r"T\+\d+\.\d s · AUTO \d\d:\d\d:\d\dZ UTC", page.inner_text("#mission-clock"))
    times = page.eval_on_selector_all("#event-log li .t", "els => els.map(e => e.textContent.trim())")
    assert times and all(re.fullmatch(r"T(\+\d+\.\d s| –)", t) for t in times), times
    assert any(t.startswith("T+") for t in times), times  # the events since AUTO carry mission time
    assert "mission time" in page.inner_text("#mass-label") or "T+" in page.inner_text("#mass-label")
    assert page.is_disabled("#btn-start") and not _looks_enabled(page, "#btn-start")
    assert "a run is" in (page.get_attribute("#btn-start", "title") or "")


def _geodesic_m(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    from pyproj import Geod

    return float(Geod(ellps="WGS84").inv(a[1], a[0], b[1], b[0])[2])


def test_panel_in_headless_chromium_shows_three_moving_vehicles_auto_progress_and_the_detection(tmp_path: Path) -> None:
    assert Path(CHROMIUM).is_file(), f"{CHROMIUM} missing: install Debian's chromium (apt-get install -y chromium)"
    from playwright.sync_api import sync_playwright

    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    proc = _serve(port, tmp_path / "runs")
    try:
        _wait_healthy(url, proc)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            page.wait_for_selector("#scenario option[value='scenario-2']", state="attached")
            page.select_option("#scenario", "scenario-2")
            page.wait_for_selector("#map path.obstacle", state="attached")
            # the Leaflet map: a scale bar, a graticule (no --tiles), the lat/lon under the cursor
            assert page.query_selector("#map .leaflet-control-scale") is not None
            assert page.eval_on_selector_all("#map path.graticule", "els => els.length") >= 4
            box = page.query_selector("#map").bounding_box()
            page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            readout = page.inner_text("#latlon-readout")
            assert readout.endswith("E") and "° S" in readout, readout  # scenario-2 lies at CMAC, Canberra
            # a refused command is shown, naming the field
            page.fill("#seed", "-1")
            page.click("#btn-plan")
            page.wait_for_selector("#error:not(.hidden)", timeout=10_000)
            banner = page.inner_text("#error-text")
            assert "POST /plans refused (422)" in banner and "body.seed" in banner, banner
            page.click("#error-close")
            detected = False
            for seed in SEEDS:
                page.fill("#seed", str(seed))
                page.wait_for_function("() => !document.querySelector('#btn-start').disabled", timeout=30_000)
                page.click("#btn-start")
                page.wait_for_function(MODES_AUTO, timeout=60_000)
                before = _markers(page)
                page.wait_for_timeout(2000)
                after = _markers(page)
                assert set(before) == set(after) == {"leader", "follower_1", "follower_2"}
                moved = {n: _geodesic_m(before[n], after[n]) for n in before}  # on the ellipsoid, from lat/lon
                assert all(d > 100.0 for d in moved.values()), moved  # ~57 m/s x 50 speed-up
                # the markers stand where the local frame puts the vehicles' positions (the JS fit, < 0.05 m)
                for n, (lat, lon, x, y) in after.items():
                    assert _geodesic_m((lat, lon), FRAME.to_wgs84(x, y)) < 0.05, (n, lat, lon, x, y)
                missions = page.eval_on_selector_all("#vehicle-table td.mission .mtext", "els => els.map(e => e.textContent)")
                assert len(missions) == 3
                for text in missions:  # progress in plan time, comparable between vehicles (not item indices)
                    assert re.fullmatch(r"\d{1,3}%", text) and 0 <= int(text[:-1]) <= 100, missions
                pcts = [int(t[:-1]) for t in missions]
                assert max(pcts) - min(pcts) <= 25, missions  # the three fly level with one plan
                _assert_run_shown(page)
                assert page.eval_on_selector_all("#map path.planned", "els => els.length") >= 3
                if seed == SEEDS[0]:  # abort asks first; cancelling keeps the run going
                    page.click("#btn-abort")
                    assert page.is_visible("#confirm-abort")
                    page.click("#abort-cancel")
                    page.wait_for_timeout(500)
                    assert not page.is_visible("#confirm-abort")
                    assert page.evaluate("() => window.mtsPanel.run.end_reason") != "aborted by the operator"
                page.wait_for_function(RUN_OVER, timeout=150_000)
                if page.query_selector("#event-log li.detection") is not None:
                    detected = True
                    break
            assert detected, f"no detection with seeds {SEEDS}: " + page.inner_text("#event-log")[-2000:]
            log = page.inner_text("#event-log li.detection")
            assert "target detected by" in log
            page.wait_for_selector("#target-marker", state="attached", timeout=10_000)
            page.wait_for_timeout(500)
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            for path in (tmp_path / "panel_scenario2.png", ARTIFACTS / "panel_scenario2.png"):
                page.screenshot(path=str(path))
                assert path.stat().st_size > 20_000
            state = page.evaluate("() => ({frames: window.mtsPanel.frames, dropped: window.mtsPanel.dropped})")
            assert state["frames"] > 50 and state["dropped"] == 0, state
            # after the run: Start is enabled (and looks it); a new run clears the last one's log and target
            page.wait_for_function("() => !document.querySelector('#btn-start').disabled", timeout=60_000)
            assert _looks_enabled(page, "#btn-start")
            page.click("#btn-start")
            page.wait_for_function("() => document.querySelector('#btn-start').disabled", timeout=10_000)
            assert not _looks_enabled(page, "#btn-start")
            page.wait_for_function("() => [...document.querySelectorAll('#event-log li')]"
                                   ".some(li => li.textContent.includes('starting'))", timeout=10_000)
            assert page.query_selector("#event-log li.detection") is None
            assert page.query_selector("#target-marker") is None
            assert page.eval_on_selector_all("#event-log li.run_end", "els => els.length") == 0
            page.click("#btn-abort")
            page.click("#abort-confirm")
            page.wait_for_function("() => !document.querySelector('#btn-start').disabled", timeout=90_000)
            # 1400 px wide: nothing of the vehicle table is cut off (the side panel goes below the map)
            page.set_viewport_size({"width": 1400, "height": 900})
            page.wait_for_timeout(300)
            right = page.evaluate("""() => { const th = [...document.querySelectorAll('#vehicle-table th')].pop();
                const r = th.getBoundingClientRect(), a = document.querySelector('aside');
                return [th.textContent, r.right, a.getBoundingClientRect().right, a.scrollWidth - a.clientWidth]; }""")
            assert right[0] == "upload" and right[1] <= min(right[2], 1400) + 0.5 and right[3] <= 0, right
            assert errors == [], errors
            browser.close()
    finally:
        _stop(proc)


def test_panel_with_a_server_token_gets_live_frames_only_once_the_token_is_entered(tmp_path: Path) -> None:
    assert Path(CHROMIUM).is_file(), f"{CHROMIUM} missing: install Debian's chromium (apt-get install -y chromium)"
    from playwright.sync_api import sync_playwright

    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    proc = _serve(port, tmp_path / "runs", "--token", "panel-s3cret/+")
    try:
        _wait_healthy(url, proc)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            page.wait_for_selector("#token-box:not(.hidden)")
            # no token: the server closes the live socket with 1008 and the panel says so
            page.wait_for_function("() => window.mtsPanel.liveClose === 1008", timeout=10_000)
            assert page.inner_text("#conn") == "live: token?"
            assert page.evaluate("() => window.mtsPanel.frames") == 0
            page.fill("#token", "wrong-token")
            page.locator("#token").blur()
            page.wait_for_timeout(1500)
            assert page.evaluate("() => window.mtsPanel.frames") == 0
            page.fill("#token", "panel-s3cret/+")
            page.locator("#token").blur()  # change: the panel reconnects with the token
            page.wait_for_function("() => window.mtsPanel.frames > 5", timeout=10_000)
            assert page.inner_text("#conn") == "live"
            page.wait_for_selector("#event-log li.server", state="attached", timeout=5_000)
            assert errors == [], errors
            browser.close()
    finally:
        _stop(proc)


LOST_ROW = """() => { const tr = document.querySelector('#vehicle-table tr[data-name="follower_1"]');
                      return tr && tr.classList.contains('lost') && tr.querySelector('td.link').textContent === 'lost'
                        && document.querySelector('#map .vehicle[data-name="follower_1"]').classList.contains('lost'); }"""
BACK_ROW = """() => { const tr = document.querySelector('#vehicle-table tr[data-name="follower_1"]');
                      return !tr.classList.contains('lost') && tr.querySelector('td.link').textContent === 'up'
                        && !!document.querySelector('#event-log li.link_regained'); }"""


def test_panel_shows_a_cut_link_in_the_table_map_and_log_and_the_altitude(tmp_path: Path) -> None:
    """``demo --cut-vehicle 1`` as the panel shows it: row and marker marked lost, then up again."""
    assert Path(CHROMIUM).is_file(), f"{CHROMIUM} missing: install Debian's chromium (apt-get install -y chromium)"
    from playwright.sync_api import sync_playwright
    from webtest_helpers import LiveServer, targetless_scenario2

    from web.fleet import LinkCut, SitlFleetProvider
    from web.settings import Settings

    fleet = SitlFleetProvider(speedup=20.0, seed=1, cut=LinkCut(vehicle=1, at_wall_s=1.0, duration_s=5.0))
    with LiveServer(Settings(runs_dir=tmp_path / "runs", run_figures=False), fleet) as srv, \
            httpx.Client(base_url=srv.url, timeout=20) as http, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1600, "height": 900})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(srv.url)
        page.wait_for_function("() => window.mtsPanel.frames > 0")
        sid = http.post("/scenarios", json=targetless_scenario2()).json()["id"]
        assert http.post("/run", json={"scenario_id": sid, "seed": 1}).status_code == 202
        page.wait_for_function(MODES_AUTO, timeout=60_000)
        alts = page.eval_on_selector_all("#vehicle-table td.alt", "els => els.map(e => e.textContent)")
        assert all(a.endswith(" m") and 60 <= float(a[:-2]) <= 200 for a in alts), alts
        page.wait_for_function(LOST_ROW, timeout=20_000)
        assert "follower_1: link cut for 5 s" in page.inner_text("#event-log li.link_cut")
        assert len(page.query_selector_all("#vehicle-table tr.lost")) == 1  # only the cut vehicle
        page.wait_for_function(BACK_ROW, timeout=20_000)
        assert "follower_1: link regained" in page.inner_text("#event-log li.link_regained")
        assert http.post("/run/abort").status_code == 200
        assert errors == [], errors
        browser.close()


def test_panel_map_with_a_tile_url_requests_tiles_from_it_and_draws_no_graticule(tmp_path: Path) -> None:
    """``serve --tiles URL``: Leaflet asks the URL template for tiles (here nobody answers: nothing leaves the host)."""
    assert Path(CHROMIUM).is_file(), f"{CHROMIUM} missing: install Debian's chromium (apt-get install -y chromium)"
    from playwright.sync_api import sync_playwright
    from webtest_helpers import LiveServer

    from web.fleet import SitlFleetProvider
    from web.settings import Settings

    tiles = "http://127.0.0.1:9/tiles/{z}/{x}/{y}.png"  # port 9 (discard): refused at once, offline-safe
    with LiveServer(Settings(runs_dir=tmp_path / "runs", run_figures=False, tiles_url=tiles),
                    SitlFleetProvider(speedup=20.0)) as srv, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(srv.url)
        page.wait_for_selector("#map path.obstacle", state="attached", timeout=20_000)
        page.wait_for_selector("#map img.leaflet-tile", state="attached", timeout=10_000)
        srcs = page.eval_on_selector_all("#map img.leaflet-tile", "els => els.map(e => e.src)")
        assert srcs and all(s.startswith("http://127.0.0.1:9/tiles/") and s.endswith(".png") for s in srcs), srcs[:3]
        assert page.eval_on_selector_all("#map path.graticule", "els => els.length") == 0
        assert page.query_selector("#map .leaflet-control-scale") is not None
        assert errors == [], errors
        browser.close()


def test_panel_and_swagger_ui_run_under_the_csp_without_a_violation(tmp_path: Path) -> None:
    """The CSP (no inline script or style) breaks nothing: the panel fills its table, Swagger UI its operations."""
    assert Path(CHROMIUM).is_file(), f"{CHROMIUM} missing: install Debian's chromium (apt-get install -y chromium)"
    from playwright.sync_api import sync_playwright

    port = _free_port()
    proc = _serve(port, tmp_path / "runs", "--docs")
    url = f"http://127.0.0.1:{port}/"
    try:
        _wait_healthy(url, proc)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                for path, selector in (("", "#vehicle-table tbody tr"), ("docs", ".opblock")):
                    page = browser.new_page()
                    refused: list[str] = []
                    page.on("console", lambda m, r=refused: r.append(m.text) if "Content Security" in m.text else None)
                    page.goto(url + path)
                    page.wait_for_selector(selector, timeout=30_000)
                    page.wait_for_timeout(1000)  # late scripts and styles
                    assert page.locator(selector).count() >= 3, path
                    assert not refused, f"/{path}: {refused[:3]}"
                    page.close()
            finally:
                browser.close()
    finally:
        _stop(proc)
