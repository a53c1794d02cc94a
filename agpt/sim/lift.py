"""The one program around a grasp on the simulator: lift when the grasp is ready, then disturb.

Whoever holds the object (the scripted operator of a trial, the controller behind the simulator
rig) decides when the grasp is ready; :class:`LiftProgram` then lifts the arm by ``lift_mm`` at
``lift_speed_mm_s`` and says on which frame the lift has arrived, the moment the disturbances are
timed from.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agpt.sim.world import SimWorld

#: The program's phases, in order.
LIFT_PHASES = ("grasp", "lifting", "lifted")


class LiftProgram:
    """``phase`` is ``"grasp"``, then ``"lifting"``, then ``"lifted"``; call :meth:`step` once
    per frame."""

    def __init__(self, world: SimWorld, lift_mm: float, lift_speed_mm_s: float) -> None:
        self.world = world
        self.lift_mm = lift_mm
        self.lift_speed_mm_s = lift_speed_mm_s
        self.phase = LIFT_PHASES[0]

    def step(self, ready: bool, holding: bool = True) -> str | None:
        """``ready``: the grasp may be lifted now (read while in ``"grasp"``); ``holding``: the
        lift still carries the grasp (read while ``"lifting"``: a lift whose grasp was let go
        never arrives). Returns ``"lift"`` on the frame the arm starts up, ``"lifted"`` on the
        frame it has arrived (start the disturbances then, at ``world.t_s``), else None."""
        w = self.world
        if self.phase == "grasp":
            if ready:
                w.arm.move_to(w.grasp_pose((0.0, 0.0, self.lift_mm)), self.lift_speed_mm_s / 1e3)
                self.phase = "lifting"
                return "lift"
        elif self.phase == "lifting" and holding and not w.arm.is_moving():
            self.phase = "lifted"
            return "lifted"
        return None
