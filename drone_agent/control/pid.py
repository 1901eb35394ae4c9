"""PID controller as flight stacks run it: u = Kp·e + Ki∫e dt + Kd·de/dt (+ feedforward).

- derivative on the measurement (a setpoint step does not kick the output), low-passed (~20 Hz);
- the integrator is clamped, and frozen while the output saturates in the direction it would grow;
- ``reset()`` clears the memory (the loop calls it while disarmed or landed);
- gains change at run time without a bump: the difference in output at the change is carried by a
  transfer term that decays with ``bumpless_tau_s``;
- the P, I, D and FF components of the last update are exposed for plotting.

Pure: the caller passes ``dt`` in seconds. Units of the gains follow from the caller's error units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

# Inputs are clamped to this magnitude: any finite input gives finite arithmetic.
_INPUT_LIMIT = 1e9


def _finite(x: float, limit: float = _INPUT_LIMIT) -> float:
    if x != x:
        return 0.0
    return -limit if x < -limit else limit if x > limit else x


@dataclass(frozen=True, slots=True)
class PidGains:
    """Gains and limits. ``i_limit`` bounds the integral term (output units); ``out_limit`` the output.

    ``d_lpf_hz``: cut-off of the first-order low-pass on the derivative (0 disables it).
    ``ff``: feedforward gain on the setpoint.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    ff: float = 0.0
    i_limit: float = 0.5
    out_limit: float = 1.0
    d_lpf_hz: float = 20.0


@dataclass(frozen=True, slots=True)
class PidComponents:
    """The last update's terms, in output units, with the setpoint and measurement it saw."""

    desired: float = 0.0
    achieved: float = 0.0
    p: float = 0.0
    i: float = 0.0
    d: float = 0.0
    ff: float = 0.0
    output: float = 0.0
    saturated: bool = False


class Pid:
    """One PID loop with explicit anti-windup, derivative filtering and bumpless gain changes."""

    def __init__(self, gains: PidGains, bumpless_tau_s: float = 0.3) -> None:
        self.gains = gains
        self.bumpless_tau_s = bumpless_tau_s
        self.integral = 0.0  # already multiplied by Ki: output units
        self.transfer = 0.0  # bumpless transfer term, output units, decays to zero
        self._prev_meas: float | None = None
        self._d_filt = 0.0
        self._pending: PidGains | None = None
        self.last = PidComponents()

    def reset(self) -> None:
        """Forget the integral, derivative history and transfer term (disarmed, landed)."""
        self.integral = 0.0
        self.transfer = 0.0
        self._prev_meas = None
        self._d_filt = 0.0
        self.last = replace(self.last, p=0.0, i=0.0, d=0.0, ff=0.0, output=0.0, saturated=False)

    def set_gains(self, gains: PidGains) -> None:
        """Take new gains at the next update, without a step in the output."""
        self._pending = gains

    def update(
        self,
        setpoint: float,
        measurement: float,
        dt_s: float,
        rate_of_measurement: float | None = None,
        feedforward: float = 0.0,
    ) -> float:
        """One step; returns the output, limited to ±out_limit.

        ``rate_of_measurement``, when given, is used for D instead of differencing the measurement
        (e.g. the body rate for an angle loop, or the estimated climb rate for altitude).
        ``feedforward`` is added to the output as is (in output units), besides ``ff·setpoint``.
        """
        sp = _finite(setpoint)
        meas = _finite(measurement)
        dt = dt_s if math.isfinite(dt_s) and dt_s > 0.0 else 0.0
        g = self.gains
        err = sp - meas

        # Derivative on measurement, low-passed. A zero dt holds the last value.
        if rate_of_measurement is not None:
            raw_d = _finite(rate_of_measurement)
        elif self._prev_meas is not None and dt > 0.0:
            raw_d = _finite((meas - self._prev_meas) / dt)
        else:
            raw_d = self._d_filt
        self._prev_meas = meas
        if g.d_lpf_hz > 0.0 and dt > 0.0:
            k = 1.0 - math.exp(-2.0 * math.pi * g.d_lpf_hz * dt)
            self._d_filt += k * (raw_d - self._d_filt)
        else:
            self._d_filt = raw_d

        if self._pending is not None:
            # Output before and after the change, same state: the difference goes into `transfer`.
            old = g.kp * err - g.kd * self._d_filt + g.ff * sp
            g = self.gains = self._pending
            self._pending = None
            new = g.kp * err - g.kd * self._d_filt + g.ff * sp
            self.transfer = _finite(self.transfer + old - new)
            self.integral = max(-g.i_limit, min(g.i_limit, self.integral))
        if dt > 0.0 and self.bumpless_tau_s > 0.0:
            self.transfer *= math.exp(-dt / self.bumpless_tau_s)

        p = _finite(g.kp * err)
        d = _finite(-g.kd * self._d_filt)
        ff = _finite(g.ff * sp + _finite(feedforward))
        unsat = p + self.integral + d + ff + self.transfer
        lim = abs(g.out_limit)
        out = max(-lim, min(lim, unsat))
        saturated = out != unsat

        # Conditional integration: freeze when saturated and the error would push further out.
        step = _finite(g.ki * err * dt)
        if not (saturated and step * unsat > 0.0):
            self.integral = max(-g.i_limit, min(g.i_limit, self.integral + step))

        self.last = PidComponents(sp, meas, p, self.integral, d, ff, out, saturated)
        return out
