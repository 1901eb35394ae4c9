"""Every export parsed by an independent library: gpxpy, fastkml and lxml, shapely, the csv module."""

from __future__ import annotations

import csv
import io
import json
import time

import gpxpy
import pytest
from fastkml import kml
from lxml import etree
from shapely.geometry import LineString, Point, shape
from starlette.testclient import TestClient

from backend.db import transaction
from backend.drones import service as drones_service
from backend.flights import service as flights_service
from backend.models import TelemetrySample
from backend.models.base import utcnow
from backend.sightings import service
from backend.station import GroundStation
from tests.integration.backend.fakes import sighting

KML_NS = "{http://www.opengis.net/kml/2.2}"


@pytest.fixture
def stored(station: GroundStation) -> None:
    t0 = time.time() - 60
    with transaction(station.sessions) as session:
        service.ingest(
            session,
            [
                sighting(1, score=0.9, capture_time=t0, sighting_id="s-north-1", lat=47.001, lon=8.001),
                sighting(1, score=0.4, capture_time=t0 + 1, sighting_id="s-north-2", lat=47.002, lon=8.002),
                sighting(2, score=0.8, capture_time=t0 + 2, sighting_id="s-nofix-3", lat=None, lon=None),
            ],
            station.geolocator,
            station.frame_size,
            lambda _d: None,
        )
        service.review(session, "s-north-1", service.SightingReview(note='a "quoted" <note> & more'), "amy")


def _export(client: TestClient, fmt: str, **params: object) -> str:
    r = client.get("/api/sightings/export", params={"format": fmt, **params})
    assert r.status_code == 200, r.text
    return r.text


@pytest.mark.usefixtures("stored")
def test_csv_has_every_sighting(client: TestClient) -> None:
    rows = list(csv.DictReader(io.StringIO(_export(client, "csv"))))
    assert [r["id"] for r in rows] == ["s-north-1", "s-north-2", "s-nofix-3"]
    assert rows[0]["note"] == 'a "quoted" <note> & more' and rows[0]["reviewer"] == "amy"
    assert rows[2]["lat_deg"] == ""
    assert float(rows[0]["lat_deg"]) == pytest.approx(47.001, abs=1e-3)


@pytest.mark.usefixtures("stored")
def test_geojson_points_with_the_same_filters(client: TestClient) -> None:
    doc = json.loads(_export(client, "geojson", min_score=0.5))
    assert doc["type"] == "FeatureCollection"
    [feature] = doc["features"]  # s-north-2 is below min_score, s-nofix-3 has no position
    point = shape(feature["geometry"])
    assert isinstance(point, Point) and point.is_valid
    assert point.x == pytest.approx(8.001, abs=1e-3) and point.y == pytest.approx(47.001, abs=1e-3)
    assert feature["properties"]["id"] == "s-north-1" and feature["properties"]["uncertainty_m"] > 0


@pytest.mark.usefixtures("stored")
def test_kml_placemarks(client: TestClient) -> None:
    text = _export(client, "kml")
    root = etree.fromstring(text.encode())
    assert root.tag == f"{KML_NS}kml"
    coords = [c.text for c in root.iter(f"{KML_NS}coordinates")]
    assert len(coords) == 2
    doc = kml.KML.from_string(text.encode())
    placemarks = list(doc.features[0].features)
    assert len(placemarks) == 2
    geom = placemarks[0].geometry
    assert geom.x == pytest.approx(8.001, abs=1e-3) and geom.y == pytest.approx(47.001, abs=1e-3)


@pytest.mark.usefixtures("stored")
def test_gpx_waypoints(client: TestClient) -> None:
    gpx = gpxpy.parse(_export(client, "gpx", drone=1))
    assert [w.latitude for w in gpx.waypoints] == pytest.approx([47.001, 47.002], abs=1e-3)
    assert gpx.waypoints[0].time is not None and "s-north-1" in gpx.waypoints[0].description


def test_flight_track_in_three_formats(client: TestClient, station: GroundStation) -> None:
    path = [(47.0 + i * 1e-4, 8.0 + i * 2e-4, 500.0 + i) for i in range(5)]
    with transaction(station.sessions) as session:
        drones_service.ensure(session, 1)
        flight = flights_service.open_flight(session, 1, utcnow())
        for lat, lon, alt in path:
            session.add(
                TelemetrySample(
                    drone_id=1, flight_id=flight.id, time=utcnow(), lat_deg=lat, lon_deg=lon, alt_m=alt
                )
            )
        flight_id = flight.id

    def get(fmt: str) -> str:
        r = client.get(f"/api/flights/{flight_id}/track", params={"format": fmt})
        assert r.status_code == 200, r.text
        return r.text

    line = shape(json.loads(get("geojson"))["features"][0]["geometry"])
    assert isinstance(line, LineString) and len(line.coords) == 5
    assert line.coords[0] == pytest.approx((8.0, 47.0, 500.0))
    gpx = gpxpy.parse(get("gpx"))
    points = gpx.tracks[0].segments[0].points
    flat = [v for p in points for v in (p.latitude, p.longitude, p.elevation)]
    assert flat == pytest.approx([v for p in path for v in p])
    doc = kml.KML.from_string(get("kml").encode())
    geom = next(iter(doc.features[0].features)).geometry
    assert len(geom.coords) == 5
    telemetry = client.get(f"/api/flights/{flight_id}/telemetry", params={"format": "csv"})
    rows = list(csv.DictReader(io.StringIO(telemetry.text)))
    assert [float(r["lat_deg"]) for r in rows] == pytest.approx([p[0] for p in path])
    assert len(client.get(f"/api/flights/{flight_id}/telemetry").json()) == 5
    assert client.get("/api/flights/999999/track").status_code == 404
