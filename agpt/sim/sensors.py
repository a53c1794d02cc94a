"""Sensor variants: the simulated skin and board other than the one the models were trained
on (docs/simulator.md, "Sensor variants"). A real pad is not our simulated one; a controller
that holds only on the nominal sensor has learned the sensor, not the skill.

``agpt-eval run --sensor NAME`` runs every run of the evaluation on one of them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from agpt.sim.skin import SkinConfig
from agpt.sim.tactile import TactileConfig


@dataclass(frozen=True)
class SensorVariant:
    name: str
    what: str
    noise_scale: float = 1.0  # the skin's white readout noise, times this
    gain_scatter: float | None = None  # per-taxel relative gain spread (1 sigma); None: nominal
    extra_latency_s: float = 0.0  # added to the board's wire latency

    def skin(self, base: SkinConfig | None = None) -> SkinConfig:
        b = base or SkinConfig()
        return replace(
            b,
            noise_counts=b.noise_counts * self.noise_scale,
            gain_scatter=b.gain_scatter if self.gain_scatter is None else self.gain_scatter,
        )

    def tactile(self, base: TactileConfig | None = None) -> TactileConfig:
        b = base or TactileConfig()
        return replace(b, transport_latency_s=b.transport_latency_s + self.extra_latency_s)


VARIANTS: dict[str, SensorVariant] = {
    v.name: v
    for v in (
        SensorVariant("nominal", "the sensor the models were trained on"),
        SensorVariant("noise_x2", "the skin's readout noise doubled (4 -> 8 counts)", 2.0),
        SensorVariant(
            "gains_20",
            "taxel gains spread 20 % (1 sigma; nominal 8 %), uncalibrated",
            gain_scatter=0.20,
        ),
        SensorVariant("latency_10ms", "10 ms more tactile latency", extra_latency_s=0.010),
    )
}


def sensor_variant(name: str) -> SensorVariant:
    """The variant called ``name``; a clear error naming the known ones."""
    try:
        return VARIANTS[name]
    except KeyError:
        known = ", ".join(VARIANTS)
        raise ValueError(f"unknown sensor variant {name!r} (known: {known})") from None
