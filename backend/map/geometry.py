"""Map geometry: WGS84 to metres from home, the drone's attitude as a scene rotation, the camera's
ground footprint. Pure math, no I/O.

Scene frame: x east, y north, z up (metres from home), so the top-down view has north up.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from backend.sightings.geolocate import EARTH_RADIUS_M, body_to_ned, pixel_ray_body

FloatArray = npt.NDArray[np.float64]

# NED → ENU swaps north and east and flips down; FLU → FRD flips y and z.
_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def enu_from_latlon(lat_deg: float, lon_deg: float, home: tuple[float, float]) -> tuple[float, float]:
    """East, north (m) of ``home`` (lat, lon in deg): flat-earth, fine over a few kilometres."""
    lat0, lon0 = home
    north = math.radians(lat_deg - lat0) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return east, north


def rotation_ned_frd(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Body FRD → NED rotation matrix (ZYX Euler angles)."""
    cols = [body_to_ned(v, roll_rad, pitch_rad, yaw_rad) for v in ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
    return np.array(cols, dtype=float).T


def scene_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """The drone's attitude as a (w, x, y, z) quaternion of body FLU in the scene's ENU frame."""
    r = _NED_TO_ENU @ rotation_ned_frd(roll_rad, pitch_rad, yaw_rad) @ _FLU_TO_FRD
    return _quaternion(r)


def _quaternion(r: FloatArray) -> tuple[float, float, float, float]:
    """Rotation matrix → unit quaternion (w, x, y, z), numerically stable branch by the largest term."""
    t = float(np.trace(r))
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    return float(w), float(x), float(y), float(z)


def footprint_enu(
    east_m: float,
    north_m: float,
    height_m: float,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    hfov_rad: float,
    vfov_rad: float,
) -> FloatArray | None:
    """The four ground corners (east, north; m) seen by a downward camera fixed to the body, or None
    when a corner ray does not meet the ground (the drone is tilted past the frame's edge)."""
    if not (math.isfinite(height_m) and height_m > 0):
        return None
    corners = []
    for u, v in ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)):
        ray = body_to_ned(pixel_ray_body(u, v, 1.0, 1.0, hfov_rad, vfov_rad), roll_rad, pitch_rad, yaw_rad)
        if ray[2] < 0.1:
            return None
        scale = height_m / ray[2]
        corners.append((east_m + ray[1] * scale, north_m + ray[0] * scale))
    return np.array(corners, dtype=float)
