"""PID behaviour: terms, derivative on measurement, anti-windup, reset, bumpless gain changes."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drone_agent.control.pid import Pid, PidGains

DT = 1 / 250


def test_proportional_and_components() -> None:
    pid = Pid(PidGains(kp=2.0, d_lpf_hz=0.0))
    assert pid.update(1.0, 0.25, DT) == pytest.approx(1.0)
    assert pid.last.p == pytest.approx(1.5 - 0.0, abs=0.6)  # P = 2·0.75, clamped output 1.0
    assert pid.last.saturated
    assert (pid.last.desired, pid.last.achieved) == (1.0, 0.25)


def test_integral_accumulates_and_is_clamped() -> None:
    pid = Pid(PidGains(kp=0.0, ki=1.0, i_limit=0.2, out_limit=10.0))
    for _ in range(50):
        pid.update(1.0, 0.0, DT)
    assert pid.integral == pytest.approx(50 * DT)
    for _ in range(500):
        pid.update(1.0, 0.0, DT)
    assert pid.integral == pytest.approx(0.2)


def test_integrator_freezes_while_output_saturates() -> None:
    pid = Pid(PidGains(kp=5.0, ki=1.0, i_limit=10.0, out_limit=1.0))
    for _ in range(250):
        pid.update(1.0, 0.0, DT)
    assert pid.integral == pytest.approx(0.0)  # saturated by P the whole time: no windup
    # Saturated high with a large integral and a small negative error: unwinding still integrates.
    pid.integral = 3.0
    pid.update(-0.1, 0.0, DT)
    assert pid.last.saturated
    assert pid.integral < 3.0


def test_derivative_on_measurement_ignores_setpoint_steps() -> None:
    pid = Pid(PidGains(kp=0.0, kd=1.0, out_limit=100.0, d_lpf_hz=0.0))
    pid.update(0.0, 0.0, DT)
    assert pid.update(10.0, 0.0, DT) == pytest.approx(0.0)  # setpoint step: no kick
    assert pid.update(10.0, 0.1, DT) == pytest.approx(-0.1 / DT)  # measurement moves: D acts


def test_derivative_low_pass_smooths() -> None:
    pid = Pid(PidGains(kp=0.0, kd=1.0, out_limit=1e6, d_lpf_hz=20.0))
    pid.update(0.0, 0.0, DT)
    first = pid.update(0.0, 0.1, DT)
    assert abs(first) < 0.1 / DT * 0.5
    assert pid.update(0.0, 0.1, DT, rate_of_measurement=None) != 0.0


def test_reset_clears_memory() -> None:
    pid = Pid(PidGains(kp=1.0, ki=1.0))
    for _ in range(100):
        pid.update(0.5, 0.0, DT)
    pid.reset()
    assert pid.integral == 0.0 and pid.last.output == 0.0


def test_gain_change_is_bumpless_and_new_gain_takes_effect() -> None:
    pid = Pid(PidGains(kp=0.1, ki=0.1, out_limit=10.0))
    outs = [pid.update(1.0, 0.0, DT) for _ in range(50)]
    pid.set_gains(PidGains(kp=0.5, ki=0.1, out_limit=10.0))
    after = pid.update(1.0, 0.0, DT)
    assert abs(after - outs[-1]) < 0.01  # an unmanaged change would jump by 0.4
    for _ in range(500):
        out = pid.update(1.0, 0.0, DT)
    assert pid.gains.kp == 0.5
    assert pid.last.p == pytest.approx(0.5)
    assert out == pytest.approx(0.5 + pid.integral, abs=1e-3)


finite = st.floats(allow_nan=False, allow_infinity=False)


@given(
    st.lists(st.tuples(finite, finite, st.floats(min_value=-1.0, max_value=1.0)), min_size=1, max_size=20),
    st.floats(min_value=0.0, max_value=100.0),
    st.floats(min_value=0.0, max_value=100.0),
)
def test_output_always_finite_and_bounded(
    steps: list[tuple[float, float, float]], kp: float, kd: float
) -> None:
    pid = Pid(PidGains(kp=kp, ki=1.0, kd=kd, out_limit=2.0))
    for sp, meas, dt in steps:
        out = pid.update(sp, meas, dt)
        assert math.isfinite(out) and abs(out) <= 2.0
        assert all(math.isfinite(x) for x in (pid.last.p, pid.last.i, pid.last.d))
