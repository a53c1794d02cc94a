"""The gripper and the tactile pad as data: each one profile object that everything reads.

* :class:`GripperProfile` -- the mechanics and scales of a two-finger gripper: the stroke the
  opening spans, the force the force channel spans, the finger speed, in device units of
  0..``units_max``. :data:`EG2_SIM` is the simulated EG2 the shipped models are trained on and the
  evaluation runs; the device profiles of :mod:`agpt.hardware.profiles` extend this class with
  their protocol.
* :class:`PadProfile` -- a tactile pad: ``rows`` x ``cols`` taxels at ``pitch_mm`` on each of
  ``pads`` fingers, read by an ADC of ``adc_max_counts``. :data:`PAD_4X4` is ours.

The feature layouts (:mod:`agpt.layout`), the device contracts (:mod:`agpt.hardware.base`), the
simulator, the drivers, training and the evaluation take their figures from these; a different
gripper or pad is a new profile plus retraining (docs/architecture.md#where-to-add).
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

#: Device units of the opening, speed and force set-points and readings: 0..1000.
UNITS_MAX = 1000


@dataclass(frozen=True, slots=True)
class GripperProfile:
    """A two-finger gripper's mechanics: what its device units stand for.

    Everything after ``name`` is keyword-only (so that the device profiles can add required
    fields of their protocol).
    """

    name: str
    _: KW_ONLY
    #: Device units of the set-points and of the measured opening/force.
    units_max: int = UNITS_MAX
    #: Finger gap in millimetres that opening 0..units_max spans.
    stroke_mm: float = 70.0
    #: Grip force in newtons that force = units_max stands for.
    max_force_n: float = 20.0
    #: Gap closing rate in mm/s at speed = units_max.
    max_speed_mm_s: float = 70.0

    def __post_init__(self) -> None:
        if self.max_force_n <= 0 or self.stroke_mm <= 0:
            raise ValueError(f"{self.name}: max_force_n and stroke_mm must be positive")
        if self.max_speed_mm_s <= 0 or self.units_max <= 0:
            raise ValueError(f"{self.name}: max_speed_mm_s and units_max must be positive")

    @property
    def mm_per_unit(self) -> float:
        """Opening resolution: mm of finger gap per device unit."""
        return self.stroke_mm / self.units_max

    def force_to_n(self, force_units: float) -> float:
        """Newtons for a force in device units."""
        return float(force_units) * self.max_force_n / self.units_max

    def n_to_force(self, force_n: float) -> float:
        """Device units for a force in newtons."""
        return float(force_n) * self.units_max / self.max_force_n


@dataclass(frozen=True, slots=True)
class PadProfile:
    """A tactile pad per finger: rows x cols taxels, row-major (rows top to bottom, columns
    along +y), finger 0 then finger 1."""

    name: str
    rows: int
    cols: int
    pads: int = 2
    #: Taxel spacing, in both directions.
    pitch_mm: float = 5.0
    #: Full scale of the board's ADC (12 bits).
    adc_max_counts: int = 4095
    #: Normal stiffness of the two pads' skins in series, across the grip: how much of the
    #: fingers' squeeze is the skins' own (a calibration on a unit: squeeze a rigid object and
    #: take force over opening; docs/controller.md, "Crush").
    skin_stiffness_n_per_mm: float = 10.0

    def __post_init__(self) -> None:
        if self.rows < 1 or self.cols < 1 or self.pads < 1:
            raise ValueError(f"{self.name}: rows, cols and pads must be >= 1")
        if self.pitch_mm <= 0 or self.adc_max_counts <= 0 or self.skin_stiffness_n_per_mm <= 0:
            raise ValueError(
                f"{self.name}: pitch_mm, adc_max_counts and skin_stiffness_n_per_mm must be > 0"
            )

    @property
    def taxels_per_pad(self) -> int:
        return self.rows * self.cols

    @property
    def n_taxels(self) -> int:
        """Taxels of all pads: the length of a frame's counts."""
        return self.pads * self.rows * self.cols


#: The simulated EG2: 70 mm stroke, 20 N at force = 1000 (EG2-4B class: 10-30 N peak), the full
#: stroke in 1 s. The shipped models, the demonstrations and the evaluation use it.
EG2_SIM = GripperProfile("eg2-sim")

#: Our pads: 4 x 4 taxels at 5 mm (a 20 mm square) on each of the two fingers, 32 counts a frame.
PAD_4X4 = PadProfile("4x4", rows=4, cols=4)
