"""The run metrics on synthetic series: drops, crushes, held mass, force ratios, reaction."""

from __future__ import annotations

import numpy as np

from agpt.eval.metrics import crush_index, drop_index, held_mask, reaction_s, suite_metrics
from agpt.eval.spec import LOST_TICKS, RunSpec, Series
from agpt.sim.catalog import cylinder_spec


def _series(n: int = 400, **over: np.ndarray) -> Series:
    t = np.arange(n) / 160.0
    base = {
        "t_s": t,
        "holding": t >= 0.5,
        "adapting": np.zeros(n, dtype=bool),
        "command": np.full(n, 700.0),
        "opening": np.full(n, 702.0),
        "force_n": np.full(n, 2.0),
        "normal_n": np.full(n, 2.0),
        "load_n": np.full(n, 1.0),
        "mass_g": 100.0 + 10.0 * t,
        "water_g": 10.0 * t,
        "contact": t >= 0.4,
        "on_table": t < 0.7,  # lifted off from 0.7 s
        "dropped": np.zeros(n, dtype=bool),
        "crushed": np.zeros(n, dtype=bool),
        "slip_mm": np.zeros(n),
    }
    base.update(over)
    return Series(**base, t_hold_s=1.0)  # type: ignore[arg-type]


def test_contact_lost_while_held_is_a_drop() -> None:
    s = _series()
    contact = s.contact.copy()
    contact[300:] = False  # slid out onto the table: no simulator drop latch
    s.contact = contact
    assert drop_index(s) == 300
    contact[300 : 300 + LOST_TICKS - 1] = False
    contact[300 + LOST_TICKS - 1 :] = True  # a flicker shorter than LOST_TICKS is not a drop
    assert drop_index(s) is None


def test_back_on_the_table_is_a_drop_and_not_held() -> None:
    s = _series()
    on_table = s.on_table.copy()
    on_table[320:] = True  # slid down onto the table while the fingers still touch it
    s.on_table = on_table
    assert drop_index(s) == 320
    held = held_mask(s)
    assert not held[:112].any()  # on the table before the lift: the pads do not carry it
    assert held[112:320].all() and not held[320:].any()


def test_crush_just_before_a_drop_is_the_slip_out_transient() -> None:
    n = 400
    dropped = np.zeros(n, dtype=bool)
    dropped[350:] = True
    crushed = np.zeros(n, dtype=bool)
    crushed[340:] = True  # 62 ms before the drop
    slip = np.zeros(n)
    slip[320:] = np.linspace(0.0, 15.0, n - 320)  # sliding out from 0.125 s before the flag
    s = _series(dropped=dropped, crushed=crushed, slip_mm=slip)
    assert crush_index(s) is None  # the pads snapping in as it leaves
    slip_late = np.zeros(n)
    slip_late[342:] = np.linspace(0.0, 15.0, n - 342)  # the slide begins after the flag
    for at_rest in (np.zeros(n), slip_late):
        s.slip_mm = at_rest
        assert crush_index(s) == 340  # pressed past its limit, then slid out of the dent
    crushed[:] = False
    crushed[360:] = True  # after the drop: no crush of a held object
    s.slip_mm = np.zeros(n)
    assert crush_index(s) is None
    crushed[:] = False
    crushed[200:] = True  # 0.9 s before: a real squeeze
    s.slip_mm = slip
    assert crush_index(s) == 200
    held = held_mask(s)
    assert held[199] and not held[200:].any()


def test_suite_metrics_ratios_and_reaction() -> None:
    obj = cylinder_spec(friction=0.5)
    command = np.full(400, 700.0)
    command[280:] = 690.0  # the first change 0.25 s after the onset at t = 1.5 s
    slip = np.zeros(400)
    slip[260:] = 0.4  # after the onset (tick 240)
    s = _series(command=command, slip_mm=slip)
    spec = RunSpec("suite", "x", "grip_law", obj, 0, window_s=(0.5, 2.0))
    m = suite_metrics(s, spec)
    assert m["success"] and not m["crushed"] and not m["dropped_before_onset"]
    # normal 2 N against a minimum of 1 N / (2 * 0.5) = 1 N
    assert m["mean_force_ratio"] == 2.0 and m["peak_force_ratio"] == 2.0
    assert m["reaction_s"] == 0.25
    assert m["slip_mm"] == 0.4
    assert abs((reaction_s(s, 1.0, 2.0) or 0.0) - 0.75) < 1e-9
    assert reaction_s(s, 1.0, 1.6) is None  # no change before the end of the window


def test_a_drop_before_the_onset_is_told_apart() -> None:
    obj = cylinder_spec(friction=0.5)
    contact = np.arange(400) / 160.0 >= 0.4
    contact[200:] = False  # lost at 1.25 s, before the onset at 1.5 s
    s = _series(contact=contact)
    m = suite_metrics(s, RunSpec("suite", "x", "grip_law", obj, 0, window_s=(0.5, 2.0)))
    assert not m["success"] and m["dropped"] and m["dropped_before_onset"]


def test_reaction_counts_a_tightening_force_set_point() -> None:
    from agpt.eval.metrics import REACTION_FORCE_RISE

    force = np.full(400, 100.0)
    force[200:] = 101.0  # the set-point wavers by a unit: not a reaction
    force[260:] = 100.0 * (1.0 + REACTION_FORCE_RISE) + 1.0
    s = _series(command_force=force)
    # the opening command never changes; the force set-point tightens at tick 260
    assert reaction_s(s, 180 / 160.0, 3.0) == (260 - 180) / 160.0
    command = np.full(400, 700.0)
    command[190:] = 701.0  # opening turned *up* (looser): not a reaction either
    s = _series(command=command)
    assert reaction_s(s, 180 / 160.0, 3.0) is None


def test_adapt_recovery_and_excess_force() -> None:
    from agpt.eval.metrics import adapt_recovery, excess_force_n

    adapting = np.zeros(400, dtype=bool)
    assert adapt_recovery(_series(adapting=adapting)) == {
        "entered_adapt": False,
        "recovered": False,
    }
    adapting[200:300] = True
    assert adapt_recovery(_series(adapting=adapting))["recovered"]  # held after tick 300
    adapting[300:] = True
    assert not adapt_recovery(_series(adapting=adapting))["recovered"]  # adapting to the end
    s = _series()  # grip 2 N, load 1 N, mu 0.5: minimum 1 N
    assert excess_force_n(s, np.ones(400, dtype=bool), 0.5) == 1.0


def test_initial_grasp_ratio_and_slip_at_the_lift() -> None:
    from agpt.eval.metrics import initial_grasp

    s = _series()  # first hold at 1.0 s: grip 2 N over a 1 N minimum (mu 0.5)
    assert initial_grasp(s, 0.5) == {"initial_force_ratio": 2.0, "lift_slipped": False}
    slip = np.zeros(400)
    slip[150:] = 3.0  # slid 3 mm during the lift, before the first hold at tick 160
    assert initial_grasp(_series(slip_mm=slip), 0.5)["lift_slipped"]


def test_slip_reaction_is_timed_from_the_first_slip() -> None:
    from agpt.eval.metrics import SLIP_ONSET_MM, slip_reaction_s

    force = np.full(400, 100.0)
    force[250:] = 140.0  # the grip steps 10 ticks after the slip began
    slip = np.zeros(400)
    slip[240:] = np.linspace(0.0, 3.0, 160)  # the object starts to move at tick 240
    k_slip = int(np.flatnonzero(slip >= SLIP_ONSET_MM)[0])
    s = _series(command_force=force, slip_mm=slip)
    s.force_channel = True
    assert abs((slip_reaction_s(s, 1.0, 3.0) or 0.0) - (250 - k_slip) / 160.0) < 1e-9
    assert slip_reaction_s(_series(command_force=force), 1.0, 3.0) is None  # it never slipped
    force[:] = 100.0
    force[k_slip:] = 140.0  # a step on the slip's own tick: no delay
    assert slip_reaction_s(_series(command_force=force, slip_mm=slip), 1.0, 3.0) == 0.0
