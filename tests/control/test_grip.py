"""The grip-force law (agpt.control.grip): load coupling, easing, slips, the knee, rate limits."""

from __future__ import annotations

import math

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


def _wall_opening(force_n: float, limit_n: float, k0_n_per_mm: float) -> float:
    """The opening (device units, whole) at a grip force on a thin wall that softens to its
    limit load as the simulator's does (F = P (2u - u^2), skins of 10 N/mm in series)."""
    u = 1.0 - math.sqrt(max(1.0 - force_n / limit_n, 0.0))
    squeeze_mm = u * 2.0 * limit_n / k0_n_per_mm + force_n / 10.0
    return float(round(800.0 - squeeze_mm * 1000.0 / 70.0))


@pytest.mark.parametrize(("limit_n", "k0"), [(1.15, 1.5), (2.4, 2.0), (3.0, 3.0)])
def test_the_limit_load_is_found_before_the_wall_gives_way(limit_n: float, k0: float) -> None:
    """A force rising slowly on a thin wall: the parabola through (squeeze, force) points finds
    the limit load, and the cap stops the force below it, without any object fact."""
    law = GripLaw(FLAT, 20.0)
    law.start(0.3)
    law.couple(0.3, 0.05)
    force = 0.3
    while force < limit_n and law.cap_n > force:
        force += 0.01
        law.update(_wall_opening(force, limit_n, k0), round(force / 0.02) * 0.02, 0.0)
    assert law.knee_found
    assert force < limit_n  # stopped before the peak ...
    assert force > 0.8 * limit_n  # ... and not far below it
    assert law.limit_n == pytest.approx(limit_n, rel=0.15)
    law.slip(force, 0.05)  # even a slip cannot push past the cap
    assert law.force_n <= law.cap_n + 1e-12
    assert _run(law, 200, _wall_opening(force, limit_n, k0), force, 10.0) <= law.cap_n + 1e-12


def test_a_few_noisy_points_do_not_fake_a_limit() -> None:
    """Whole-unit openings over a short squeeze make any parabola fit: the fit waits for enough
    points, travel and a bend that stands out of the scatter."""
    law = GripLaw(FLAT, 20.0)
    law.start(0.5)
    law.couple(0.5, 0.05)
    opening, force = 800.0, 0.3
    for travel in [0.0, 2.0, 1.0, 2.0, 0.0, 1.0]:
        force += FLAT.knee_step_n * 1.01
        opening -= travel
        law.update(opening, force, 0.0)
    assert not law.knee_found


@pytest.mark.parametrize("units_per_n", [0.3, 0.8, 1.4, 3.0])
def test_rigid_object_never_shows_a_knee(units_per_n: float) -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    force = 0.3
    for _ in range(95):  # glass behind a skin: a straight line in whole units
        force += 0.2
        law.update(float(round(800.0 - force * units_per_n)), round(force / 0.02) * 0.02, 0.0)
    assert not law.knee_found
    assert law.cap_n == 20.0


def test_a_violent_slip_adds_a_transient_that_fades_once_still() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    law.slip(1.0, 0.1, severity=3.0)
    b = FLAT.slip_boost
    assert law.level_n == pytest.approx(1.0 + b)
    assert law.transient_n == pytest.approx(2.0 * b)
    assert law.force_n == pytest.approx(1.0 + 3.0 * b)  # all at once
    law.slip(1.6, 0.1, severity=4.0, continuing=True)  # the same slip, harder: more transient
    assert law.level_n == pytest.approx(1.0 + b)
    assert law.transient_n == pytest.approx(3.0 * b)
    _run(law, 4 * FLAT.ticks(FLAT.transient_tau_s), 800.0, 1.0, 0.0)  # still for 4 tau
    assert law.transient_n < 0.05 * 3.0 * b
    assert law.force_n == pytest.approx(law.level_n, rel=0.05)


def test_a_jump_on_a_compliant_wall_stops_at_the_force_it_has_carried() -> None:
    """A slip's step on a wall whose squeeze shows goes at once only as far as the wall has
    already carried; the rest comes at the rate limit, watched by the limit-load fit."""
    law = GripLaw(FLAT, 20.0)
    law.start(0.3)
    law.couple(0.3, 0.05)
    force = 0.3
    while force < 0.8:
        force += 0.01
        law.force_n = force  # the law asked for it (a force it did not ask for proves nothing)
        law.update(_wall_opening(force, 1.15, 1.5), force, 0.0)
    law.update(_wall_opening(0.7, 1.15, 1.5), 0.7, 0.0)  # eased back to 0.7 N
    law.force_n = 0.7
    law.slip(0.7, 0.05)  # 0.7 x 1.35 = 0.945 N wanted
    assert law.force_n == pytest.approx(0.8, abs=0.011)  # at once: up to the carried 0.8 N
    rigid = GripLaw(FLAT, 20.0)
    rigid.start(0.7)
    rigid.couple(0.7, 0.05)
    rigid.slip(0.7, 0.05)
    assert rigid.force_n == pytest.approx(0.7 * (1.0 + FLAT.slip_boost))  # no squeeze seen


def test_force_units_round_to_the_firmer_side() -> None:
    law = GripLaw(FLAT, 20.0)
    assert law.force_units_at(0.501) == 26  # 25.05 units -> 26
    assert law.force_units_at(0.5) == 25  # a whole unit stays (a reading fed back)
    assert law.force_units_at(0.0) == 1
    assert law.force_units_at(50.0) == 1000


def test_a_force_creeping_past_the_estimate_does_not_carry_the_cap() -> None:
    """Once the fitted limit says there is no room, the cap holds: a force that creeps up by
    steps (a trend, a load) does not raise it with each new point."""
    law = GripLaw(FLAT, 20.0)
    law.start(0.3)
    law.couple(0.3, 0.05)
    force = 0.3
    while law.cap_n > force:
        force += 0.01
        law.update(_wall_opening(force, 2.3, 1.8), force, 0.0)
    cap = law.cap_n
    for _ in range(10):  # the measured force creeps on above the cap, point after point
        force += FLAT.knee_step_n * 1.5
        law.update(_wall_opening(min(force, 2.29), 2.3, 1.8), force, 0.0)
    assert law.cap_n <= cap + 1e-12


#: A probe slow enough that the set-point follows it below the fall rate limit.
PROBE = CFG.replace(lift_probe_rate=0.5, probe_margin=0.25)


def test_the_lift_probe_eases_until_the_first_slip_then_holds_a_margin_over_it() -> None:
    law = GripLaw(PROBE, 20.0)
    law.start(1.0)
    assert law.probing and law.force_n == pytest.approx(1.0)  # no lift boost with the probe
    f = _run(law, 80, 800.0, 1.0, 0.0)  # half a second at 0.5 / s: e^-0.25 of the start
    assert f == pytest.approx(math.exp(-0.25), rel=0.02)
    law.slip(f, 0.05, 0.5)  # the skin shows the slip at the force the probe reached
    assert not law.probing and law.probe_slip_n == pytest.approx(f)
    held = f * (1.0 + PROBE.probe_margin)
    assert law.force_n == pytest.approx(held)  # at once, not at the rise rate limit
    # The found level holds: a stable hold does not ease below it.
    law.couple(held, 0.05)
    assert _run(law, 800, 800.0, held, 0.05) == pytest.approx(held)


def test_the_lift_probe_stops_at_the_least_grip() -> None:
    law = GripLaw(PROBE, 20.0)
    law.start(1.0)
    _run(law, 800, 800.0, 1.0, 0.0)  # no slip: down to grip_min_n, and no further
    assert not law.probing and law.force_n == pytest.approx(PROBE.grip_min_n)
    assert law.floor_n == pytest.approx(PROBE.grip_min_n)


def test_adapt_ends_the_probe_where_it_is() -> None:
    law = GripLaw(PROBE, 20.0)
    law.start(1.0)
    f = _run(law, 40, 800.0, 1.0, 0.0)
    law.couple(f, 0.05)
    law.enter_adapt()  # the estimator calls the grasp unstable before the skin shows a slip
    assert not law.probing and law.floor_n == pytest.approx(law.level_n)
    assert _run(law, 80, 800.0, f, 0.05) >= f - 1e-9  # no more easing


def test_without_the_probe_the_shipped_lift_is_unchanged() -> None:
    assert CFG.lift_probe_rate == 0.0
    law = GripLaw(CFG, 20.0)
    law.start(1.0)
    assert not law.probing


def test_the_estimator_alone_never_ratchets_the_grip_past_what_the_sensors_showed() -> None:
    """Instabilities the skin did not show (the estimator's margin alone, entry after entry,
    as a shake can give) step the grip like a slip, but only up to adapt_rise_max x the grip
    the sensors have shown the load needs; ADAPT's own rise stops there too. A skin slip
    raises that bound."""
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    ceiling = FLAT.adapt_rise_max * 1.0
    for k in range(20):  # twenty estimator-only instabilities, one every 0.5 s
        law.estimator_slip(law.force_n, 0.1, t_s=0.5 * k)
        law.enter_adapt()
        for _ in range(40):
            law.tighten()
            law.update(800.0, law.force_n, 0.1)
    assert law.level_n <= ceiling + 1e-9 and law.force_n <= ceiling + 1e-9
    assert law.level_n > 1.0 + FLAT.slip_boost - 1e-9  # the first steps were taken
    # The same twenty as skin slips ratchet (each slip shows the load needs more).
    skin = GripLaw(FLAT, 20.0)
    skin.start(1.0)
    skin.couple(1.0, 0.1)
    for k in range(20):
        skin.slip(skin.force_n, 0.1, t_s=0.5 * k)
        for _ in range(40):
            skin.update(800.0, skin.force_n, 0.1)
    assert skin.level_n > 2.0 * ceiling
    # After a skin slip the estimator may go adapt_rise_max over the slip's level.
    law.slip(law.force_n, 0.1, t_s=20.0)
    stepped = law.level_n
    for _ in range(5):
        law.estimator_slip(law.force_n, 0.1, t_s=30.0)
        for _ in range(40):
            law.update(800.0, law.force_n, 0.1)
    assert stepped < law.level_n <= FLAT.adapt_rise_max * stepped + 1e-9


def test_the_skins_squeeze_is_no_wall_squeeze() -> None:
    """Glass behind the pads' skins (10 N/mm across): the fingers travel, the wall does not.
    With the skins' squeeze taken off, no compliance is seen and a slip's step goes at once."""
    law = GripLaw(FLAT, 20.0)
    law.start(0.3)
    law.couple(0.3, 0.05)
    force = 0.3
    for _ in range(150):  # to 7.8 N: 0.75 mm, 11 units of the fingers' travel, all the skins'
        force += 0.05
        law.force_n = force
        law.update(float(round(800.0 - force / 10.0 * 1000.0 / 70.0)), force, 0.0)
    assert law._x_max < 1.5  # nothing of it is the wall's (but the whole-unit reading)
    law.force_n = 1.0
    law.slip(1.0, 0.05)
    assert law.force_n == pytest.approx(1.0 * (1.0 + FLAT.slip_boost))


def test_the_fit_starts_again_on_the_force_channel() -> None:
    """The initial grasp's points (position control: the force lags the squeeze, so the curve
    looks straighter than the wall is) are dropped at the lift; the fit on the force channel's
    points alone finds the limit load."""
    limit_n, k0 = 2.4, 2.0
    law = GripLaw(FLAT, 20.0)
    force = 0.3
    while force < 0.8:  # the touch: the opening lags 3 units behind the wall's
        force += 0.02
        law.update(_wall_opening(force, limit_n, k0) + 3.0 * force, force, 0.0)
    assert law._n_points > 0
    law.start(force)
    assert law._n_points == 0  # the fit starts again ...
    law.couple(force, 0.05)
    while force < limit_n and law.cap_n > force:
        force += 0.01
        law.force_n = force
        law.update(_wall_opening(force, limit_n, k0), round(force / 0.02) * 0.02, 0.0)
    assert law.knee_found  # ... and finds the limit from its own points
    assert 0.85 * limit_n < force < limit_n
    assert law.limit_n == pytest.approx(limit_n, rel=0.05)


def test_past_what_a_thin_wall_carried_the_grip_rises_slowly_unless_it_slides() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(0.3)
    law.couple(0.3, 0.05)
    force = 0.3
    while force < 0.8:  # the wall has shown its give and carried 0.8 N
        force += 0.01
        law.force_n = force
        law.update(_wall_opening(force, 1.15, 1.5), force, 0.0)
    law.level_n = 1.0  # asked for more than the wall has carried
    opening = _wall_opening(0.81, 1.15, 1.5)
    law.force_n = 0.81  # at the edge of what it carried
    still = law.update(opening, 0.81, 0.0) - 0.81
    assert still == pytest.approx(FLAT.wall_rise_n_s * FLAT.period_s)
    law.force_n = 0.81
    sliding = law.update(opening, 0.81, 0.0, still=False) - 0.81
    assert sliding == pytest.approx(FLAT.grip_rise_n_s * FLAT.period_s)


def test_on_a_thin_wall_a_sliding_centroid_is_no_load() -> None:
    """While the object slides (and for slip_blank_s after), the pads' centroids are thrown
    about: on a wall that gives, the load coupling holds what it saw while the skin was still;
    on a rigid object it follows (part of a tug's shift is the tug)."""
    for compliant in (True, False):
        law = GripLaw(FLAT, 20.0)
        law.start(0.5)
        law.couple(0.5, 0.1)  # 5 N/mm
        law._x_max = 10.0 if compliant else 0.0
        law.update(800.0, 0.5, 0.1)
        law.update(800.0, 0.5, 0.4, still=False)  # the centroid jumps with the slide
        if compliant:
            assert law._sensed_n == pytest.approx(0.5)
        else:
            assert law._sensed_n == pytest.approx(2.0)


def test_an_unloading_read_as_a_slip_is_undone() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    law.slip(1.5, 0.3, t_s=2.0)  # a pull's slip: the step and the ratio it calibrates
    before = (law.level_n, law.floor_n, law.ratio_n_per_mm, law.trend_n_s)
    law.slip(3.0, 0.35, t_s=3.0)  # the pull ends: the skin springs back, read as a slip
    assert law.level_n > before[0] and law.trend_n_s > 0.0
    law.unload()
    assert (law.level_n, law.floor_n, law.ratio_n_per_mm, law.trend_n_s) == before
    assert law.transient_n == 0.0
    law.unload()  # only the last slip is undone, once
    assert law.level_n == before[0]
    force = law.force_n
    _run(law, 160, 800.0, force, 0.05)
    assert law.force_n <= force - 0.9 * FLAT.grip_fall_n_s  # the grip comes down again


def test_easing_is_set_while_the_grip_comes_down_to_a_lower_load() -> None:
    law = GripLaw(FLAT, 20.0)
    law.start(1.0)
    law.couple(1.0, 0.1)
    _run(law, 400, 800.0, 1.0, 0.3)  # a pull: three times the load, reached
    assert law.force_n == pytest.approx(3.0) and not law.easing
    law.update(800.0, 3.0, 0.1)  # the pull ends
    assert law.easing
    _run(law, 800, 800.0, 1.0, 0.1)  # down at grip_fall_n_s, then at the target
    assert law.force_n == pytest.approx(1.0) and not law.easing
