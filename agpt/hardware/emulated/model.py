"""The emulators' stand-alone device model -- NOT the simulator.

The emulated devices are driven by any object implementing :class:`~agpt.hardware.base.Gripper`
and :class:`~agpt.hardware.base.TactileSensor`; the MuJoCo simulator (``agpt.sim``) is the real
physics. These two small classes exist so that the drivers can be tested here without it. They are
honest about what they are:

* :class:`KinematicGripper`: the fingers move toward the opening set-point with a first-order
  response (time constant ``tau_s``) capped at a speed proportional to the speed set-point. An
  optional object of width ``object_opening`` (device units) stops them: past the contact width a
  linear spring gives ``force = stiffness * (contact - opening)``, and the fingers squeeze only
  until that force reaches the force set-point (the motor's force limit). No dynamics, no slip,
  no mass.
* :class:`SyntheticTactile`: per-taxel baseline counts plus Gaussian noise, plus a pressure blob
  proportional to the gripper model's force on the four central taxels of each pad.

Both integrate lazily on the wall clock (``time.monotonic``) each time they are asked, and are
safe to call from the emulator threads and the test thread at once.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from agpt.hardware.base import (
    ADC_MAX_COUNTS,
    N_TAXELS,
    TAXEL_COLS,
    TAXEL_ROWS,
    UNITS_MAX,
    Gripper,
    GripperCommand,
    GripperState,
    GripperStatus,
    TactileFrame,
    TactileSensor,
)
from agpt.profiles import EG2_SIM


@dataclass(frozen=True, slots=True)
class KinematicGripperParams:
    """Parameters of the stand-alone finger model (device units unless the name says otherwise)."""

    max_speed_units_per_s: float = 1250.0  # full stroke in 0.8 s at speed 1000
    tau_s: float = 0.02  # first-order time constant of the position response
    object_opening: float | None = None  # contact width of the object in the fingers; None: none
    stiffness: float = 20.0  # force units per opening unit of squeeze past the contact width
    max_force_n: float = 40.0
    stroke_mm: float = EG2_SIM.stroke_mm
    initial_opening: float = 1000.0
    settle_units: float = 1.0  # |error| below which the fingers count as arrived
    idle_current_ma: int = 60
    current_ma_per_force: float = 1.2
    temperature_c: int = 32


class KinematicGripper(Gripper):
    """First-order, speed-limited finger model with a spring contact (see the module doc)."""

    def __init__(
        self,
        params: KinematicGripperParams | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.params = params or KinematicGripperParams()
        self.max_force_n = self.params.max_force_n
        self.stroke_mm = self.params.stroke_mm
        self._clock = clock
        self._lock = threading.Lock()
        self._t = clock()
        self._opening = float(self.params.initial_opening)
        self._target = self._opening
        self._speed = 500
        self._force_limit = 500
        self._moving = False
        self._error_code = 0
        self.commands: list[GripperCommand] = []  # every accepted command, for tests
        self.stops = 0
        self.clears = 0

    # -- model --

    def set_object(self, object_opening: float | None) -> None:
        """Put an object of this contact width (device units) between the fingers, or remove it."""
        with self._lock:
            self._advance()
            self.params = replace(self.params, object_opening=object_opening)

    def set_error(self, code: int) -> None:
        """Latch a device fault (the fingers stop, commands are ignored until clear_error)."""
        with self._lock:
            self._advance()
            self._error_code = code
            self._target = self._opening
            self._moving = False

    def _floor(self) -> float:
        """Lowest opening the fingers can reach: the squeeze at which force = force limit."""
        contact = self.params.object_opening
        if contact is None:
            return 0.0
        return max(0.0, contact - self._force_limit / self.params.stiffness)

    def _advance(self) -> None:
        now = self._clock()
        dt = now - self._t
        self._t = now
        if dt <= 0 or not self._moving:
            return
        goal = max(self._target, self._floor())
        vmax = self.params.max_speed_units_per_s * self._speed / UNITS_MAX
        # Integrate in sub-steps much shorter than tau so the first-order response is exact enough
        # whatever the polling rate.
        remaining = dt
        step = self.params.tau_s / 5
        while remaining > 0 and self._moving:
            h = min(step, remaining)
            remaining -= h
            velocity = (goal - self._opening) / self.params.tau_s
            velocity = max(-vmax, min(vmax, velocity))
            self._opening += velocity * h
            if abs(goal - self._opening) < self.params.settle_units:
                self._opening = goal
                self._moving = False

    def _force(self) -> float:
        contact = self.params.object_opening
        if contact is None or self._opening >= contact:
            return 0.0
        return min(float(self._force_limit), self.params.stiffness * (contact - self._opening))

    def _status(self, force: float) -> GripperStatus:
        if self._moving:
            return GripperStatus.CLOSING if self._target < self._opening else GripperStatus.OPENING
        if force > 0:
            return GripperStatus.STOPPED_ON_OBJECT
        if self._opening >= UNITS_MAX - self.params.settle_units:
            return GripperStatus.OPEN
        if self._opening <= self.params.settle_units:
            return GripperStatus.CLOSED
        return GripperStatus.STOPPED

    # -- Gripper --

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        self.stop()

    def read_state(self) -> GripperState:
        with self._lock:
            self._advance()
            force = self._force()
            p = self.params
            return GripperState(
                t_s=self._t,
                opening=round(self._opening),
                force=round(force),
                force_n=force * p.max_force_n / UNITS_MAX,
                current_ma=round(p.idle_current_ma + p.current_ma_per_force * force),
                temperature_c=p.temperature_c,
                status=self._status(force),
                error_code=self._error_code,
            )

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        cmd = GripperCommand(opening, speed, force)
        with self._lock:
            self._advance()
            if self._error_code:
                return cmd  # a faulted device ignores motion commands
            self._target, self._speed, self._force_limit = float(opening), speed, force
            self._moving = True
            self.commands.append(cmd)
        return cmd

    def stop(self) -> None:
        with self._lock:
            self._advance()
            self._target = self._opening
            self._moving = False
            self.stops += 1

    def clear_error(self) -> None:
        with self._lock:
            self._error_code = 0
            self.clears += 1


class SyntheticTactile(TactileSensor):
    """Baseline + noise + a force-proportional blob on each pad (see the module doc)."""

    def __init__(
        self,
        gripper: Gripper | None = None,
        *,
        seed: int = 0,
        baseline_counts: tuple[int, int] = (250, 450),
        noise_counts: float = 3.0,
        counts_per_n: float = 60.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._gripper = gripper
        self._rng = np.random.default_rng(seed)
        self.baseline = self._rng.uniform(*baseline_counts, size=N_TAXELS)
        self.noise_counts = noise_counts
        self.counts_per_n = counts_per_n
        self._clock = clock
        self._t0 = clock()
        self._seq = 0
        self._lock = threading.Lock()
        pad = np.zeros((TAXEL_ROWS, TAXEL_COLS))
        pad[1:3, 1:3] = 1.0  # the four central taxels carry the contact
        self._blob = np.concatenate([pad.ravel(), pad.ravel()]) / 4.0
        self._pending: list[TactileFrame] = []

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def sample_counts(self) -> np.ndarray:
        """One new set of counts (uint16) from the current gripper force."""
        force_n = self._gripper.read_state().force_n if self._gripper is not None else 0.0
        values = (
            self.baseline
            + self._rng.normal(0.0, self.noise_counts, N_TAXELS)
            + self._blob * force_n * self.counts_per_n
        )
        return np.clip(np.rint(values), 0, ADC_MAX_COUNTS).astype(np.uint16)

    def latest(self) -> TactileFrame:
        counts = self.sample_counts()
        with self._lock:
            now = self._clock()
            frame = TactileFrame(
                seq=self._seq, t_us=int((now - self._t0) * 1e6) & 0xFFFFFFFF, counts=counts, t_s=now
            )
            self._seq = (self._seq + 1) & 0xFFFF
            self._pending.append(frame)
            del self._pending[:-4096]
        return frame

    def drain(self) -> list[TactileFrame]:
        with self._lock:
            frames, self._pending = self._pending, []
        return frames
