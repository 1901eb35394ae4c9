"""Where on the ground a detection is: a ray through the box's centre, from the drone's pose, to flat ground.

Assumes a camera looking straight down, fixed to the body: image up is body forward (x, FRD) and
image right is body right (y). Angles in radians, NED; altitude is height above ground (metres).
Pure math, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_008.8
# How much of the attitude estimate and the sonar height we trust (1-sigma).
ATTITUDE_SIGMA_RAD = math.radians(2.0)
ALTITUDE_SIGMA_FRACTION = 0.05
ALTITUDE_SIGMA_M = 0.1
# Rays flatter than this never meet the ground close enough to matter.
MIN_DOWN_COMPONENT = 0.1


@dataclass(frozen=True)
class GroundFix:
    north_m: float
    east_m: float
    uncertainty_m: float
    lat_deg: float | None = None
    lon_deg: float | None = None


def pixel_ray_body(
    u_px: float, v_px: float, width_px: float, height_px: float, hfov_rad: float, vfov_rad: float
) -> tuple[float, float, float]:
    """The ray through pixel (u, v), body FRD, scaled so its down component is 1."""
    right = (u_px - width_px / 2) / (width_px / 2) * math.tan(hfov_rad / 2)
    forward = (height_px / 2 - v_px) / (height_px / 2) * math.tan(vfov_rad / 2)
    return forward, right, 1.0


def body_to_ned(
    vec: tuple[float, float, float], roll: float, pitch: float, yaw: float
) -> tuple[float, float, float]:
    """Rotate a body FRD vector into NED (ZYX Euler angles)."""
    x, y, z = vec
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    n = cy * cp * x + (cy * sp * sr - sy * cr) * y + (cy * sp * cr + sy * sr) * z
    e = sy * cp * x + (sy * sp * sr + cy * cr) * y + (sy * sp * cr - cy * sr) * z
    d = -sp * x + cp * sr * y + cp * cr * z
    return n, e, d


def offset_latlon(lat_deg: float, lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    """A point ``north_m``/``east_m`` from (lat, lon): flat-earth, fine over a few kilometres."""
    dlat = math.degrees(north_m / EARTH_RADIUS_M)
    dlon = math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat_deg + dlat, lon_deg + dlon


def locate(
    *,
    box_center_px: tuple[float, float],
    frame_size_px: tuple[float, float],
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    altitude_m: float,
    hfov_rad: float,
    vfov_rad: float,
    position_sigma_m: float,
    lat_deg: float | None = None,
    lon_deg: float | None = None,
    drone_north_m: float | None = None,
    drone_east_m: float | None = None,
) -> GroundFix | None:
    """The ground point seen at ``box_center_px``; None when the ray misses the ground or inputs are bad."""
    values = (roll_rad, pitch_rad, yaw_rad, altitude_m, *box_center_px)
    if not all(math.isfinite(v) for v in values) or altitude_m <= 0:
        return None
    ray = pixel_ray_body(*box_center_px, *frame_size_px, hfov_rad, vfov_rad)
    n, e, d = body_to_ned(ray, roll_rad, pitch_rad, yaw_rad)
    norm = math.sqrt(n * n + e * e + d * d)
    if d / norm < MIN_DOWN_COMPONENT:
        return None
    north, east = altitude_m * n / d, altitude_m * e / d
    # Off-nadir angle: the further out, the more an attitude or height error moves the point.
    tan_off = math.hypot(north, east) / altitude_m
    sigma_angle = altitude_m * ATTITUDE_SIGMA_RAD * (1 + tan_off * tan_off)
    sigma_alt = (ALTITUDE_SIGMA_FRACTION * altitude_m + ALTITUDE_SIGMA_M) * tan_off
    uncertainty = math.sqrt(position_sigma_m**2 + sigma_angle**2 + sigma_alt**2)
    base_n, base_e = drone_north_m or 0.0, drone_east_m or 0.0
    fix = GroundFix(north_m=base_n + north, east_m=base_e + east, uncertainty_m=uncertainty)
    if lat_deg is not None and lon_deg is not None:
        lat, lon = offset_latlon(lat_deg, lon_deg, north, east)
        return GroundFix(fix.north_m, fix.east_m, uncertainty, lat, lon)
    return fix
