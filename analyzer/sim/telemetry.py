"""What a simulated servo's sensors read: supply voltage, current, power, temperature.

A small electrical and thermal model, enough for plausible monitor values:
the supply is about 7.8 V and sags a little under load; current is a few mA
when released, some tens when holding or damping, and rises with speed while
moving, capped by the current and power protection values; temperature starts
near 30 C and drifts towards ambient plus a few degrees per watt. Noise comes
from the servo's seeded random source, so a run is repeatable.
"""
from __future__ import annotations

import math
import random
from typing import NamedTuple

from analyzer.state import DAMPING, HOLDING, RELEASED

from .config import ConfigTable

NTC_B = 3435  # ERRATA "Units": B = 3435, 25 C reference, 12-bit ADC
NTC_T0 = 298.15
SUPPLY_MV = 7800
SAG_MV_PER_MA = 0.08
AMBIENT_C = 30.0
C_PER_W = 6.0  # temperature rise at steady state, per watt dissipated
TAU_S = 120.0  # thermal time constant
IDLE_MA = {RELEASED: 6, HOLDING: 22, DAMPING: 12}
MOVING_MA = 40
MA_PER_SPEED = 0.12  # extra mA per 0.1 deg/s

# Status bits (appendix A, data_id 5) the sensors decide.
OVERVOLTAGE, UNDERVOLTAGE, OVERCURRENT, OVERPOWER, OVERTEMPERATURE = 1 << 3, 1 << 4, 1 << 5, 1 << 6, 1 << 7


def adc_from_c(celsius: float) -> int:
    """The inverse of dissectors.units.temperature_c."""
    r = math.exp(NTC_B * (1 / (celsius + 273.15) - 1 / NTC_T0))
    return round(4096 * r / (1 + r))


class Readings(NamedTuple):
    voltage: int  # mV
    current: int  # mA
    power: int  # mW
    temperature: int  # ADC
    flags: int  # protection bits of the status byte


class Telemetry:
    def __init__(self, rng: random.Random, *, ambient_c: float = AMBIENT_C):
        self._rng = rng
        self._ambient = ambient_c
        self._temp_c = ambient_c + rng.uniform(-0.5, 0.5)
        self._t_ns: int | None = None
        self._load_mw = 0.0

    def advance(self, t_ns: int) -> None:
        """Let the temperature follow the load since the last call."""
        if self._t_ns is not None and t_ns > self._t_ns:
            dt = (t_ns - self._t_ns) / 1e9
            target = self._ambient + self._load_mw / 1000 * C_PER_W
            self._temp_c += (target - self._temp_c) * (1 - math.exp(-dt / TAU_S))
        if self._t_ns is None or t_ns > self._t_ns:
            self._t_ns = t_ns

    def sample(self, state: str, speed: float, damping_mw: int, power_limit_mw: int,
               config: ConfigTable) -> Readings:
        """Readings now, for a servo in `state` going at `speed` (0.1 deg/s, 0 when still)."""
        gauss = self._rng.gauss
        if speed:
            demand_ma = MOVING_MA + abs(speed) * MA_PER_SPEED
        else:
            demand_ma = IDLE_MA[state] + (damping_mw / 50 if state == DAMPING else 0)
        demand_ma = max(0.0, demand_ma + gauss(0, 2))
        current = min(demand_ma, config[43])
        voltage = SUPPLY_MV - current * SAG_MV_PER_MA + gauss(0, 6)
        power = voltage * current / 1000
        flags = 0
        if power > power_limit_mw:
            power = power_limit_mw
            current = power * 1000 / voltage
            flags |= OVERPOWER
        if demand_ma > config[43]:
            flags |= OVERCURRENT
        if voltage > config[40]:
            flags |= OVERVOLTAGE
        if voltage < config[39]:
            flags |= UNDERVOLTAGE
        self._load_mw = power
        temperature = max(1, min(4095, adc_from_c(self._temp_c) + round(gauss(0, 1))))
        if temperature < config[41]:  # a lower ADC value is hotter
            flags |= OVERTEMPERATURE
        return Readings(round(voltage), round(current), round(power), temperature, flags)
