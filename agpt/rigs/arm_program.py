"""The lab's arm program as the simulator rig plays it.

On hardware agpt does not move the arm: the lab's arm program does. The rig plays it on the
simulator: once both pads have squeezed the object (``steady_force_n`` per pad) with the opening
steady (within ``steady_opening_tol``) for ``steady_s``, it lifts the arm by ``lift_mm``; once the
lift has arrived it starts the configured disturbances (pour, pull), timed from that moment. With
``arm = "link"`` the host moves the arm instead and the program only follows the phase.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from agpt.hardware.base import Pose
from agpt.rigs.config import RigConfig
from agpt.sim.lift import LiftProgram

if TYPE_CHECKING:
    from agpt.sim.world import SimWorld


class ArmProgram:
    """The phases ``"grasp"``, ``"lifting"``, ``"lifted"``; call :meth:`on_frame` after every
    frame of physics and :meth:`on_arm_target` when the host moves the arm (lock held)."""

    def __init__(
        self, world: SimWorld, config: RigConfig, event: Callable[[str, str], None]
    ) -> None:
        self.world = world
        self.config = config
        self._event = event
        #: The lift and its phases (agpt.sim.lift, as a simulated trial lifts).
        self.lift = LiftProgram(world, config.lift_mm, config.lift_speed_mm_s)
        self.lifted_at_s: float | None = None  # time.monotonic() when the lift arrived
        #: Simulator truth: the heaviest mass carried intact since the lift (as the controller's
        #: summary counts it on the simulator path).
        self.max_mass_held_g: float | None = None
        self._steady_since: float | None = None
        self._steady_lo = 0
        self._steady_hi = 0

    @property
    def phase(self) -> str:
        """``"grasp"``, then ``"lifting"``, then ``"lifted"``."""
        return self.lift.phase

    def on_frame(self) -> None:
        """After every frame (lock held): play the program, keep the held mass."""
        self._step()
        self._track_held_mass()

    def _track_held_mass(self) -> None:
        if self.phase == "grasp":
            return
        t = self.world.truth().as_columns()
        carried = t.get("sim.contact", 0.0) > 0.5 and not t.get("sim.on_table", 0.0)
        intact = not t.get("sim.dropped", 0.0) and not t.get("sim.crushed", 0.0)
        mass = t.get("sim.mass_g")
        if carried and intact and mass is not None:
            self.max_mass_held_g = max(self.max_mass_held_g or 0.0, float(mass))

    def on_arm_target(self, target: Pose, speed_m_s: float) -> None:
        """The host moved the arm (arm link; called with the lock held)."""
        grasp_z = float(self.world.grasp_pose().position_m[2])
        z = float(target.position_m[2])
        self._event("arm", f"target z {1000 * (z - grasp_z):+.1f} mm at {1000 * speed_m_s:g} mm/s")
        if self.phase == "grasp" and z > grasp_z + 0.005:
            self.lift.phase = "lifting"  # the host's lift: the program only waits for it
            self._event("lift", f"the host lifts the arm {1000 * (z - grasp_z):g} mm")

    def _step(self) -> None:
        """Lift once the squeeze is steady; disturb once the lift has arrived."""
        cfg = self.config
        ready = self.lift.phase == "grasp" and cfg.arm == "program" and self._squeeze_steady()
        step = self.lift.step(ready)
        if step == "lift":
            self._event(
                "lift",
                f"squeeze steady for {cfg.steady_s:g} s at opening "
                f"{self._steady_lo}..{self._steady_hi}: lifting "
                f"{cfg.lift_mm:g} mm at {cfg.lift_speed_mm_s:g} mm/s",
            )
        elif step == "lifted":
            self.lifted_at_s = time.monotonic()
            self._event("lifted", f"arm {cfg.lift_mm:g} mm up")
            self._start_disturbances()

    def _squeeze_steady(self) -> bool:
        """Both pads squeeze the object (simulator truth) with the opening steady, for
        ``steady_s``."""
        cfg = self.config
        w = self.world
        truth = w.truth()
        if min(truth.normal_force_n) < cfg.steady_force_n:
            self._steady_since = None
            return False
        opening = w.gripper.read_state().opening
        if self._steady_since is None:
            self._steady_since, self._steady_lo, self._steady_hi = w.t_s, opening, opening
            return False
        lo, hi = min(self._steady_lo, opening), max(self._steady_hi, opening)
        if hi - lo > cfg.steady_opening_tol:
            self._steady_since, self._steady_lo, self._steady_hi = w.t_s, opening, opening
            return False
        self._steady_lo, self._steady_hi = lo, hi
        return w.t_s - self._steady_since >= cfg.steady_s

    def _start_disturbances(self) -> None:
        from agpt.sim.disturbances import Pour, Push

        cfg = self.config
        w = self.world
        t = w.t_s
        if cfg.pour_g_s > 0:
            w.add_disturbance(
                Pour(
                    start_s=t + cfg.pour_delay_s,
                    duration_s=cfg.pour_duration_s,
                    rate_g_s=cfg.pour_g_s,
                    jitter=cfg.pour_jitter,
                )
            )
            self._event(
                "pour",
                f"{cfg.pour_g_s:g} g/s from {cfg.pour_delay_s:g} s after the lift "
                f"for {cfg.pour_duration_s:g} s",
            )
        if cfg.pull_n > 0:
            w.add_disturbance(
                Push(
                    "pull",
                    start_s=t + cfg.pull_delay_s,
                    duration_s=cfg.pull_duration_s,
                    force_n=cfg.pull_n,
                    profile="ramp",
                    rise_s=cfg.pull_rise_s,
                )
            )
            self._event(
                "pull",
                f"{cfg.pull_n:g} N (ramp {cfg.pull_rise_s:g} s) from {cfg.pull_delay_s:g} s "
                f"after the lift for {cfg.pull_duration_s:g} s",
            )
