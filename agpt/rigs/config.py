"""What the simulator rig simulates and reports: its configuration, its log entries, its status.

Kept apart from :mod:`agpt.rigs.sim_rig` so that a host (a test, a command line) can build a
:class:`RigConfig` and read :class:`RigStatus` without the simulator loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from agpt.hardware.base import GripperCommand
from agpt.hardware.profiles import EG2_4C2, DeviceProfile

#: The arm program's phases, in order.
PHASES = ("grasp", "lifting", "lifted")


@dataclass(frozen=True, slots=True)
class RigConfig:
    """What the rig simulates and how it plays the lab's arm program."""

    object_name: str = "wine_bottle"
    objects: str = "test"  # "test", "train" or a catalog TOML file
    seed: int = 0
    rate_hz: float = 160.0  # sim frames per wall second (= the tactile board's frame rate)
    #: Who moves the arm: "program" (the rig plays the lab's arm program: lift once the squeeze
    #: is steady) or "link" (the host moves it over the arm link, agpt.hardware.arm_link, as the
    #: controller does on the simulator; the world starts approach_mm above the grasp pose).
    arm: str = "program"
    approach_mm: float = 30.0  # start this far above the grasp pose (arm = "link" only)
    # Arm program: lift once the grip has held a steady squeeze.
    lift_mm: float = 50.0
    lift_speed_mm_s: float = 100.0
    steady_s: float = 0.5  # squeeze held this long before the lift
    steady_force_n: float = 1.0  # per pad (simulator truth): the object is squeezed, not touched
    steady_opening_tol: int = 15  # opening range (device units) that still counts as steady
    # Disturbances, timed from the moment the lift has arrived (0: off).
    pour_g_s: float = 0.0
    pour_delay_s: float = 1.0
    pour_duration_s: float = 60.0
    pour_jitter: float = 0.1
    pull_n: float = 0.0
    pull_delay_s: float = 1.0
    pull_duration_s: float = 3.0
    pull_rise_s: float = 1.0
    # The device as the host sees it (what agpt-controller's _run_hw expects): an EG2 Modbus RTU
    # slave, or the EG2-4B1's framed protocol for a FramedGripperProfile (``eg2-4b1``).
    profile: DeviceProfile = EG2_4C2
    slave_id: int = 1
    turnaround_s: float = 0.001  # reply turnaround of the emulated slave (plus wire time)
    #: Behind real time by more than this (host stalled): skip ahead, counted in frames_skipped,
    #: instead of running a burst of frames.
    max_lag_s: float = 0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and (not math.isfinite(value) or value < 0.0):
                raise ValueError(f"RigConfig.{f.name}={value} must be finite and >= 0")
        if self.rate_hz <= 0 or self.lift_speed_mm_s <= 0:
            raise ValueError("RigConfig.rate_hz and lift_speed_mm_s must be > 0")
        if not 1 <= self.slave_id <= 247:
            raise ValueError(f"RigConfig.slave_id={self.slave_id} outside 1..247")
        if self.arm not in ("program", "link"):
            raise ValueError(f"RigConfig.arm={self.arm!r}: 'program' or 'link'")


@dataclass(frozen=True, slots=True)
class DeviceCall:
    """One call that reached the simulated gripper through the Modbus slave."""

    t_s: float  # time.monotonic()
    sim_t_s: float
    kind: str  # "command" | "stop" | "clear_error"
    command: GripperCommand | None = None
    accepted: bool = True  # False: the device refused it (a latched fault of its own)


@dataclass(frozen=True, slots=True)
class RigEvent:
    """Something the rig did or saw: the arm program's steps, injected faults, errors."""

    t_s: float  # time.monotonic()
    sim_t_s: float
    name: str  # "start", "lift", "lifted", "pour", "pull", "fault", "error", ...
    detail: str = ""


@dataclass(frozen=True, slots=True)
class RigStatus:
    """A consistent snapshot for a status line."""

    sim_t_s: float
    phase: str
    opening: int
    force_n: float
    pad_force_n: tuple[float, float]
    water_g: float
    held: bool  # simulator truth: grasped, both pads in contact
    dropped: bool  # simulator truth, latched: the object slid out or fell after a lift
    on_table: bool
    lift_mm: float
    frames_skipped: int
    protocol: str  # what the gripper port speaks: "modbus" or "framed"
    gripper_requests: int  # requests the emulated gripper answered (either protocol)
    setpoint_writes: int
    tactile_frames: int

    @property
    def object_state(self) -> str:
        """One word for the object: ``free`` (not grasped), ``gripped`` (grasped, on the
        table), ``carried`` (grasped, off the table) or ``DROPPED`` (latched)."""
        if self.dropped:
            return "DROPPED"
        if not self.held:
            return "free"
        return "gripped" if self.on_table else "carried"
