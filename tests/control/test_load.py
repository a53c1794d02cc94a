"""The carried-load cue (agpt.control.load): the pads' filtered centroid shift and its
re-anchoring after a slip."""

from __future__ import annotations

import numpy as np
import pytest

from agpt.control.config import ControllerConfig
from agpt.control.load import LoadCue
from agpt.control.states import State, TickInputs
from agpt.hardware.base import TAXEL_COLS, TAXEL_ROWS

CFG = ControllerConfig()
N = TAXEL_ROWS * TAXEL_COLS


def _pad(row: float) -> np.ndarray:
    """A pad pressure pattern whose centroid sits at ``row`` (fractional, down the rows)."""
    rows = np.arange(N) // TAXEL_COLS
    return np.exp(-0.5 * ((rows - row) / 0.8) ** 2) * 400.0


def test_a_reanchored_shift_carries_on_without_the_filters_lag() -> None:
    """The object slid: the centroid jumps to a new place on it. Re-anchored on the tick the
    skin is still again, the shift carries on from the value before the slip, and it stays
    there as the filter catches up with the new place (a filtered centroid re-anchored
    mid-lag grew a phantom load over the next second)."""
    pads = np.zeros(2 * N)
    cue = LoadCue(CFG, pads[:N], pads[N:])
    i = TickInputs()

    def feed(row: float, state: State, ticks: int) -> None:
        for _ in range(ticks):
            pads[:N] = _pad(row)
            pads[N:] = _pad(row)
            cue.update(i, state, float(pads[:N].sum()), float(pads[N:].sum()), False)

    feed(1.5, State.INITIAL_GRASP, 50)  # resting on the table
    feed(1.52, State.HOLD, 200)  # carried: the skin dragged by the weight
    before = i.load_shift_mm
    assert before > 0.0
    feed(1.9, State.HOLD, 2)  # it slid: the pads now press elsewhere on it
    cue.reanchor(before)
    feed(1.9, State.HOLD, 200)
    assert i.load_shift_mm == pytest.approx(before, abs=1e-9)
