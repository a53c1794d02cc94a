"""The simulated devices as the emulators see them from their own threads.

MuJoCo's model and data are not thread-safe: every call from an emulator thread brings the physics
up to the present (``catch_up``) and, for the gripper, holds the rig's lock and is logged.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from agpt.hardware.base import ArmPose, Gripper, GripperCommand, GripperState, Pose
from agpt.hardware.errors import HardwareError

#: Called for every motion, stop and clear that reached the gripper: (kind, command, accepted).
CallLog = Callable[[str, GripperCommand | None, bool], None]


class LockedGripper(Gripper):
    """The simulated gripper as the Modbus slave sees it: every call under the rig's lock,
    every motion/stop/clear logged."""

    def __init__(
        self,
        inner: Gripper,
        lock: threading.RLock,
        catch_up: Callable[[], None],
        log: CallLog,
    ) -> None:
        self._inner = inner
        self._lock = lock
        self._catch_up = catch_up
        self._log = log
        self.max_force_n = inner.max_force_n
        self.stroke_mm = inner.stroke_mm

    def connect(self) -> None:
        pass  # the rig owns the simulated devices' lifecycle

    def disconnect(self) -> None:
        pass

    def read_state(self) -> GripperState:
        with self._lock:
            self._catch_up()
            return self._inner.read_state()

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        with self._lock:
            self._catch_up()
            try:
                cmd = self._inner.command(opening, speed, force)
            except HardwareError:
                self._log("command", GripperCommand(opening, speed, force), False)
                raise
            self._log("command", cmd, True)
            return cmd

    def stop(self) -> None:
        with self._lock:
            self._catch_up()
            self._inner.stop()
            self._log("stop", None, True)

    def clear_error(self) -> None:
        with self._lock:
            self._catch_up()
            self._inner.clear_error()
            self._log("clear_error", None, True)


class CatchUpArm(ArmPose):
    """The simulated arm as the arm link's server sees it (the server holds the rig's lock):
    the physics is brought up to the present before every call, so a target starts, and a pose
    is read, at the instant the line arrives."""

    def __init__(self, inner: ArmPose, catch_up: Callable[[], None]) -> None:
        self._inner = inner
        self._catch_up = catch_up

    def read_pose(self) -> Pose:
        self._catch_up()
        return self._inner.read_pose()

    def is_moving(self) -> bool:
        self._catch_up()
        return self._inner.is_moving()

    def move_to(self, target: Pose, speed_m_s: float) -> None:
        self._catch_up()
        self._inner.move_to(target, speed_m_s)
