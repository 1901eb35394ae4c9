"""Simulated position and height sources for flight above the sonar's reach.

``SimPositionSource`` is a GNSS-like receiver: fixes of north/east position (m of home) and velocity
(m/s) at ``rate_hz``, with white noise and a slowly wandering bias (first-order Gauss–Markov), as a
consumer receiver or a visual-odometry source shows. ``SimRangefinder`` is a downward laser
rangefinder: the slant range along body z with noise. Both sample the simulator's true state, as
every simulated sensor does; what they return is the only thing the mission's estimates see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drone_agent.control.loop import VehicleState
from drone_agent.geo.geolocate import CapturePose
from drone_agent.sim.quad import QuadTruth


@dataclass(frozen=True, slots=True)
class PositionFix:
    time_s: float
    north_m: float
    east_m: float
    vn_mps: float
    ve_mps: float


@dataclass(frozen=True, slots=True)
class PositionNoise:
    """White position noise (m, 1-σ per axis), bias (m, 1-σ) with correlation time (s), velocity
    noise (m/s), fix rate (Hz)."""

    noise_m: float = 0.3
    bias_m: float = 0.5
    bias_tau_s: float = 60.0
    vel_noise_mps: float = 0.1
    rate_hz: float = 5.0


class SimPositionSource:
    def __init__(self, rng: np.random.Generator, noise: PositionNoise | None = None) -> None:
        self.rng = rng
        self.noise = noise or PositionNoise()
        self.bias = rng.normal(0.0, self.noise.bias_m, 2)
        self._next_s = 0.0
        self._last_s: float | None = None

    def poll(self, truth: QuadTruth) -> PositionFix | None:
        """A fix if one is due at ``truth.time_s``, else None."""
        t = truth.time_s
        if t < self._next_s:
            return None
        n = self.noise
        self._next_s = t + 1.0 / n.rate_hz
        if self._last_s is not None and n.bias_tau_s > 0.0:
            a = math.exp(-(t - self._last_s) / n.bias_tau_s)
            self.bias = a * self.bias + math.sqrt(1.0 - a * a) * n.bias_m * self.rng.normal(size=2)
        self._last_s = t
        p = np.array(truth.position_ned_m[:2]) + self.bias + self.rng.normal(0.0, n.noise_m, 2)
        v = np.array(truth.velocity_ned_mps[:2]) + self.rng.normal(0.0, n.vel_noise_mps, 2)
        return PositionFix(t, float(p[0]), float(p[1]), float(v[0]), float(v[1]))


def extrapolate(fix: PositionFix, now_s: float, max_age_s: float = 1.0) -> tuple[float, float]:
    """The fix carried forward to ``now_s`` with its velocity (at most ``max_age_s``), north/east m."""
    dt = max(0.0, min(max_age_s, now_s - fix.time_s))
    return fix.north_m + fix.vn_mps * dt, fix.east_m + fix.ve_mps * dt


def capture_pose(state: VehicleState, position_ne_m: tuple[float, float], fix: PositionFix) -> CapturePose:
    """The pose a frame was taken at, as the drone knows it: attitude, rates and height from the
    flight estimate (never the simulator's truth), position and velocity from the fix."""
    if state.altitude_m is None:
        raise ValueError("no height estimate yet: a frame cannot be placed")
    return CapturePose(
        state.roll_rad, state.pitch_rad, state.yaw_rad, state.altitude_m,
        position_ne_m[0], position_ne_m[1], state.rate_body_rps, (fix.vn_mps, fix.ve_mps),
    )  # fmt: skip


class SimRangefinder:
    """Laser rangefinder along body z: ``rate_hz`` readings of slant range (m) with ``noise_m`` 1-σ,
    up to ``max_range_m``; None when out of range or not due."""

    def __init__(
        self,
        rng: np.random.Generator,
        rate_hz: float = 20.0,
        noise_m: float = 0.05,
        max_range_m: float = 40.0,
    ) -> None:
        self.rng, self.rate_hz, self.noise_m, self.max_range_m = rng, rate_hz, noise_m, max_range_m
        self._next_s = 0.0

    def poll(self, truth: QuadTruth) -> float | None:
        if truth.time_s < self._next_s:
            return None
        self._next_s = truth.time_s + 1.0 / self.rate_hz
        c = math.cos(truth.roll_rad) * math.cos(truth.pitch_rad)
        if c <= 0.2:
            return None
        d = truth.altitude_m / c + float(self.rng.normal(0.0, self.noise_m))
        return d if 0.1 < d <= self.max_range_m else None
