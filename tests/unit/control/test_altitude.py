"""HC-SR04 pipeline: echo time, range, median, jump gate, tilt compensation, estimator validity."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drone_agent.control.altitude import (
    AltitudeEstimator,
    AltitudeSettings,
    SonarFilter,
    distance_to_echo_s,
    echo_to_distance_m,
    speed_of_sound_mps,
    tilt_compensate_m,
)


def test_echo_to_distance_with_temperature() -> None:
    assert speed_of_sound_mps(20.0) == pytest.approx(343.2, abs=0.2)
    assert echo_to_distance_m(0.01, 20.0) == pytest.approx(1.716, abs=0.002)
    # The same echo is a longer distance in warmer air.
    assert echo_to_distance_m(0.01, 35.0) > echo_to_distance_m(0.01, 0.0)  # type: ignore[operator]
    assert echo_to_distance_m(distance_to_echo_s(1.234, 5.0), 5.0) == pytest.approx(1.234)


@pytest.mark.parametrize(
    "echo", [None, 0.0, -1.0, float("nan"), distance_to_echo_s(0.01), distance_to_echo_s(4.5)]
)
def test_invalid_echoes(echo: float | None) -> None:
    assert echo_to_distance_m(echo) is None


def test_median_of_three_rejects_a_single_spike() -> None:
    f = SonarFilter()
    out = [f.update(d) for d in (1.0, 1.01, 2.5, 1.02)]
    assert out[2] == pytest.approx(1.01)  # median of (1.0, 1.01, 2.5)


def test_jump_gate_reaccepts_after_three_consistent_readings() -> None:
    f = SonarFilter()
    for _ in range(3):
        f.update(1.0)
    outs = [f.update(0.4) for _ in range(6)]
    # First the median still says 1.0; then three consistent 0.4 medians are needed to believe the jump.
    assert outs == [
        pytest.approx(1.0),
        None,
        None,
        pytest.approx(0.4),
        pytest.approx(0.4),
        pytest.approx(0.4),
    ]
    # A lone spike never gets through.
    f2 = SonarFilter()
    spiky = [1.0, 1.0, 1.0, 3.0, 3.1, 1.0, 1.0]
    assert all(o is None or abs(o - 1.0) < 0.01 for o in (f2.update(d) for d in spiky))


def test_tilt_compensation_and_clamp() -> None:
    assert tilt_compensate_m(1.0, 0.0, 0.0) == 1.0
    assert tilt_compensate_m(1.0, math.radians(30), 0.0) == pytest.approx(math.cos(math.radians(30)))
    assert tilt_compensate_m(1.0, math.radians(80), math.radians(80)) == pytest.approx(0.5)


def test_estimator_goes_invalid_without_readings() -> None:
    est = AltitudeEstimator()
    est.correct(1.0, 0.0)
    assert est.valid(0.4)
    assert not est.valid(0.6)


@pytest.mark.parametrize("delay_s", [0.0, 0.0625])
def test_estimator_tracks_a_climb_with_delayed_sonar(delay_s: float) -> None:
    est = AltitudeEstimator(AltitudeSettings(measurement_delay_s=delay_s))
    dt, t, h, v = 1 / 250, 0.0, 0.5, 0.0
    history = [h]
    est.correct(h, 0.0)
    for i in range(1, 1001):  # 4 s: accelerate up for 1 s at 1 m/s², then coast at 1 m/s
        a = 1.0 if i <= 250 else 0.0
        v += a * dt
        h += v * dt
        t += dt
        history.append(h)
        est.predict(a, dt)
        if i % 16 == 0:
            est.correct(history[i - round(delay_s / dt)], t)  # the reading is delay_s old
    assert est.height_m == pytest.approx(h, abs=0.01)
    assert est.climb_mps == pytest.approx(v, abs=0.05)


@given(st.floats(allow_nan=False, allow_infinity=False), st.floats(allow_nan=False, allow_infinity=False))
def test_tilt_compensation_bounded(roll: float, pitch: float) -> None:
    h = tilt_compensate_m(2.0, roll, pitch)
    assert 1.0 <= h <= 2.0
