"""The skin's slip statistic (agpt.control.slip): still, sliding, the grip's own step."""

from __future__ import annotations

import itertools

import numpy as np

from agpt.control.config import ControllerConfig
from agpt.control.slip import SkinSlip

CFG = ControllerConfig()


def _frames(rng: np.random.Generator, n: int, level: float, rel: float) -> np.ndarray:
    """n frames of 32 taxels at ``level`` counts: readout noise of 4 counts plus ``rel`` of the
    reading (slip vibration)."""
    base = np.full(32, level)
    return base + rng.normal(0.0, 4.0, (n, 32)) + rng.normal(0.0, rel * level, (n, 32))


def test_still_is_about_one_and_a_slide_is_a_slip() -> None:
    rng = np.random.default_rng(0)
    det = SkinSlip(CFG, 32)
    still = _frames(rng, 200, 300.0, 0.0)
    stats = []
    for a, b in itertools.pairwise(still):
        assert not det.update(b, b - a, 1.0, 0.1)
        stats.append(det.stat)
        assert not det.event
    # Readout noise over its own variance plus 2 % of the reading: about 1 or below.
    assert 0.3 < float(np.median(stats)) < 1.5
    slide = _frames(rng, 3, 300.0, 0.2)  # 20 % of the reading: a fast slide's vibration
    # On the slip's own tick the centroids jump with the object: the load shift to carry on
    # from is the one before it.
    assert det.update(slide[1], slide[1] - slide[0], 1.0, 0.5)
    assert det.event and not det.continuing and det.shift_at_slip == 0.1
    assert det.severity() == 1.0  # the first tick of a slip takes the ordinary step


def test_the_grips_own_step_is_not_a_slip_but_a_slide_through_it_is() -> None:
    det = SkinSlip(CFG, 32)
    s0 = np.full(32, 300.0)
    s1 = s0 * 1.35  # the grip stepped by 35 %: every loaded taxel follows
    det.update(s0, np.zeros(32), 1.0, 0.0)
    det.update(s1, s1 - s0, 1.35, 0.0)
    assert not det.event
    rng = np.random.default_rng(1)
    hard = _frames(rng, 2, 400.0, 1.0)  # far above what the step explains
    det.update(hard[1], hard[1] - hard[0], 1.35, 0.0)
    assert det.event


def test_the_skin_still_again_reanchors_the_load_once() -> None:
    det = SkinSlip(CFG, 32)
    s = np.full(32, 300.0)
    det.update(s, np.zeros(32), 1.0, 0.2)  # the grip's set-point is first seen (a blank)
    for _ in range(CFG.ticks(CFG.slip_blank_s)):
        det.update(s, np.zeros(32), 1.0, 0.2)
    jump = s + 200.0
    det.update(jump, jump - s, 1.0, 0.6)  # the slip's tick: the centroid spikes
    assert det.event
    seen = 0
    for _ in range(3 * CFG.ticks(CFG.slip_blank_s)):
        det.update(jump, np.zeros(32), 1.0, 0.5)
        seen += det.reanchor
    assert seen == 1 and det.shift_at_slip == 0.2


def test_a_slide_that_goes_on_through_the_blank_is_seen_by_its_shear() -> None:
    """Inside the blank after the grip's own step, a change that scales each pad's pattern (a
    firmer press) is no slip however large; one that moves the pattern (the object sliding on
    under a tug) is, on a rigid object; a giving wall keeps the whole blank."""
    s0 = np.zeros(32)
    s0[[5, 6, 9, 10]] = 400.0  # each pad's contact patch, 2 x 2 taxels
    s0[[21, 22, 25, 26]] = 400.0
    moved = np.roll(s0.reshape(2, 16), 1, axis=1).ravel()  # the patches one taxel on

    def stepped() -> SkinSlip:
        det = SkinSlip(CFG, 32)
        det.update(s0, np.zeros(32), 1.0, 0.0)
        det.update(s0, np.zeros(32), 1.35, 0.0)  # the grip's 35 % step: the blank starts
        return det

    det = stepped()
    pressed = s0 * 1.6  # far more than the step, a large plain statistic, no shear
    assert det.update(pressed, pressed - s0, 1.35, 0.0, True) is False
    assert det.shear_stat < 1e-9 < CFG.slip_shear_stat < det.stat
    det = stepped()
    assert det.update(moved, moved - s0, 1.35, 0.0, True)
    assert det.shear_stat > CFG.slip_shear_stat
    det = stepped()
    assert det.update(moved, moved - s0, 1.35, 0.0, False) is False  # the wall gives
