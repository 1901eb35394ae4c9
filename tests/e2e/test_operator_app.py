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
import zipfile
from typing import Any

import httpx
import pytest

from tests.conftest import wait_until
from tests.e2e.conftest import TIMEOUT_MS, Offline, Shots, Station, login, new_context

pytestmark = pytest.mark.e2e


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
    # One heading: the card and the HUD show the station's heading_deg, drawn from the same state.
    page.locator('sl-hud [data-field="heading"]').filter(has_text="° (compass)").wait_for(timeout=TIMEOUT_MS)
    headings = """() => [`sl-drone-card[data-drone-id="1"] [data-field="heading"]`,
        'sl-hud [data-field="heading"]', 'sl-hud [data-field="heading-tape"]'
        ].map((s) => document.querySelector(s).textContent)"""
    card, hud, tape = page.evaluate(headings)
    assert card == hud and card.endswith("° (compass)"), (card, hud)
    assert tape == card.removesuffix(" (compass)")

    def off_station() -> float:  # the page a moment behind the station: read the page, then ask
        shown = int(page.evaluate(headings)[0].removesuffix("° (compass)"))
        off = abs(shown - station.api().get("/api/drones/1").json()["heading_deg"])
        return min(off % 360, 360 - off % 360)

    # The hovering drone barely turns: within a few readings the page shows the station's heading.
    wait_until(lambda: off_station() < 5, what="the page's heading matching the station's", timeout_s=60)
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

    # One uncertainty, the same text in the list, the detail view and all four exports.
    label = page.locator(f'.sighting-rows li[data-id="{sighting_id}"] .uncertainty').text_content() or ""
    assert label.startswith("±") and label.endswith("m (95 %)"), label
    assert page.locator('sl-sighting-detail [data-field="uncertainty"]').text_content() == label
    assert next(r for r in rows if r["id"] == sighting_id)["uncertainty"] == label
    assert next(f for f in features if f["id"] == sighting_id)["properties"]["uncertainty"] == label
    kml_ns, gpx_ns = "{http://www.opengis.net/kml/2.2}", "{http://www.topografix.com/GPX/1/1}"
    mark = next(m for m in kml.iter(f"{kml_ns}Placemark") if m.get("id") == f"sighting-{sighting_id}")
    assert label in (mark.findtext(f"{kml_ns}description") or "")
    descriptions = [w.findtext(f"{gpx_ns}desc") or "" for w in gpx.iter(f"{gpx_ns}wpt")]
    assert label in next(d for d in descriptions if sighting_id in d)


def test_sighting_detail_shows_the_whole_frame_with_its_box(
    engineer_page: Any, station: Station, shots: Shots
) -> None:
    page = engineer_page
    page.goto(f"{station.url}/#sightings")
    api = station.api()
    deadline = time.monotonic() + 30
    framed: list[dict[str, Any]] = []
    while time.monotonic() < deadline and len(framed) < 3:
        framed = [
            s for s in api.get("/api/sightings", params={"limit": 50}).json()["items"] if s["has_frame"]
        ]
        time.sleep(0.3)
    assert len(framed) >= 3, "the agent's sightings arrive with their whole frame"
    chosen = framed[1]
    page.locator(f'.sighting-rows li[data-id="{chosen["id"]}"]').dispatch_event("click")
    detail = page.locator(f'sl-sighting-detail[data-id="{chosen["id"]}"][data-image="frame"]')
    detail.wait_for(timeout=TIMEOUT_MS)
    page.locator("sl-sighting-detail .detail-box").wait_for(state="visible", timeout=TIMEOUT_MS)

    # The whole frame, not the crop: its natural size is the frame's, and the box sits where the
    # detector put it, in the frame's pixels.
    frame = api.get(f"/api/sightings/{chosen['id']}/frame.jpg")
    assert frame.status_code == 200 and frame.headers["content-type"] == "image/jpeg"
    natural = page.evaluate(
        "(() => { const i = document.querySelector('.detail-frame'); "
        "return [i.naturalWidth, i.naturalHeight]; })()"
    )
    crop = page.evaluate(
        """fetch(document.querySelector('.detail-frame').src.replace('frame.jpg', 'snapshot.jpg'))
             .then((r) => r.blob()).then(createImageBitmap).then((b) => [b.width, b.height])"""
    )
    assert natural[0] > crop[0] and natural[1] > crop[1], (natural, crop)
    shown = page.locator("sl-sighting-detail .detail-picture").bounding_box()
    box = page.locator("sl-sighting-detail .detail-box").bounding_box()
    assert shown and box
    scale = shown["width"] / natural[0]
    assert math.isclose(box["x"] - shown["x"], chosen["box"]["x1"] * scale, abs_tol=4)
    assert math.isclose(box["width"], (chosen["box"]["x2"] - chosen["box"]["x1"]) * scale, abs_tol=6)

    facts = {
        f: page.locator(f'sl-sighting-detail [data-field="{f}"]').text_content() or ""
        for f in ("time", "drone", "altitude", "score", "position", "uncertainty")
    }
    assert str(time.gmtime().tm_year) in facts["time"] and ":" in facts["time"], facts  # date and time
    assert facts["drone"] == f"drone {chosen['drone_id']}"
    assert facts["score"].startswith(f"{round(chosen['score'] * 100)} %")
    assert facts["position"] != "–" and facts["uncertainty"].startswith("±"), facts
    shots.take(page, "sighting-detail")

    # Next and previous walk the list in its order.
    ids = page.evaluate("document.querySelector('sl-sightings-list').ids")
    at = ids.index(chosen["id"])
    page.locator(".detail-next").click()
    page.locator(f'sl-sighting-detail[data-id="{ids[at + 1]}"]').wait_for(timeout=TIMEOUT_MS)
    page.locator(".detail-previous").click()
    page.locator(f'sl-sighting-detail[data-id="{chosen["id"]}"]').wait_for(timeout=TIMEOUT_MS)


def test_send_to_team_downloads_one_kmz_with_the_snapshot(engineer_page: Any, station: Station) -> None:
    page = engineer_page
    page.goto(f"{station.url}/#sightings")
    api = station.api()

    def placed() -> list[dict[str, Any]]:
        items = api.get("/api/sightings", params={"limit": 50}).json()["items"]
        return [s for s in items if s["has_snapshot"] and (s["position"] or {}).get("lat_deg") is not None]

    chosen = wait_until(placed, what="a sighting with a latitude/longitude and a snapshot")[0]
    where = chosen["position"]
    page.locator(f'.sighting-rows li[data-id="{chosen["id"]}"]').dispatch_event("click")
    page.locator(f'sl-sighting-detail[data-id="{chosen["id"]}"]').wait_for(timeout=TIMEOUT_MS)
    share = page.locator("sl-sighting-detail .detail-share")
    assert share.get_attribute("aria-disabled") == "false" and share.is_visible()
    with page.expect_download(timeout=TIMEOUT_MS) as info:
        share.click()
    download = info.value
    assert download.suggested_filename == f"sighting-{chosen['id']}.kmz"
    with zipfile.ZipFile(download.path()) as kmz:
        assert kmz.namelist() == ["doc.kml", "files/snapshot.jpg"]
        snapshot = kmz.read("files/snapshot.jpg")
        doc = ET.fromstring(kmz.read("doc.kml"))
    assert snapshot == api.get(f"/api/sightings/{chosen['id']}/snapshot.jpg").content
    kml_ns = "{http://www.opengis.net/kml/2.2}"
    [mark] = doc.iter(f"{kml_ns}Placemark")
    lon, lat, _ = (float(v) for v in (mark.findtext(f".//{kml_ns}coordinates") or "").split(","))
    assert (lat, lon) == pytest.approx((where["lat_deg"], where["lon_deg"]), abs=1e-8)
    data = {d.get("name"): d.findtext(f"{kml_ns}value") for d in mark.iter(f"{kml_ns}Data")}
    assert float(data["radius95_m"] or "nan") == pytest.approx(where["radius_m"])
    # The balloon says what the detail view says: the same uncertainty, and shows the snapshot.
    label = page.locator('sl-sighting-detail [data-field="uncertainty"]').text_content() or ""
    description = mark.findtext(f"{kml_ns}description") or ""
    assert label.startswith("±") and label in description and 'src="files/snapshot.jpg"' in description


def _saved_params(station: Station) -> bytes | None:
    path = station.agent_dir / "params.json"
    return path.read_bytes() if path.exists() else None


# The plot is fed with PID_TUNING faster than the drone's own default (SR_PID_HZ 10): the page's
# request for 25 Hz took effect. 25 Hz itself is not asserted: a loaded machine sends fewer.
PLOT_FED_BY_REQUEST = """() => { const plot = document.querySelector('sl-pid-plot');
    return Number(plot.dataset.samples) > 60 && Number(plot.dataset.rateHz) > 12; }"""


def _wait_stream_quiet(station: Station, key: str, quiet_s: float = 1.5, timeout_s: float = 60.0) -> None:
    """Until no ``key`` message has passed the tap for ``quiet_s``."""
    deadline = time.monotonic() + timeout_s
    last, since = station.tap.count(key), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.1)
        now = station.tap.count(key)
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
    raise AssertionError(f"{key} kept arriving for {timeout_s:g} s")


def test_opening_and_leaving_tuning_leaves_saved_parameters_unchanged(
    engineer_page: Any, station: Station
) -> None:
    page = engineer_page
    page.goto(f"{station.url}/#live")
    _wait_stream_quiet(station, "agent:PID_TUNING")  # nobody asked for it yet: GCS_PID_MASK is 0
    saved, sets = _saved_params(station), station.tap.count("gcs:PARAM_SET")

    page.goto(f"{station.url}/#tuning")
    page.wait_for_function(PLOT_FED_BY_REQUEST, timeout=TIMEOUT_MS)
    page.goto(f"{station.url}/#live")
    _wait_stream_quiet(station, "agent:PID_TUNING")  # released when the screen closed

    assert station.tap.count("gcs:PARAM_SET") == sets
    assert _saved_params(station) == saved
    assert station.tap.read_param("GCS_PID_MASK") == 0
    assert station.tap.read_param("SR_PID_HZ") == 10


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

    page.wait_for_function(PLOT_FED_BY_REQUEST, timeout=TIMEOUT_MS)

    page.locator(".step-axis").select_option("yaw")
    page.locator(".step-run").click()
    page.locator(".step-confirm").click()  # the page asks first; on the bench (BENCH_MODE) it runs
    page.locator('.step-metrics[data-state="done"]').wait_for(timeout=TIMEOUT_MS)
    for field in ("rise", "overshoot", "settle"):
        assert page.locator(f'.step-metrics [data-field="{field}"]').text_content() != "–"

    # With no angle gain the roll never follows the step: "not reached", with the error at the end.
    angle_p = page.locator('sl-gain-control[data-name="ANG_RLL_P"]')
    default_angle_p = station.tap.read_param("ANG_RLL_P")
    angle_p.locator(".gain-slider").fill("0")
    angle_p.locator('.gain-state[data-state="applied"]').wait_for(timeout=TIMEOUT_MS)
    page.locator(".step-axis").select_option("roll")
    page.locator(".step-run").click()
    page.locator(".step-confirm").click()
    page.locator('.step-metrics[data-state="done"][data-reached="false"]').wait_for(timeout=TIMEOUT_MS)
    for field in ("rise", "settle"):
        assert page.locator(f'.step-metrics [data-field="{field}"]').text_content() == "not reached"
    error = page.locator('.step-metrics [data-field="error"]').text_content() or ""
    # Outside the 5 % band at the end of a 10° step. How far depends on how the unheld angle drifted:
    # with both cores loaded the simulated roll wandered 6° towards the target on its own.
    assert error.endswith(" °") and float(error.split()[0]) > 0.5, error
    assert "not reached" in (page.locator(".step-message").text_content() or "")
    number = angle_p.locator(".gain-number")
    number.fill(f"{default_angle_p:g}")
    number.press("Enter")
    angle_p.locator('.gain-state[data-state="applied"]').wait_for(timeout=TIMEOUT_MS)

    page.locator(".set-name").fill("bench-a")
    page.locator(".set-save").click()
    saved = page.locator(".set-message").filter(has_text="saved “bench-a”")
    try:  # kept on the station now: the answer comes back over REST
        saved.wait_for(timeout=TIMEOUT_MS)
    except Exception as e:
        raise AssertionError(f"gain set not saved: {page.locator('.set-message').text_content()!r}") from e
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
    assert (frame.get_attribute("src") or "").startswith("/map/")  # through the station, behind the login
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


def test_coverage_is_shown_on_the_live_and_map_screens(engineer_page: Any, station: Station) -> None:
    page = engineer_page
    summary = station.api().get("/api/coverage").json()
    if summary["area_percent"] is not None:
        expected = " % of the search area searched"  # the share grows while the test looks
    elif any(d["covered_m2"] > 0 for d in summary["drones"]):
        expected = "searched (no search area set)"
    else:
        expected = "nothing searched yet"
    for screen in ("live", "map"):
        page.goto(f"{station.url}/#{screen}")
        line = page.locator(f"#screen-{screen} .coverage-line")
        line.filter(has_text=expected).wait_for(timeout=TIMEOUT_MS)


def tap_checked_exactly(page: Any, ids: set[str]) -> None:
    """Tap row check boxes until exactly ``ids`` are checked. The simulated drone keeps adding
    sightings at the top of the list, so a row can move between the tap's aim and its touch: a tap
    that checked the wrong row, or none, is answered by tapping again."""

    def checked() -> set[str]:
        found: list[str] = page.eval_on_selector_all(
            ".sighting-rows li .row-check:checked", "boxes => boxes.map((b) => b.closest('li').dataset.id)"
        )
        return set(found)

    def step() -> bool:
        now = checked()
        if now == ids:
            return True
        wrong = sorted((now - ids) | (ids - now))[0]
        page.locator(f'.sighting-rows li[data-id="{wrong}"] .row-check').tap()
        return checked() == ids

    wait_until(step, timeout_s=TIMEOUT_MS / 1000, what=f"exactly {sorted(ids)} checked")


def test_bulk_dismiss_and_touch_review(
    browser: Any, station: Station, shots: Shots, offline: Offline
) -> None:
    phone = {"width": 390, "height": 844}
    context = new_context(browser, offline, viewport=phone, has_touch=True, is_mobile=True)
    try:
        page = context.new_page()
        login(page, station.url, "eng")
        page.goto(f"{station.url}/#sightings")
        page.locator(".sighting-rows li").nth(3).wait_for(timeout=TIMEOUT_MS)
        api = station.api()
        new = [
            s["id"] for s in api.get("/api/sightings", params={"status": "new", "limit": 20}).json()["items"]
        ]
        two, touched = new[:2], new[2]
        tap_checked_exactly(page, set(two))
        page.locator("sl-sightings-list[data-checked='2']").wait_for(timeout=TIMEOUT_MS)
        page.locator(".bulk-dismiss").tap()
        for sighting_id in two:
            page.locator(f'.sighting-rows li[data-id="{sighting_id}"][data-status="dismissed"]').wait_for(
                timeout=TIMEOUT_MS
            )
            stored = api.get(f"/api/sightings/{sighting_id}").json()
            assert (stored["status"], stored["reviewer"]) == ("dismissed", "eng")

        # On a touch screen: tap a row, then the detail view's buttons (the keys still work too).
        page.locator(f'.sighting-rows li[data-id="{touched}"] .time').tap()
        page.locator(f'sl-sighting-detail[data-id="{touched}"]').wait_for(timeout=TIMEOUT_MS)
        page.locator('sl-sighting-detail .review-button[data-status="found"]').tap()
        page.locator(f'.sighting-rows li[data-id="{touched}"][data-status="found"]').wait_for(
            timeout=TIMEOUT_MS
        )
        assert api.get(f"/api/sightings/{touched}").json()["status"] == "found"
        box = page.locator('sl-sighting-detail .review-button[data-status="confirmed"]').bounding_box()
        assert box and box["height"] >= 44 and box["width"] >= 44  # a finger's target
        shots.take(page, "sightings-phone")
    finally:
        context.close()


@pytest.mark.parametrize("width", [390, 360])
def test_no_screen_scrolls_sideways_on_a_phone(
    browser: Any, station: Station, offline: Offline, shots: Shots, width: int
) -> None:
    context = new_context(browser, offline, viewport={"width": width, "height": 844})
    overflow = "document.documentElement.scrollWidth - window.innerWidth"
    try:
        page = context.new_page()
        login(page, station.url, "eng")
        ready = {
            "live": "sl-hud [data-field='position']",
            "map": "#map-drones li",
            "sightings": ".sighting-rows li",
            "tuning": 'sl-gain-control[data-name="RLL_RATE_P"]',
        }
        for screen, selector in ready.items():
            page.goto(f"{station.url}/#{screen}")
            page.locator(selector).first.wait_for(timeout=TIMEOUT_MS)
            if screen == "sightings":  # with the detail view open
                page.locator(".sighting-rows li").first.dispatch_event("click")
                page.locator("sl-sighting-detail .detail-facts").wait_for(timeout=TIMEOUT_MS)
            page.evaluate("new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
            assert page.evaluate(overflow) <= 0, f"{screen} scrolls sideways at {width} px"
            if width == 390:
                shots.take(page, f"{screen}-phone")
    finally:
        context.close()


def test_viewer_cannot_reach_tuning(browser: Any, station: Station, shots: Shots, offline: Offline) -> None:
    context = new_context(browser, offline)
    try:
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        login(page, station.url, "view")
        assert page.locator('.tabs a[data-screen="tuning"]').is_hidden()
        page.goto(f"{station.url}/#tuning")
        page.evaluate("new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
        assert not errors, errors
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
