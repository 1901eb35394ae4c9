"""Quad-X mixer: signs per axis, attitude priority under saturation, pulse range."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drone_agent.control.mixer import DISARMED, QUAD_X_FACTORS, mix, output_to_pulse_us


def test_hover_is_equal_on_all_motors() -> None:
    r = mix(0.4, 0.0, 0.0, 0.0)
    assert r.outputs == pytest.approx((0.4,) * 4)
    assert r.pulses_us == (1400,) * 4
    assert not r.limited


def test_axis_signs() -> None:
    fr, rl, fl, rr = mix(0.5, 0.2, 0.0, 0.0).outputs  # roll right: left motors up
    assert fl > fr and rl > rr
    fr, rl, fl, rr = mix(0.5, 0.0, 0.2, 0.0).outputs  # nose up: front motors up
    assert fr > rr and fl > rl
    fr, rl, fl, rr = mix(0.5, 0.0, 0.0, 0.2).outputs  # yaw right: CCW motors (FR, RL) up
    assert fr > fl and rl > rr


def test_attitude_keeps_priority_over_throttle_when_saturated() -> None:
    r = mix(0.98, 0.4, 0.0, 0.0)
    fr, _rl, fl, _rr = r.outputs
    assert r.limited
    assert max(r.outputs) <= 1.0
    assert fl - fr == pytest.approx(0.4)  # the full roll differential survives; throttle gave way


def torques(outputs: tuple[float, ...]) -> tuple[float, float, float]:
    return tuple(sum(f[k] * o for f, o in zip(QUAD_X_FACTORS, outputs, strict=True)) for k in range(3))  # type: ignore[return-value]


def test_yaw_gives_way_to_roll() -> None:
    r = mix(0.5, 0.9, 0.0, 1.0)
    roll, pitch, yaw = torques(r.outputs)
    assert roll == pytest.approx(0.9)  # Σ f² = 1 per axis, so the torque equals the demand
    assert pitch == pytest.approx(0.0, abs=1e-12)
    assert 0.0 < yaw < 1.0
    assert all(0.05 <= o <= 1.0 for o in r.outputs)


def test_disarmed_and_pulse_mapping() -> None:
    assert DISARMED.pulses_us == (1000, 1000, 1000, 1000)
    assert output_to_pulse_us(0.0) == 1000 and output_to_pulse_us(1.0) == 2000
    assert output_to_pulse_us(float("nan")) == 1000


finite = st.floats(allow_nan=False, allow_infinity=False)


@given(finite, finite, finite, finite)
def test_pulses_always_in_range(t: float, r: float, p: float, y: float) -> None:
    res = mix(t, r, p, y)
    assert all(1000 <= x <= 2000 for x in res.pulses_us)
    assert all(0.0 <= o <= 1.0 for o in res.outputs)
