from __future__ import annotations

import math

import pytest

from backend.sightings.geolocate import locate, offset_latlon

COMMON = {
    "frame_size_px": (640.0, 480.0),
    "hfov_rad": math.radians(60),
    "vfov_rad": math.radians(45),
    "position_sigma_m": 3.0,
}


def test_centre_of_a_level_frame_is_straight_below() -> None:
    fix = locate(
        box_center_px=(320, 240),
        roll_rad=0,
        pitch_rad=0,
        yaw_rad=1.0,
        altitude_m=30,
        lat_deg=47,
        lon_deg=8,
        **COMMON,
    )
    assert fix is not None
    assert fix.north_m == pytest.approx(0, abs=1e-9) and fix.east_m == pytest.approx(0, abs=1e-9)
    assert (fix.lat_deg, fix.lon_deg) == pytest.approx((47, 8))
    assert fix.uncertainty_m >= 3.0


def test_top_edge_is_ahead_and_yaw_turns_it() -> None:
    north = locate(box_center_px=(320, 0), roll_rad=0, pitch_rad=0, yaw_rad=0, altitude_m=10, **COMMON)
    east = locate(
        box_center_px=(320, 0), roll_rad=0, pitch_rad=0, yaw_rad=math.pi / 2, altitude_m=10, **COMMON
    )
    assert north is not None and east is not None
    ahead = 10 * math.tan(math.radians(22.5))
    assert (north.north_m, north.east_m) == pytest.approx((ahead, 0), abs=1e-9)
    assert (east.north_m, east.east_m) == pytest.approx((0, ahead), abs=1e-9)


def test_roll_to_the_right_looks_left_and_far_rays_are_rejected() -> None:
    rolled = locate(
        box_center_px=(320, 240), roll_rad=math.radians(10), pitch_rad=0, yaw_rad=0, altitude_m=10, **COMMON
    )
    assert rolled is not None and rolled.east_m == pytest.approx(-10 * math.tan(math.radians(10)))
    assert (
        locate(
            box_center_px=(320, 240),
            roll_rad=math.radians(89),
            pitch_rad=0,
            yaw_rad=0,
            altitude_m=10,
            **COMMON,
        )
        is None
    )
    assert (
        locate(box_center_px=(320, 240), roll_rad=0, pitch_rad=0, yaw_rad=0, altitude_m=0, **COMMON) is None
    )


def test_offset_latlon_one_kilometre() -> None:
    lat, lon = offset_latlon(0.0, 0.0, 1000.0, 1000.0)
    assert lat == pytest.approx(0.008993, abs=1e-5) and lon == pytest.approx(0.008993, abs=1e-5)
