"""The backend contract: where a controller's devices live and how their time advances.

A :class:`Backend` holds the three devices of :mod:`agpt.hardware.base` and a clock. The control
loop reads the devices, decides, writes, and calls :meth:`Backend.advance` to end the tick. The
simulator (``agpt.control.backend.SimBackend``), the hardware (``HardwareBackend``) and a recorded
run (:class:`agpt.data.replay.ReplayBackend`) are backends.
"""

from __future__ import annotations

import abc
import contextlib

from agpt.hardware.base import ArmPose, Gripper, Pose, TactileSensor


class Backend(abc.ABC):
    gripper: Gripper
    tactile: TactileSensor
    arm: ArmPose
    #: True when time advances only when the controller says so (simulation).
    lockstep: bool = False
    overruns: int = 0

    @abc.abstractmethod
    def now_s(self) -> float:
        """The backend's clock (sim time, or monotonic wall time)."""

    @abc.abstractmethod
    def advance(self, period_s: float) -> None:
        """End the tick: step the simulation, or sleep until the next tick deadline."""

    def arm_target(self, name: str, lift_mm: float) -> Pose | None:
        """The pose for "grasp", "lift" or "place"; None when agpt does not move the arm."""
        return None

    def on_hold(self) -> None:  # noqa: B027 (optional hook, a no-op by default)
        """Called once when the grasp first reaches HOLD (the sim starts its disturbances)."""

    def truth(self) -> dict[str, float] | None:
        """Simulator truth as ``sim.`` columns, None on hardware."""
        return None

    def connect(self) -> None:
        self.gripper.connect()
        self.tactile.connect()

    def close(self) -> None:
        for dev in (self.tactile, self.gripper):
            # Closing must not hide the error that got us here.
            with contextlib.suppress(Exception):
                dev.disconnect()
