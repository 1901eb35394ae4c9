"""Quad-X mixer: collective thrust and roll/pitch/yaw torque demands → four ESC pulses.

Motor order and spin (ArduPilot's quad X numbering), positions in body FRD:

    0 front-right  CCW      2 front-left  CW
    1 rear-left    CCW      3 rear-right  CW

Demands are normalised: throttle is the collective, the mean motor output in [0, 1] (fraction of full
thrust); torques in [-1, 1].
Positive roll (right side down) needs more thrust on the left, positive pitch (nose up) more at the
front, positive yaw (nose right) more on the CCW motors, whose drag torque turns the body clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# (roll, pitch, yaw) factors per motor.
QUAD_X_FACTORS: tuple[tuple[float, float, float], ...] = (
    (-0.5, 0.5, 0.5),  # front-right, CCW
    (0.5, -0.5, 0.5),  # rear-left, CCW
    (0.5, 0.5, -0.5),  # front-left, CW
    (-0.5, -0.5, -0.5),  # rear-right, CW
)

PULSE_MIN_US = 1000
PULSE_MAX_US = 2000


def _safe(x: float, lo: float, hi: float) -> float:
    if not math.isfinite(x):
        return 0.0 if x != x else (hi if x > 0 else lo)
    return lo if x < lo else hi if x > hi else x


@dataclass(frozen=True, slots=True)
class MixerSettings:
    """``idle``: motor output while armed with zero throttle (keeps props spinning), fraction of full."""

    idle: float = 0.05


@dataclass(frozen=True, slots=True)
class MixResult:
    """Per-motor outputs in [0, 1] and pulses in µs; ``limited`` when attitude or throttle had to give."""

    outputs: tuple[float, float, float, float]
    pulses_us: tuple[int, int, int, int]
    limited: bool


DISARMED = MixResult((0.0, 0.0, 0.0, 0.0), (PULSE_MIN_US,) * 4, False)


def output_to_pulse_us(output: float) -> int:
    """Motor output in [0, 1] → ESC pulse in µs, 1000–2000."""
    return round(PULSE_MIN_US + (PULSE_MAX_US - PULSE_MIN_US) * _safe(output, 0.0, 1.0))


def mix(
    throttle: float, roll: float, pitch: float, yaw: float, settings: MixerSettings | None = None
) -> MixResult:
    """Mix with attitude priority.

    Yaw is given up first (it is the weakest, slowest axis), then the roll/pitch demand is scaled so
    it fits the available range, and last the collective throttle is shifted: a saturated vehicle
    keeps its attitude and loses altitude control rather than the other way round.
    """
    s = settings or MixerSettings()
    lo, hi = _safe(s.idle, 0.0, 0.5), 1.0
    span = hi - lo
    t = _safe(throttle, 0.0, 1.0)
    r, p, y = _safe(roll, -1.0, 1.0), _safe(pitch, -1.0, 1.0), _safe(yaw, -1.0, 1.0)
    limited = False

    rp = [fr * r + fp * p for fr, fp, _ in QUAD_X_FACTORS]
    rp_span = max(rp) - min(rp)
    if rp_span > span:
        scale = span / rp_span
        rp = [v * scale for v in rp]
        r, p = r * scale, p * scale
        limited = True
    # Yaw gets whatever range roll and pitch leave over.
    room = span - (max(rp) - min(rp))
    yaw_parts = [fy * y for _, _, fy in QUAD_X_FACTORS]
    combined = [a + b for a, b in zip(rp, yaw_parts, strict=True)]
    c_span = max(combined) - min(combined)
    if c_span > span and c_span > 0.0:
        # Scale yaw only, down to the room left over.
        ymax = max(abs(v) for v in yaw_parts)
        yscale = max(0.0, min(1.0, room / (2.0 * ymax))) if ymax > 0.0 else 0.0
        combined = [a + b * yscale for a, b in zip(rp, yaw_parts, strict=True)]
        limited = True
    # Throttle shift: keep every motor within [lo, hi].
    base = max(lo, min(hi, t))
    top, bottom = base + max(combined), base + min(combined)
    if top > hi:
        base -= top - hi
        limited = True
    elif bottom < lo:
        base += lo - bottom
        limited = True
    outs = tuple(_safe(base + v, lo, hi) for v in combined)
    pulses = tuple(output_to_pulse_us(o) for o in outs)
    return MixResult(outs, pulses, limited)  # type: ignore[arg-type]
