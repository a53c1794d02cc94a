"""Simulated EG2-class gripper: the device behind :class:`agpt.hardware.base.Gripper`.

Semantics follow the real device (its register profile: agpt.hardware.profiles, docs/hardware.md):

* ``command(opening, speed, force)`` -- one 3-register write. Values are clamped to 0..1000 and
  the clamped command is returned (LeRobot's "return what was actually sent"). The motion starts
  ``command_latency_s`` later (a Modbus RTU write at 115200 baud plus the device's reaction).
* opening 0..1000 = finger gap 0..``stroke_mm`` (motor side, i.e. carriage position: squeezing a
  soft object reads a smaller opening than the object's width, as on the real device).
* speed 0..1000 = 0..``max_speed_mm_s`` of gap change (0 is treated as 1, the device minimum).
* force 0..1000 = force limit 0..``max_force_n``: the fingers stop on an object when the motor
  force reaches the limit and keep squeezing with that force.
* status (:class:`GripperStatus`): CLOSING/OPENING while moving, OPEN/CLOSED/STOPPED when the
  target is reached (fully open, fully closed, in between), STOPPED_ON_OBJECT when the force
  limit stalled the fingers short of the target, STOPPED after ``stop()``.
* faults: :class:`GripperFault` bits in ``error_code``. Over-temperature comes from a thermal
  model of the motor; any code can be injected (:meth:`SimGripper.inject_fault`). While a fault is
  latched, motion commands raise :class:`DeviceFault` and the fingers hold where they are;
  ``clear_error()`` clears it.

Stroke, maximum grip force and speed are the profile's (:data:`agpt.profiles.EG2_SIM`: 70 mm,
20 N at force = 1000, EG2-4B class: 10-30 N peak). See docs/simulator.md.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from agpt.hardware.base import (
    UNITS_MAX,
    Gripper,
    GripperCommand,
    GripperState,
    GripperStatus,
)
from agpt.hardware.errors import DeviceFault, HardwareError
from agpt.profiles import EG2_SIM, GripperProfile
from agpt.sim.host import SimHost


class GripperFault(enum.IntFlag):
    """Error register bits of the simulated device (layout after the EG2-4C2 manual; verify)."""

    LOCKED_ROTOR = 0x01
    OVER_TEMPERATURE = 0x02
    OVER_CURRENT = 0x04
    DRIVER = 0x08


@dataclass(frozen=True, slots=True)
class GripperConfig:
    """The simulated device: its mechanics (``profile``: stroke, force and speed at 1000 units)
    and the dynamics around them."""

    profile: GripperProfile = EG2_SIM
    command_latency_s: float = 0.004  # 3-register Modbus write (~1.9 ms on the wire) + reaction
    position_tolerance_mm: float = 0.3  # "target reached"
    stall_fraction: float = 0.8  # force >= this x limit and not moving = stopped on object
    ambient_c: float = 30.0
    thermal_tau_s: float = 120.0
    heat_c_per_n: float = 2.25  # steady temperature rise per newton held (45 C at 20 N)
    over_temperature_c: float = 70.0
    idle_current_ma: float = 120.0
    current_ma_per_n: float = 60.0

    @property
    def max_force_n(self) -> float:
        """Grip force at force = 1000."""
        return self.profile.max_force_n

    @property
    def stroke_mm(self) -> float:
        """Gap at opening = 1000."""
        return self.profile.stroke_mm

    @property
    def max_speed_mm_s(self) -> float:
        """Gap closing rate at speed = 1000."""
        return self.profile.max_speed_mm_s


class SimGripper(Gripper):
    """Two position-servoed fingers with speed and force limits, lock-stepped with the world."""

    def __init__(self, world: SimHost, config: GripperConfig) -> None:
        self.config = config
        self.max_force_n = config.max_force_n
        self.stroke_mm = config.stroke_mm
        self._w = world
        m = world.model
        self._act = [m.actuator(f"motor{i}").id for i in range(2)]
        self._qadr = [int(m.jnt_qposadr[m.joint(f"finger{i}").id]) for i in range(2)]
        self._vadr = [int(m.jnt_dofadr[m.joint(f"finger{i}").id]) for i in range(2)]
        self._half_stroke_m = config.stroke_mm / 2000.0
        d = world.data
        # Views into mjData (its buffers never move), read every frame.
        self._qpos, self._ctrl, self._actv, self._actuator_force = (
            d.qpos,
            d.ctrl,
            d.act,
            d.actuator_force,
        )
        self._connected = False
        self._pending: list[tuple[float, GripperCommand | None]] = []  # None = stop
        self._target_q = 0.0
        self._target_opening = UNITS_MAX
        self._force_limit_n = 0.0
        self._stopped = False
        self._error = 0
        self._temperature_c = config.ambient_c
        self.last_command: GripperCommand | None = None
        self._set_force_limit(0.0)

    # -- Gripper interface ------------------------------------------------------------------
    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        if self._connected:
            self._queue(None)
        self._connected = False

    def read_state(self) -> GripperState:
        self._require_connected()
        d = self._w.data
        q = float(d.qpos[self._qadr[0]] + d.qpos[self._qadr[1]])
        gap_mm = self.config.stroke_mm - q * 1000.0
        opening = int(np.clip(round(gap_mm / self.config.stroke_mm * UNITS_MAX), 0, UNITS_MAX))
        force_n = self.measured_force_n()
        force = int(np.clip(round(force_n / self.config.max_force_n * UNITS_MAX), 0, UNITS_MAX))
        current = self.config.idle_current_ma + self.config.current_ma_per_n * force_n
        return GripperState(
            t_s=self._w.t_s,
            opening=opening,
            force=force,
            force_n=force * self.config.max_force_n / UNITS_MAX,
            current_ma=round(current),
            temperature_c=round(self._temperature_c),
            status=self.status(),
            error_code=self._error,
        )

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        self._require_connected()
        if self._error:
            raise DeviceFault(
                f"gripper fault 0x{self._error:02x} latched: call clear_error()", self._error
            )
        cmd = GripperCommand(
            opening=int(np.clip(opening, 0, UNITS_MAX)),
            speed=int(np.clip(speed, 0, UNITS_MAX)),
            force=int(np.clip(force, 0, UNITS_MAX)),
        )
        self._queue(cmd)
        self.last_command = cmd
        return cmd

    def stop(self) -> None:
        self._require_connected()
        self._queue(None)

    def clear_error(self) -> None:
        self._require_connected()
        self._error = 0

    # -- simulator side ---------------------------------------------------------------------
    def inject_fault(self, code: int) -> None:
        """Latch a device fault (tests, fault-handling scenarios): motion stops."""
        self._error |= int(code)
        self._hold_here()

    @property
    def target_gap_mm(self) -> float:
        """The gap the last applied command asked for (mm)."""
        return self._target_opening / UNITS_MAX * self.config.stroke_mm

    @property
    def force_limit_n(self) -> float:
        return self._force_limit_n

    def measured_force_n(self) -> float:
        """Motor force (mean of both fingers), what the device's force register reports."""
        f = self._actuator_force
        return max(0.0, float(f[self._act[0]] + f[self._act[1]]) / 2.0)

    def next_event_t_s(self) -> float:
        return self._pending[0][0] if self._pending else math.inf

    def service(self, t_s: float) -> None:
        """Apply every queued command whose latency has elapsed (called by the world)."""
        while self._pending and self._pending[0][0] <= t_s + 1e-12:
            _, cmd = self._pending.pop(0)
            if cmd is None:
                self._hold_here()
                self._stopped = True
            elif not self._error:
                self._apply(cmd)

    def on_tick(self, dt_s: float) -> None:
        """Anti-windup, thermal model and automatic faults, once per frame."""
        c = self.config
        # A stalled motor stays where the fingers are (it does not run a virtual set-point on
        # to the target): keep the set-point just far enough ahead to press with the force
        # limit, so that a new command moves the fingers at once, as on the real device.
        lead = 1.5 * self._force_limit_n / self._w.physics.servo_kp_n_per_m + 1e-4
        qpos, ctrl, act = self._qpos, self._ctrl, self._actv
        for a, qa in zip(self._act, self._qadr, strict=True):
            q = float(qpos[qa])
            if ctrl[a] > 0.0 and act[a] > q + lead:
                act[a] = q + lead
            elif ctrl[a] < 0.0 and act[a] < q - lead:
                act[a] = q - lead
        target = c.ambient_c + c.heat_c_per_n * self.measured_force_n()
        self._temperature_c += (target - self._temperature_c) * min(1.0, dt_s / c.thermal_tau_s)
        if self._temperature_c >= c.over_temperature_c and not (
            self._error & GripperFault.OVER_TEMPERATURE
        ):
            self.inject_fault(GripperFault.OVER_TEMPERATURE)

    def status(self) -> GripperStatus:
        d = self._w.data
        c = self.config
        q = float(d.qpos[self._qadr[0]] + d.qpos[self._qadr[1]]) / 2.0
        qdot = float(d.qvel[self._vadr[0]] + d.qvel[self._vadr[1]]) / 2.0
        act = float(d.act[self._act[0]] + d.act[self._act[1]]) / 2.0
        if self._stopped:
            return GripperStatus.STOPPED
        closing = self._target_q > q
        if abs(q - self._target_q) * 2000.0 <= c.position_tolerance_mm:
            if self._target_opening >= UNITS_MAX - 5:
                return GripperStatus.OPEN
            if self._target_opening <= 5:
                return GripperStatus.CLOSED
            return GripperStatus.STOPPED
        stalled = self.measured_force_n() >= c.stall_fraction * self._force_limit_n > 0.0
        if stalled and abs(qdot) <= 0.002:
            return GripperStatus.STOPPED_ON_OBJECT
        setpoint_moving = abs(act - self._target_q) > 1e-6
        if setpoint_moving or abs(qdot) > 0.002:
            return GripperStatus.CLOSING if closing else GripperStatus.OPENING
        return GripperStatus.STOPPED

    # -- internals --------------------------------------------------------------------------
    def _require_connected(self) -> None:
        if not self._connected:
            raise HardwareError("SimGripper is not connected: call connect() first")

    def _queue(self, cmd: GripperCommand | None) -> None:
        self._pending.append((self._w.t_s + self.config.command_latency_s, cmd))

    def _set_force_limit(self, force_n: float) -> None:
        self._force_limit_n = force_n
        for a in self._act:
            self._w.model.actuator_forcerange[a] = (-force_n, force_n)

    def _apply(self, cmd: GripperCommand) -> None:
        c = self.config
        m, d = self._w.model, self._w.data
        gap_m = cmd.opening / UNITS_MAX * c.stroke_mm / 1000.0
        target_q = (c.stroke_mm / 1000.0 - gap_m) / 2.0
        speed_m_s = c.max_speed_mm_s / 2000.0 * max(cmd.speed, 1) / UNITS_MAX  # per finger
        self._set_force_limit(c.max_force_n * cmd.force / UNITS_MAX)
        self._target_q = target_q
        self._target_opening = cmd.opening
        self._stopped = False
        for a in self._act:
            # The set-point ramps at the commanded speed and stops at the target because
            # actrange clamps it there (no per-step Python needed).
            if target_q >= d.act[a]:
                m.actuator_actrange[a] = (0.0, target_q)
                d.ctrl[a] = speed_m_s
            else:
                m.actuator_actrange[a] = (target_q, self._half_stroke_m)
                d.ctrl[a] = -speed_m_s

    def _hold_here(self) -> None:
        m, d = self._w.model, self._w.data
        for a in self._act:
            d.ctrl[a] = 0.0
            m.actuator_actrange[a] = (0.0, self._half_stroke_m)
        self._target_q = float(d.act[self._act[0]] + d.act[self._act[1]]) / 2.0
