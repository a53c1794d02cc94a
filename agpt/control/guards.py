"""Guards: pure predicates of (TickInputs, ControllerConfig) -> bool, one per transition.

Pure means no side effects and no state of their own: the loop keeps the run counters in
:class:`~agpt.control.states.TickInputs`, the guards only compare. Real-time: called every tick.
"""

from __future__ import annotations

from collections.abc import Callable

from agpt.control.config import ControllerConfig
from agpt.control.states import TickInputs

Guard = Callable[[TickInputs, ControllerConfig], bool]


def fault(i: TickInputs, c: ControllerConfig) -> bool:
    return i.fault_reason != ""


def deadline_passed(i: TickInputs, c: ControllerConfig) -> bool:
    return i.deadline_tick >= 0 and i.tick >= i.deadline_tick


def start_requested(i: TickInputs, c: ControllerConfig) -> bool:
    return i.start_requested


def arrived(i: TickInputs, c: ControllerConfig) -> bool:
    # Two ticks in the state so that a move started on entry has been seen by the devices.
    return i.ticks_in_state >= 2 and not i.arm_moving and not i.gripper_moving


def contact(i: TickInputs, c: ControllerConfig) -> bool:
    return i.contact_run >= c.contact_ticks


def grasp_settled(i: TickInputs, c: ControllerConfig) -> bool:
    return i.ticks_in_state >= c.ticks(c.grasp_settle_s) and not i.gripper_moving


def lifted(i: TickInputs, c: ControllerConfig) -> bool:
    return i.ticks_in_state >= 2 and not i.arm_moving


def object_lost(i: TickInputs, c: ControllerConfig) -> bool:
    return i.lost_run >= c.lost_ticks


def object_unloaded(i: TickInputs, c: ControllerConfig) -> bool:
    return c.grounded_cue and i.unloaded_run >= c.ticks(c.unloaded_s)


def release_requested(i: TickInputs, c: ControllerConfig) -> bool:
    return i.release_requested


def unstable(i: TickInputs, c: ControllerConfig) -> bool:
    return c.adapt and i.unstable_run >= c.unstable_ticks


def stable_settled(i: TickInputs, c: ControllerConfig) -> bool:
    return i.stable_run >= c.ticks(c.stable_settle_s)


def disturbance_over(i: TickInputs, c: ControllerConfig) -> bool:
    # Only once adaptation has had the quiet time itself: entering ADAPT resets nothing here.
    q = c.ticks(c.quiet_s)
    return i.ticks_in_state >= q and i.quiet_run >= q


def released(i: TickInputs, c: ControllerConfig) -> bool:
    return (
        i.release_opened
        and i.fingers_open
        and i.ticks_in_state >= 2
        and not i.gripper_moving
        and not i.arm_moving
    )


def fault_cleared(i: TickInputs, c: ControllerConfig) -> bool:
    return i.fault_reason == "" and i.reset_requested


GUARDS: dict[str, Guard] = {
    name: fn
    for name, fn in globals().items()
    if callable(fn)
    and not name.startswith("_")
    and name not in ("Callable", "Guard")
    and getattr(fn, "__module__", "") == __name__
}
