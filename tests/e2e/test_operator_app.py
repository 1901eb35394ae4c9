"""The operator's app in a real browser, against a real ground station and a simulated drone.

One station serves the whole module; the tests walk the screens in order (live, sightings, tuning,
map, then a viewer's login) and save a screenshot of each.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sqlite3
import time
import xml.etree.ElementTree as ET
from typing import Any

import httpx
import pytest

from tests.e2e.conftest import Offline, Shots, Station, login, new_context

pytestmark = pytest.mark.e2e

TIMEOUT_MS = 20_000


def _number(page: Any, expression: str) -> float:
    return float(page.evaluate(expression))


def test_live_feed_updates_and_draws_boxes(engineer_page: Any, station: Station, shots: Shots) -> None:
    page = engineer_page
    page.goto(f"{station.url}/#live")
    feed = "document.querySelector('sl-live-feed')"
    page.wait_for_function(f"Number({feed}.dataset.frameCount) > 0", timeout=TIMEOUT_MS)
    first = _number(page, f"Number({feed}.dataset.frameCount)")
    page.wait_for_function(f"Number({feed}.dataset.frameCount) >= {first + 5}", timeout=TIMEOUT_MS)
    # The simulated detector fires every 2 s: a frame with a box drawn over it.
    page.wait_for_function(f"Number({feed}.dataset.boxes) >= 1", timeout=TIMEOUT_MS)
    assert not page.locator(".feed-stale").is_visible()
    hud = page.locator("sl-hud")
    assert hud.get_attribute("data-drone") == "1"
    for field, pattern in (("link", "heartbeat"), ("battery", "V"), ("position", "°")):
        page.locator(f'sl-hud [data-field="{field}"]').filter(has_text=pattern).wait_for(timeout=TIMEOUT_MS)
    assert page.locator("sl-drone-card[data-drone-id='1']").count() == 1
    shots.take(page, "live")
    page.locator(".toggle-boxes").uncheck()
    page.wait_for_function(f"{feed}.dataset.boxes === '0'", timeout=TIMEOUT_MS)
    page.locator(".toggle-boxes").check()


def test_sighting_listed_within_2s_reviewed_and_exported(
    engineer_page: Any, station: Station, shots: Shots
) -> None:
    page = engineer_page
    page.goto(f"{station.url}/#sightings")
    # A row that arrived over the live socket: shown at most 2 s after the frame was captured.
    live_row = """() => [...document.querySelectorAll('.sighting-rows li')].some(
        (li) => Number(li.dataset.shownAt) - Date.parse(li.dataset.time) < 2000)"""
    page.wait_for_function(live_row, timeout=TIMEOUT_MS)
    banner = page.locator("sl-alert-banner")
    banner.wait_for(state="visible", timeout=TIMEOUT_MS)
    before = int(banner.get_attribute("data-count") or "0")
    assert before >= 1
    oldest = banner.get_attribute("data-oldest")
    assert oldest
    page.locator(".alert-ack").click()
    # Acknowledging clears every pending alert; sightings that arrive after the click raise new ones.
    page.wait_for_function(
        """(oldest) => { const b = document.querySelector('sl-alert-banner');
                         return b.hidden || b.dataset.oldest !== oldest; }""",
        arg=oldest,
        timeout=TIMEOUT_MS,
    )

    # New sightings keep arriving at the top: hold on to one row by its id.
    sighting_id = page.locator(".sighting-rows li").first.get_attribute("data-id")
    assert sighting_id
    page.locator(f'.sighting-rows li[data-id="{sighting_id}"]').dispatch_event("click")
    page.locator(f'.sighting-rows li[data-id="{sighting_id}"][data-selected]').wait_for(timeout=TIMEOUT_MS)
    page.locator(".sighting-rows").press("c")
    page.locator(f'.sighting-rows li[data-id="{sighting_id}"][data-status="confirmed"]').wait_for(
        timeout=TIMEOUT_MS
    )
    page.locator(".sighting-rows").press("n")
    page.locator(".note-input").fill("two people by the gate")
    page.locator(".note-input").press("Enter")
    page.locator(f'.sighting-rows li[data-id="{sighting_id}"] .note').filter(
        has_text="two people by the gate"
    ).wait_for(timeout=TIMEOUT_MS)
    # In the database, as the station stored it.
    with sqlite3.connect(station.data_dir / "searchlight.sqlite3") as db:
        status, reviewer, note = db.execute(
            "SELECT status, reviewer, note FROM sightings WHERE id = ?", (sighting_id,)
        ).fetchone()
    assert (status, reviewer, note) == ("confirmed", "eng", "two people by the gate")
    shots.take(page, "sightings")

    parsed: dict[str, Any] = {}
    for fmt in ("csv", "geojson", "kml", "gpx"):
        with page.expect_download(timeout=TIMEOUT_MS) as info:
            page.locator(f'.exports a[data-format="{fmt}"]').click()
        parsed[fmt] = info.value.path().read_text(encoding="utf-8")
    rows = list(csv.DictReader(io.StringIO(parsed["csv"])))
    assert any(sighting_id in row.values() for row in rows)
    features = json.loads(parsed["geojson"])["features"]
    assert features and all(f["geometry"]["type"] == "Point" for f in features)
    kml = ET.fromstring(parsed["kml"])
    assert kml.findall(".//{http://www.opengis.net/kml/2.2}Placemark")
    gpx = ET.fromstring(parsed["gpx"])
    assert gpx.findall(".//{http://www.topografix.com/GPX/1/1}wpt")


def test_tuning_changes_the_agent_refusal_keeps_old_value_plot_and_step(
    engineer_page: Any, station: Station, shots: Shots
) -> None:
    page = engineer_page
    page.goto(f"{station.url}/#tuning")
    control = page.locator('sl-gain-control[data-name="RLL_RATE_P"]')
    page.wait_for_function(
        """document.querySelector('sl-gain-control[data-name="RLL_RATE_P"]').dataset.value !== ''""",
        timeout=TIMEOUT_MS,
    )
    assert control.locator(".gain-slider").get_attribute("max") == "1"  # from the agent's table

    control.locator(".gain-slider").fill("0.2")
    control.locator('.gain-state[data-state="applied"]').wait_for(timeout=TIMEOUT_MS)
    assert math.isclose(station.tap.read_param("RLL_RATE_P"), 0.2, rel_tol=1e-6)

    number = control.locator(".gain-number")
    number.fill("1.5")
    number.press("Enter")
    refused = control.locator('.gain-state[data-state="refused"]')
    refused.wait_for(timeout=TIMEOUT_MS)
    assert "outside" in (refused.text_content() or "")
    page.locator("body").click(position={"x": 5, "y": 5})  # leave the field: it shows the drone's value
    page.wait_for_function(
        """document.querySelector('sl-gain-control[data-name="RLL_RATE_P"] .gain-number').value === '0.2'""",
        timeout=TIMEOUT_MS,
    )
    assert math.isclose(station.tap.read_param("RLL_RATE_P"), 0.2, rel_tol=1e-6)

    # The plot is fed with PID_TUNING at 20 Hz or more (the page asks the drone for 25 Hz).
    plot = "document.querySelector('sl-pid-plot')"
    page.wait_for_function(
        f"Number({plot}.dataset.samples) > 60 && Number({plot}.dataset.rateHz) >= 20", timeout=TIMEOUT_MS
    )

    page.locator(".step-axis").select_option("yaw")
    page.locator(".step-run").click()
    page.locator('.step-metrics[data-state="done"]').wait_for(timeout=TIMEOUT_MS)
    for field in ("rise", "overshoot", "settle"):
        assert page.locator(f'.step-metrics [data-field="{field}"]').text_content() != "–"

    page.locator(".set-name").fill("bench-a")
    page.locator(".set-save").click()
    control.locator(".gain-slider").fill("0.3")
    control.locator('.gain-state[data-state="applied"]').wait_for(timeout=TIMEOUT_MS)
    rll_rate_p = "document.querySelector('sl-gain-control[data-name=\"RLL_RATE_P\"]')"
    page.wait_for_function(f"Number({rll_rate_p}.dataset.value).toFixed(4) === '0.3000'")
    page.locator(".set-list").select_option("bench-a")
    page.locator(".set-restore").click()
    page.locator(".set-message").filter(has_text="restored “bench-a”").wait_for(timeout=TIMEOUT_MS)
    assert math.isclose(station.tap.read_param("RLL_RATE_P"), 0.2, rel_tol=1e-6)
    page.locator(".plot-axis").select_option("yaw")
    shots.take(page, "tuning", full_page=True)


def test_map_shows_drone_and_pins_and_follows_selection(
    engineer_page: Any, station: Station, shots: Shots, offline: Offline
) -> None:
    page = engineer_page
    page.goto(f"{station.url}/#map")
    frame = page.locator(".map-frame")
    frame.wait_for(state="visible", timeout=TIMEOUT_MS)
    assert frame.get_attribute("src") == f"http://127.0.0.1:{station.map_port}/"
    page.frame_locator(".map-frame").locator("canvas").first.wait_for(timeout=TIMEOUT_MS)
    api = station.api()
    deadline = time.monotonic() + 20
    info: dict[str, Any] = {}
    while time.monotonic() < deadline:
        info = api.get("/api/map").json()
        if info["clients"] >= 1 and 1 in info["drones"] and info["pins"] >= 1:
            break
        time.sleep(0.2)
    assert info["clients"] >= 1 and 1 in info["drones"] and info["pins"] >= 1, info
    page.locator("#map-drones li").filter(has_text="°").first.wait_for(timeout=TIMEOUT_MS)

    page.goto(f"{station.url}/#sightings")
    chosen = page.locator(".sighting-rows li").nth(1).get_attribute("data-id")
    # Rows keep arriving at the top: click the element itself, not the point where it was a moment ago.
    # The first click right after switching screens can land before the list has re-rendered; an
    # operator would click again, and so does the test (at most every 2 s, within 10 s).
    deadline = time.monotonic() + 10
    next_click = 0.0
    while time.monotonic() < deadline and api.get("/api/map").json()["selected"] != chosen:
        if time.monotonic() >= next_click:
            page.locator(f'.sighting-rows li[data-id="{chosen}"]').dispatch_event("click")
            next_click = time.monotonic() + 2.0
        time.sleep(0.1)
    assert api.get("/api/map").json()["selected"] == chosen
    page.goto(f"{station.url}/#map")
    page.locator("#map-selected").filter(has_text=str(chosen)).wait_for(timeout=TIMEOUT_MS)
    page.wait_for_timeout(1500)  # let the scene draw (WebGL in software) before the picture
    shots.take(page, "map")
    assert offline.attempted == [], f"requests left this machine: {offline.attempted}"


def test_viewer_cannot_reach_tuning(browser: Any, station: Station, shots: Shots, offline: Offline) -> None:
    context = new_context(browser, offline)
    try:
        page = context.new_page()
        login(page, station.url, "view")
        assert page.locator('.tabs a[data-screen="tuning"]').is_hidden()
        page.goto(f"{station.url}/#tuning")
        page.locator("#screen-tuning .forbidden").wait_for(state="visible", timeout=TIMEOUT_MS)
        assert page.locator("sl-gain-control").count() == 0
        assert page.locator("sl-tuning-panel").count() == 0
        status = page.evaluate(
            """fetch('/api/drones/1/params/RLL_RATE_P', {method: 'PUT',
                 headers: {'content-type': 'application/json'}, body: JSON.stringify({value: 0.5})})
               .then((r) => r.status)"""
        )
        assert status == 403
        shots.take(page, "viewer-tuning")
    finally:
        context.close()
    r = httpx.get(f"{station.url}/api/sightings", params={"limit": 1})
    assert r.status_code == 401  # and nobody is let in without a login
