"""The search area over REST: stored and measured; off-globe, non-finite or enormous areas are a
clear 422 (an enormous one would also cost the station its memory when sampled)."""

from __future__ import annotations

import math

import pytest
from starlette.testclient import TestClient

LAT, LON = 47.3977, 8.5456
DLAT = 1.0 / 111_195.0
DLON = DLAT / math.cos(math.radians(LAT))


def _square(side_m: float) -> list[list[float]]:
    return [[LAT + n * DLAT, LON + e * DLON] for n, e in ((0, 0), (0, side_m), (side_m, side_m), (side_m, 0))]


def test_an_area_is_stored_with_its_size(client: TestClient) -> None:
    r = client.put("/api/search-area", json={"name": "field", "polygon": _square(100.0)})
    assert r.status_code == 200, r.text
    assert r.json()["area_m2"] == pytest.approx(10_000.0, rel=0.005)
    assert client.get("/api/search-area").json()["name"] == "field"


def test_bad_areas_are_refused_and_the_old_one_stays(client: TestClient) -> None:
    client.put("/api/search-area", json={"name": "field", "polygon": _square(100.0)})
    for polygon, says in [
        (_square(50_000.0), "at most 10 km"),
        ([[91.0, 8.0], [47.0, 8.1], [47.1, 8.0]], "lat_deg (-90..90)"),
        ([[47.0, 8.0], [47.0, 1e300], [47.1, 8.0]], "lon_deg"),
    ]:
        r = client.put("/api/search-area", json={"polygon": polygon})
        assert r.status_code == 422 and says in r.text, r.text
    r = client.put("/api/search-area", json={"frame": "local", "polygon": [[0, 0], [0, 20_000], [5, 5]]})
    assert r.status_code == 422 and "at most 10 km" in r.text
    assert client.get("/api/search-area").json()["name"] == "field"
