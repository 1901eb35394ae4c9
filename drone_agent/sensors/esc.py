"""ESC outputs: four servo-style pulses (1000–2000 µs) via pigpio's DMA timing or a PCA9685 board.

Both clamp every pulse to 1000–2000 µs and write 1000 µs on ``stop()``. Hardware libraries are
imported only when no handle or bus is passed (on the Pi).
"""

from __future__ import annotations

from typing import Protocol

PULSE_MIN_US = 1000
PULSE_MAX_US = 2000


def clamp_pulse_us(p: int) -> int:
    return max(PULSE_MIN_US, min(PULSE_MAX_US, int(p)))


class PigpioHandle(Protocol):
    def set_servo_pulsewidth(self, user_gpio: int, pulsewidth: int) -> int: ...


class PigpioEsc:
    """ESCs on four GPIOs through the pigpio daemon (hardware-timed 50–500 Hz servo pulses)."""

    def __init__(
        self, pins: tuple[int, int, int, int] = (17, 18, 27, 22), pi: PigpioHandle | None = None
    ) -> None:
        if pi is None:
            import pigpio  # type: ignore[import-not-found]  # Pi only

            pi = pigpio.pi()
        self.pi = pi
        self.pins = pins
        self.stop()

    def write(self, pulses_us: tuple[int, int, int, int]) -> None:
        for pin, p in zip(self.pins, pulses_us, strict=True):
            self.pi.set_servo_pulsewidth(pin, clamp_pulse_us(p))

    def stop(self) -> None:
        self.write((PULSE_MIN_US,) * 4)


class I2cWriter(Protocol):
    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None: ...
    def read_byte_data(self, i2c_addr: int, register: int) -> int: ...


PCA_MODE1 = 0x00
PCA_PRESCALE = 0xFE
PCA_LED0_ON_L = 0x06
PCA_OSC_HZ = 25_000_000


def pca9685_prescale(freq_hz: float) -> int:
    return max(3, min(255, round(PCA_OSC_HZ / (4096 * freq_hz)) - 1))


class Pca9685Esc:
    """ESCs on four channels of a PCA9685 (12-bit PWM over I²C), at ``freq_hz`` (default 400 Hz)."""

    def __init__(
        self,
        channels: tuple[int, int, int, int] = (0, 1, 2, 3),
        bus: I2cWriter | None = None,
        bus_number: int = 1,
        address: int = 0x40,
        freq_hz: float = 400.0,
    ) -> None:
        if bus is None:
            from smbus2 import SMBus  # Pi only

            bus = SMBus(bus_number)
        self.bus, self.address, self.channels = bus, address, channels
        self.prescale = pca9685_prescale(freq_hz)
        # The actual frequency after rounding the prescaler, for exact µs → counts.
        self.freq_hz = PCA_OSC_HZ / (4096 * (self.prescale + 1))
        bus.write_byte_data(address, PCA_MODE1, 0x10)  # sleep to set the prescaler
        bus.write_byte_data(address, PCA_PRESCALE, self.prescale)
        bus.write_byte_data(address, PCA_MODE1, 0xA0)  # wake, auto-increment, restart
        self.stop()

    def counts(self, pulse_us: int) -> int:
        return round(clamp_pulse_us(pulse_us) * 1e-6 * self.freq_hz * 4096)

    def write(self, pulses_us: tuple[int, int, int, int]) -> None:
        for ch, p in zip(self.channels, pulses_us, strict=True):
            off = self.counts(p)
            base = PCA_LED0_ON_L + 4 * ch
            for i, v in enumerate((0, 0, off & 0xFF, off >> 8)):
                self.bus.write_byte_data(self.address, base + i, v)

    def stop(self) -> None:
        self.write((PULSE_MIN_US,) * 4)
