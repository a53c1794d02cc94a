"""A gripper state some milliseconds old (a serial link's) grasps as the instant one: the loop
extrapolates the closing fingers' opening by its velocity times the state's age."""

from __future__ import annotations

from typing import Any

import pytest

from agpt.control.config import ControllerConfig
from agpt.control.episode import SimEpisode
from agpt.rigs.compare import LINK_STATUS_AGE_FRAMES, simulator_run
from agpt.sim.disturbances import Pour

pytestmark = pytest.mark.sim


def test_an_old_state_grasps_and_pours_as_the_instant_one(engine_factory: Any) -> None:
    cfg = ControllerConfig()
    episode = SimEpisode(
        "milk_bottle",
        "test",
        [Pour(start_s=1.0, duration_s=60.0, rate_g_s=25.0, jitter=0.1)],
        seed=2,
        duration_s=12.0,  # to the drop, near the limit of its crush force
    )
    now = simulator_run(episode, cfg, engine_factory())
    old = simulator_run(episode, cfg, engine_factory(), LINK_STATUS_AGE_FRAMES)
    assert now.outcome == old.outcome == "dropped"
    # With the extrapolation switched off (Controller._opening_now returning the read), the
    # initial grasp came a unit looser and the drop 10 % earlier: this assertion failed.
    assert old.max_mass_held_g == pytest.approx(now.max_mass_held_g, rel=0.03)


def test_the_opening_is_extrapolated_only_while_the_fingers_close(engine_factory: Any) -> None:
    from agpt.control.backend import SimBackend
    from agpt.control.loop import Controller
    from agpt.control.states import State
    from agpt.sim.catalog import find_object
    from agpt.sim.world import SimWorld

    cfg = ControllerConfig()
    world = SimWorld(find_object("test", "ink"), seed=0)
    ctrl = Controller(SimBackend(world), engine_factory(), cfg, object_width_mm=50.0)
    age = 0.005
    ctrl.fsm.state = State.CLOSING
    assert ctrl._opening_now(800.0, age) == 800.0  # no earlier read: as read
    # Closing at 2 units a tick (320 units/s): 1.6 units further on than the 5 ms old read.
    assert ctrl._opening_now(798.0, age) == pytest.approx(798.0 - 2.0 / cfg.period_s * age)
    assert ctrl._opening_now(796.0, 0.0) == 796.0  # a state of the instant
    ctrl.fsm.state = State.HOLD
    assert ctrl._opening_now(790.0, age) == 790.0  # holding: read as it is
