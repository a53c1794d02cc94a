"""Closed loop on the simulator with the shipped models: water poured into a held bottle, with and
without adaptation. Runs only on trained models (the placeholders carry no behaviour)."""

from __future__ import annotations

import pytest

from agpt.control.config import ControllerConfig
from agpt.control.episode import SimEpisode, load_engine, run_sim_episode

pytest.importorskip("mujoco")


def _pour(obj: str, adapt: bool) -> tuple[float, str]:
    from agpt.sim.disturbances import Pour

    engine = load_engine()
    if engine.stability.is_placeholder:
        pytest.skip("models/ holds placeholders: closed-loop behaviour needs trained models")
    ep = SimEpisode(
        obj,
        disturbances=[Pour(start_s=1.0, duration_s=60.0, rate_g_s=25.0, jitter=0.1)],
        duration_s=14.0,
    )
    _, s = run_sim_episode(ep, ControllerConfig(adapt=adapt), engine)
    assert s.max_mass_held_g is not None
    return s.max_mass_held_g, s.outcome


@pytest.mark.slow
def test_wine_bottle_adaptation_keeps_what_the_plain_grasp_drops() -> None:
    """The wine bottle full weighs 1.85x its empty mass and the demonstrated grasp holds about
    1.1-1.4x the empty minimum, so without adaptation it drops on the way (the evaluation's
    three seeds: 169 +- 34 g of 240 g); adapted, it is held full."""
    held_hold, outcome_hold = _pour("wine_bottle", adapt=False)
    held_adapt, outcome_adapt = _pour("wine_bottle", adapt=True)
    assert outcome_hold == "dropped", (held_hold, outcome_hold)
    assert outcome_adapt == "holding", (held_adapt, outcome_adapt)
    assert held_adapt >= 239.0 > held_hold, (held_hold, held_adapt)


@pytest.mark.slow
def test_milk_bottle_adaptation_holds_more_water() -> None:
    """No object fact reaches the controller: the bottle's crush limit is sensed (the vertex of
    its force-squeeze curve), not given. Measured with the shipped models at 25 g/s: 215 g
    adapted (its limit is 211 g) against 66 g held without adaptation."""
    held_hold, outcome_hold = _pour("milk_bottle", adapt=False)
    held_adapt, outcome_adapt = _pour("milk_bottle", adapt=True)
    assert held_adapt > held_hold * 1.5, (held_hold, held_adapt)
    # Poured past what 2 pads hold under the crush force, both slip out in the end; the force
    # spike as the bottle leaves the pads is not a crush (the evaluation's reading of sim truth).
    assert outcome_hold == outcome_adapt == "dropped", (outcome_hold, outcome_adapt)


def test_a_tug_is_caught_by_the_skin_within_the_human_reaction_time() -> None:
    """A 0.15 s tug of twice the wine bottle's weight: the slip statistic (taxel changes over
    their still variance) calls the slip within a few ticks, the grip steps up by how hard the
    skin shakes, and the bottle is kept; while it is held still the statistic stays near 1."""
    from agpt.control.backend import SimBackend
    from agpt.control.loop import Controller
    from agpt.control.states import State
    from agpt.eval.suite import case_disturbance, cases_by_name
    from agpt.sim.catalog import load_builtin_objects
    from agpt.sim.world import SimWorld

    engine = load_engine()
    if engine.stability.is_placeholder:
        pytest.skip("models/ holds placeholders: closed-loop behaviour needs trained models")
    obj = load_builtin_objects("test")["wine_bottle"]
    tug, _ = case_disturbance(cases_by_name(["pull_impulse_2w"])[0], obj)
    world = SimWorld(obj, seed=0, approach_mm=10.0)
    ctrl = Controller(SimBackend(world, (tug,)), engine, ControllerConfig(), object_width_mm=48.0)
    stats: list[tuple[float, float, str]] = []
    ctrl.on_tick.append(lambda c: stats.append((c.backend.now_s(), c.slip_stat, c.state.name)))
    summary = ctrl.run(6.0)
    assert summary.outcome == "holding", summary
    assert not world.truth().dropped
    t_hold = next(t for t, _, st in stats if st == State.HOLD.name)
    still = [x for t, x, st in stats if st == State.HOLD.name and t < t_hold + 0.45]
    assert 0.2 < sorted(still)[len(still) // 2] < 3.0, still
    onset = t_hold + 0.5  # the suite's onset after the first hold
    caught = [t for t, x, _ in stats if t >= onset and x > ControllerConfig().slip_stat]
    assert caught and caught[0] - onset <= 0.075, caught[:3]
