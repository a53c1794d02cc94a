"""The carried-load cue (agpt.control.load): the pads' filtered centroid shift, its
re-anchoring after a slip, and an unloading told from a slip (agpt.control.grip_drive)."""

from __future__ import annotations

import numpy as np
import pytest

from agpt.control.config import ControllerConfig
from agpt.control.grip import GripLaw
from agpt.control.grip_drive import ForceDrive
from agpt.control.load import LoadCue
from agpt.control.slip import SkinSlip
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


def _slipped_drive(
    after_mm: float, probe: bool = False, couple_between: bool = False
) -> tuple[GripLaw, LoadCue, float, float]:
    """The grip law and load cue behind a ForceDrive: held still at a load shift of 0.3 mm, a
    slip of the skin and the grip's step on it, then the skin still at ``after_mm``. ``probe``:
    the slip is the lift probe's; ``couple_between``: the first hold's coupling comes between
    the slip and the skin's stillness. Returns the law, the cue, and the level before and
    after the step."""
    cfg = CFG.replace(lift_boost=0.0, lift_probe_rate=1.5 if probe else 0.0)
    grip = GripLaw(cfg, 20.0)
    grip.start(2.0)
    if not probe and not couple_between:
        grip.couple(2.0, 0.3)
    pads = np.zeros(2 * N)
    cue = LoadCue(cfg, pads[:N], pads[N:])
    drive = ForceDrive(cfg, grip, SkinSlip(cfg, 2 * N), cue, False)
    taxels, still, jolt = np.full(2 * N, 500.0), np.zeros(2 * N), np.full(2 * N, 400.0)
    for _ in range(cfg.ticks(cfg.slip_blank_s) + 1):  # held still (past the start's blanking)
        drive.margin(1.0, taxels, still, 0.3)
    assert drive.margin(1.0, taxels, jolt, 0.3) < 0.0  # the skin's "slip"
    before = grip.level_n
    grip.slip(2.0, 0.3, t_s=1.0)  # the step the drive takes on it
    if couple_between:
        grip.couple(2.7, 0.3)  # the first hold fixes the ratio before the skin is still
    stepped = grip.level_n
    for _ in range(cfg.ticks(cfg.slip_blank_s) + 1):
        drive.margin(1.0, taxels, still, after_mm)
    return grip, cue, before, stepped


@pytest.mark.parametrize("left", [True, False])
def test_a_slip_whose_load_leaves_is_an_unloading(left: bool) -> None:
    """The skin's pattern springs back when a pull ends, which the slip statistic reads as a
    slip. Once the skin is still, a load shift fallen below half of what it was before (and
    that was well above the noise) means the load left: the slip's step is undone instead of
    the shift being re-anchored (which held the pull's load in the estimate)."""
    grip, cue, before, stepped = _slipped_drive(0.05 if left else 0.3)
    assert stepped > before
    assert grip.level_n == (before if left else stepped)
    # Kept, the shift carries on from its value before the slip (the centroid sits at 0 here).
    assert cue.ref_mm == pytest.approx(0.0 if left else -0.3)


@pytest.mark.parametrize(("probe", "couple_between"), [(True, False), (False, True)])
def test_only_the_holds_own_slip_is_undone(probe: bool, couple_between: bool) -> None:
    """The probe's slip has no undo record, and the first hold's coupling after a slip keeps
    it: in both the shift is re-anchored as after any slip, and nothing is rolled back."""
    grip, cue, _, stepped = _slipped_drive(0.05, probe, couple_between)
    assert grip.level_n == stepped
    assert cue.ref_mm == pytest.approx(-0.3)
    if couple_between:
        assert grip.ratio_n_per_mm > 0.0


@pytest.mark.parametrize("rule", [True, False])
def test_while_the_grip_eases_only_the_skin_calls_it_unstable(rule: bool) -> None:
    """easing_is_stable: coming down to a lower load, the grasp is firmer than what it carries;
    the estimator's call is not counted, a slip of the skin still is."""
    cfg = CFG.replace(easing_is_stable=rule)
    grip = GripLaw(cfg, 20.0)
    pads = np.zeros(2 * N)
    drive = ForceDrive(cfg, grip, SkinSlip(cfg, 2 * N), LoadCue(cfg, pads[:N], pads[N:]), False)
    taxels, still, jolt = np.full(2 * N, 500.0), np.zeros(2 * N), np.full(2 * N, 400.0)
    for _ in range(cfg.ticks(cfg.slip_blank_s) + 1):  # past the start's blanking
        drive.margin(1.0, taxels, still, 0.1)
    unstable = -5.0 * cfg.margin_deadband  # well below the deadband: the estimator says unstable
    assert drive.margin(unstable, taxels, still, 0.1) < 0.0  # not easing: the call counts
    grip.easing = True
    assert (drive.margin(unstable, taxels, still, 0.1) >= 0.0) is rule
    assert drive.margin(1.0, taxels, jolt, 0.1) < 0.0  # the skin's slip, eased or not
