"""The product path end to end: the real ground station and a real ``searchlight agent --sim`` flying
its search mission. The camera renders the simulated field, the stock detector runs on the frames in
the vision process, and a sighting with a position arrives at the REST API; the searched area
exports as GeoJSON and counts against the search area.

Short by configuration: one 20 m lane at 12 m height, one person near it wearing the photograph the
stock SSD finds at this size (see test_short_mission); the stock SSD is named so the test does not
change when a better default detector is installed. The placed position is used only to score.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import httpx
import pytest

from tests.conftest import Gcs, ProcessGroup

pytestmark = pytest.mark.e2e

PERSON_NE = (2.0, 1.0)
CONFIG = f"""
[agent]
mission_area_m = [-10.0, 10.0, -3.0, 3.0]
mission_altitude_m = 12.0
mission_speed_mps = 3.0
mission_lane_spacing_m = 6.0
sim_people_at = [[{PERSON_NE[0]}, {PERSON_NE[1]}]]
sim_people_sprite = "grace_hopper"
camera_fps = 4.0
detector = "ssdlite"
"""
HOME = (47.3977, 8.5456)  # the agent's default simulated launch point


@pytest.mark.timeout(400)
def test_agent_mission_reports_a_located_sighting_and_the_searched_area(
    gcs: Gcs, processes: ProcessGroup, tmp_path: Path
) -> None:
    # The search area: the mission's rectangle, on the globe around the launch point.
    dlat = 1.0 / 111_195.0
    dlon = dlat / math.cos(math.radians(HOME[0]))
    area = [(HOME[0] + n * dlat, HOME[1] + e * dlon) for n, e in ((-10, -3), (-10, 3), (10, 3), (10, -3))]
    r = httpx.put(f"{gcs.url}/api/search-area", json={"name": "test field", "polygon": area}, timeout=10)
    assert r.status_code == 200, r.text
    assert r.json()["area_m2"] == pytest.approx(120.0, rel=0.02)

    config = tmp_path / "agent.toml"
    config.write_text(CONFIG)
    started = time.monotonic()
    agent = processes.start(
        "agent", "agent", "--sim", "--config", str(config), "--data-dir", str(tmp_path / "agent"),
        "--mavlink", f"udpout:127.0.0.1:{gcs.mavlink_port}", "--gcs", gcs.url,
    )  # fmt: skip
    found = None
    deadline = started + 300  # generous: 92 s with both cores loaded
    while time.monotonic() < deadline and found is None:
        assert agent.popen.poll() is None, agent.log()
        for s in httpx.get(f"{gcs.url}/api/sightings", timeout=10).json()["items"]:
            p = s["position"]
            if p and p["north_m"] is not None:
                err = math.hypot(p["north_m"] - PERSON_NE[0], p["east_m"] - PERSON_NE[1])
                if err <= 5.0:
                    found = (s, err)
        time.sleep(1.0)
    assert found is not None, f"no located sighting near the person; agent log:\n{agent.log()[-6000:]}"
    sighting, err = found
    pos = sighting["position"]
    assert pos["relative"] is False and pos["lat_deg"] is not None
    assert pos["radius_m"] is not None and 0.0 < pos["radius_m"] < 10.0
    # The snapshot is a message of its own, after the sighting: under load it may be a moment behind.
    has_snapshot = sighting["has_snapshot"]
    snapshot_deadline = time.monotonic() + 60
    while not has_snapshot and time.monotonic() < snapshot_deadline:
        time.sleep(0.5)
        has_snapshot = httpx.get(f"{gcs.url}/api/sightings/{sighting['id']}", timeout=10).json()[
            "has_snapshot"
        ]
    assert has_snapshot, "the sighting's snapshot never arrived"
    print(f"sighting {err:.2f} m from the person after {time.monotonic() - started:.0f} s")
    # The agent's own process cut that snapshot out of a frame and sent frames, and it did so
    # without OpenCV (drone_agent/jpeg.py); the simulated camera rendered in a process of its own.
    maps = Path(f"/proc/{agent.popen.pid}/maps").read_text()
    assert "cv2" not in maps and "opencv" not in maps, "OpenCV is loaded in the agent's process"
    children = Path(f"/proc/{agent.popen.pid}/task/{agent.popen.pid}/children").read_text().split()
    names = {Path(f"/proc/{c}/comm").read_text().strip() for c in children if Path(f"/proc/{c}").exists()}
    assert {"sl-vision", "sl-simcam", "sl-flight"} <= names, names

    # The searched area: GeoJSON that parses, with polygons on the globe, and a share of the area.
    geo = httpx.get(f"{gcs.url}/api/coverage", params={"format": "geojson"}, timeout=10)
    assert geo.status_code == 200 and geo.headers["content-type"].startswith("application/geo+json")
    doc = json.loads(geo.text)
    assert doc["type"] == "FeatureCollection" and doc["features"]
    polys = [f["geometry"]["coordinates"] for f in doc["features"] if f["properties"]["frame"] == "wgs84"]
    assert polys and all(polys), doc  # a flight with nothing searched has no (empty) feature
    lon, lat = polys[0][0][0][0]
    assert abs(lat - HOME[0]) < 0.01 and abs(lon - HOME[1]) < 0.01
    summary = httpx.get(f"{gcs.url}/api/coverage", timeout=10).json()
    assert summary["area_percent"] is not None and summary["area_percent"] > 10.0, summary
    kml = httpx.get(f"{gcs.url}/api/coverage", params={"format": "kml"}, timeout=10)
    assert kml.status_code == 200 and "<Polygon>" in kml.text
