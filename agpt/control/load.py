"""The carried-load cue from the skin: where the pads' pressure sits, down the rows.

A carried object drags the pad skin down with its weight, so the mean pressure centroid of the
two pads moves down the rows from where it sat while the object rested on the table. The shift
(mm, filtered) feeds the grip law's load estimate and, opt-in, the grounded guard (an object set
down on the table shifts it back up).

Real-time: :meth:`LoadCue.update` runs every tick and allocates nothing.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agpt.control.config import ControllerConfig
from agpt.control.states import State, TickInputs
from agpt.hardware.base import TAXEL_COLS, TAXEL_ROWS

F64 = npt.NDArray[np.float64]

_CARRYING = frozenset({State.HOLD, State.ADAPT})  # lifted: the pads should carry the weight


class LoadCue:
    """The pads' filtered mean pressure centroid against its place before the lift."""

    def __init__(self, cfg: ControllerConfig, pad0: F64, pad1: F64) -> None:
        """``pad0`` and ``pad1`` are views of the calibrated taxels of each pad, made once
        (slicing per tick makes objects)."""
        self.cfg = cfg
        self._pad0 = pad0
        self._pad1 = pad1
        # Row position (mm, down the rows) of each pad taxel, for the pressure centroids.
        rows = np.arange(TAXEL_ROWS * TAXEL_COLS) // TAXEL_COLS  # row-major taxel order
        self._row_mm = (rows - (TAXEL_ROWS - 1) / 2.0) * cfg.taxel_pitch_mm
        self._alpha = min(1.0, cfg.period_s / cfg.load_filter_s)
        self.centroid_mm = 0.0  # filtered mean centroid of both pads (valid once in contact)
        self.valid = False
        self.ref_mm = 0.0  # its place before the lift (tracked in INITIAL_GRASP)
        self._raw_mm = 0.0  # this tick's centroid, unfiltered
        #: This tick's unfiltered centroid against its place before the lift (mm; 0 before the
        #: lift and out of contact): the learned grip's load input (agpt.layout.GRIP_INPUTS).
        self.raw_shift_mm = 0.0

    def update(self, i: TickInputs, state: State, p0: float, p1: float, arm_moving: bool) -> None:
        """Real-time. Filter the centroid of this tick's pad pressures (``p0``, ``p1``: their
        sums); set ``i.load_shift_mm`` and count ``i.unloaded_run``, the ticks it sits above
        its pre-lift place while carried and still."""
        cfg = self.cfg
        if min(p0, p1) > cfg.contact_counts:
            c0 = float(np.dot(self._pad0, self._row_mm)) / p0
            c1 = float(np.dot(self._pad1, self._row_mm)) / p1
            c = 0.5 * (c0 + c1)
            self._raw_mm = c
            if self.valid:
                self.centroid_mm += self._alpha * (c - self.centroid_mm)
            else:
                self.centroid_mm, self.valid = c, True
        else:
            self.valid = False  # re-seeded at the next contact
        if state is State.INITIAL_GRASP or state is State.CLOSING:
            self.ref_mm = self.centroid_mm  # the object rests on the table here
            i.load_shift_mm = 0.0
            self.raw_shift_mm = 0.0
        elif self.valid:
            i.load_shift_mm = self.centroid_mm - self.ref_mm
            self.raw_shift_mm = self._raw_mm - self.ref_mm
        else:
            self.raw_shift_mm = 0.0
        unloaded = (
            state in _CARRYING
            and self.valid
            and not arm_moving
            and i.load_shift_mm <= -cfg.unloaded_shift_mm
        )
        i.unloaded_run = i.unloaded_run + 1 if unloaded else 0

    def reanchor(self, shift_mm: float) -> None:
        """Real-time. The object slid in the fingers: the pads' centroids sit somewhere else on
        it now, and their offset is no load. The shift carries on from ``shift_mm``. The filter
        restarts from this tick's centroid: re-anchored on the filtered one, the filter's lag
        behind the new place grew into the shift over the next second, a phantom load the grip
        followed (a paperboard can was pressed past its limit load in the 8 Hz vibration)."""
        self.centroid_mm = self._raw_mm
        self.ref_mm = self.centroid_mm - shift_mm
