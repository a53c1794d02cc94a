"""The grip-force law (agpt.control.grip): load coupling, easing, slips, the knee, rate limits."""

from __future__ import annotations

import pytest

from agpt.control.config import ControllerConfig
from agpt.control.grip import GripLaw

CFG = ControllerConfig()
#: The law without the lift's extra grip, so that forces below read as given.
FLAT = CFG.replace(lift_boost=0.0)


def _run(law: GripLaw, ticks: int, opening: float, force_n: float, shift_mm: float) -> float:
    out = 0.0
    for _ in range(ticks):
        out = law.update(opening, force_n, shift_mm)
    return out


def test_the_lift_adds_grip_to_the_initial_grasp() -> None:
    law = GripLaw(CFG, 20.0)
    law.start(1.0)
    assert law.active and law.force_n == pytest.approx(1.0 + CFG.lift_boost)


def test_grip_follows_the_load_from_the_first_hold() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    assert _run(law, 10, 800.0, 1.0, 0.5) == pytest.approx(1.0)  # no coupling during the lift
    law.couple(1.0, 0.1)  # first hold: 1 N carries a 0.1 mm shift
    # Twice the load shift: twice the force, reached at the rise rate limit.
    assert _run(law, 400, 800.0, 1.0, 0.2) == pytest.approx(2.0)
    # The load goes: back to the first hold's level, not below.
    assert _run(law, 800, 800.0, 1.0, 0.0) == pytest.approx(1.0)


def test_force_rises_no_faster_than_the_rate_limit() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    f1 = law.update(800.0, 1.0, 1.0)  # a jump to 10x the load (a slipping centroid)
    assert f1 - 1.0 == pytest.approx(FLAT.grip_rise_n_s * FLAT.period_s)


def test_a_slip_steps_the_grip_and_calibrates_the_ratio() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    law.slip(0.8, 0.2)  # it slipped at 0.8 N with a 0.2 mm load shift
    b = 1.0 + FLAT.slip_boost
    assert law.slips == 1
    assert law.force_n == pytest.approx(1.0 * b)  # at once, not rate-limited
    assert law.floor_n == pytest.approx(max(FLAT.relax_floor * 1.0, 0.8 * b))
    # The ratio only rises: the first hold's (10 N/mm) already covers 1.25 N at 0.2 mm.
    assert law.ratio_n_per_mm == pytest.approx(max(10.0, 1.0 * b / 0.2))
    assert law.ratio_floor_n_per_mm == pytest.approx(max(FLAT.relax_floor * 10.0, 0.8 * b / 0.2))


def test_a_stable_hold_eases_towards_its_floor_and_no_further() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(2.0)
    law.couple(2.0, 0.1)
    f = 0.0
    for _ in range(FLAT.ticks(FLAT.relax_after_s)):
        f = law.update(800.0, 2.0, 0.1, relax=True)
    assert f == pytest.approx(2.0)  # not before relax_after_s of stability ...
    for _ in range(FLAT.ticks(60.0)):
        f = law.update(800.0, 2.0, 0.1, relax=True)  # ... then down, under the same load ...
    assert f == pytest.approx(FLAT.relax_floor * 2.0)  # ... to the floor, and no further
    law.update(800.0, 2.0, 0.2, relax=False)  # unstable, and the load doubles
    assert law.level_n == pytest.approx(FLAT.relax_floor * 2.0)
    assert _run(law, 400, 800.0, 2.0, 0.2) == pytest.approx(2.0 * FLAT.relax_floor * 2.0)


def test_after_a_slip_the_hold_no_longer_eases() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(2.0)
    law.couple(2.0, 0.1)
    law.slip(1.6, 0.1)
    level = law.level_n
    for _ in range(FLAT.ticks(10.0)):
        law.update(800.0, 2.0, 0.0, relax=True)
    assert law.level_n == pytest.approx(level)


def test_a_later_slip_never_lowers_the_floor() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    law.slip(3.0, 0.3)
    floor = law.floor_n
    law.slip(1.0, 0.1)
    assert law.floor_n == pytest.approx(floor)


def test_two_slips_at_a_rising_force_give_the_load_trend() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    law.slip(1.0, 0.1, t_s=2.0)
    assert law.trend_n_s == 0.0  # one slip says nothing about a trend
    law.slip(1.5, 0.1, t_s=3.0)  # 0.5 N more needed one second later
    assert law.trend_n_s == pytest.approx(0.5 * (1.0 + FLAT.slip_boost))
    level = law.level_n
    law.update(800.0, 1.5, 0.0)
    assert law.level_n > level  # the level follows the trend
    law.slip(2.0, 0.1, t_s=3.0 + 2.0 * FLAT.trend_window_s)  # too long after: no new trend
    assert law.trend_n_s < 0.5 * (1.0 + FLAT.slip_boost)


def _squeeze(law: GripLaw, steps: list[float], step_n: float) -> float:
    """Raise the measured force in steps of ``step_n``; each step gives up ``steps[i]`` units."""
    opening, force = 800.0, FLAT.knee_start_n
    law.update(opening, force, 0.0)  # the anchor at knee_start_n
    for travel in steps:
        force += step_n
        opening -= travel
        law.update(opening, force, 0.0)
    return force


def test_knee_caps_the_force_where_the_wall_gives_way() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(0.5)
    law.couple(0.5, 0.05)
    step = FLAT.knee_step_n * 1.01
    # Three stiff steps (2 units each: the reference) and one as stiff again: no knee ...
    _squeeze(law, [2.0, 2.0, 2.0, 2.0], step)
    assert not law.knee_found
    # ... then a step 2.5x as compliant: the knee.
    law2 = GripLaw(FLAT, 20.0)
    law2.start(0.5)
    law2.couple(0.5, 0.05)
    force = _squeeze(law2, [2.0, 2.0, 2.0, 5.0], step)
    assert law2.knee_found
    assert law2.cap_n == pytest.approx(force)
    law2.slip(force, 0.05)  # even a slip cannot push past the knee
    assert law2.force_n <= law2.cap_n + 1e-12
    assert _run(law2, 200, 780.0, force, 10.0) <= law2.cap_n + 1e-12


def test_one_odd_reference_step_does_not_fake_a_knee() -> None:
    """The reference is the median of the first three steps: a stiff outlier among them (the
    fingers still moving, or a slip's step) does not make every later step look soft."""
    law = GripLaw(FLAT, 20.0)
    law.start(0.5)
    law.couple(0.5, 0.05)
    _squeeze(law, [0.0, 2.0, 2.0, 3.0, 3.0], FLAT.knee_step_n * 1.01)
    assert not law.knee_found


def test_rigid_object_never_shows_a_knee() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    opening, force = 800.0, 0.3
    for _ in range(100):  # about 0.7 N per unit: glass behind a skin
        force += 0.2
        opening -= 0.3
        law.update(round(opening), force, 0.0)
    assert not law.knee_found
    assert law.cap_n == 20.0


def test_force_units_round_to_the_firmer_side() -> None:
    law = GripLaw(FLAT, 20.0)
    assert law.force_units_at(0.501) == 26  # 25.05 units -> 26
    assert law.force_units_at(0.5) == 25  # a whole unit stays (a reading fed back)
    assert law.force_units_at(0.0) == 1
    assert law.force_units_at(50.0) == 1000
