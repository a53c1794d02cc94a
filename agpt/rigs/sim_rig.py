"""The simulator behind the emulated devices: a SimWorld in real time on two pseudo-terminals.

:class:`SimRig` is the lab bench without the hardware. A :class:`~agpt.sim.world.SimWorld` is
advanced at 160 frames per wall-clock second in a thread of its own, and the two emulators put its
devices on pty pairs:

* :class:`~agpt.hardware.emulated.modbus_slave.EG2ModbusSlave` serves the simulated gripper as an
  EG2 Modbus RTU slave (profile ``eg2-4c2``, slave id 1, reply timing of 115200 baud), and
* :class:`~agpt.hardware.emulated.tactile_board.TactileBoardEmulator` streams the simulated pads as
  76-byte frames at 160 Hz,

each through its own :class:`~agpt.hardware.emulated.faults.FaultInjector`
(``rig.gripper_faults``, ``rig.tactile_faults``), so the unmodified drivers (``EG2Gripper``,
``SerialTactileSensor``) and ``agpt-controller --backend hw`` run against the physics.

MuJoCo's model and data are not thread-safe: the stepping thread and the emulator threads
touch the world only while holding ``rig.lock`` (the emulators see the sim devices through small
locking wrappers). One frame of physics takes well under a millisecond here, so the emulators
never wait long.

**Timing, as on the simulator path.** The physics is computed up to the present moment whenever a
device is touched (a Modbus request reads the state and executes a command at the instant it
arrives, not at the last frame boundary) and at least at every frame boundary (the stepping
thread). Each tactile frame is handed to the board as the physics samples it and sent once,
at once (no second clock resampling it). The world's own models of the wires are off where the
rig has a real one: the tactile transport latency is the pty and the reader thread; a command
still takes the simulated gripper's ``command_latency_s`` from its arrival on the pty (the pty
has no wire time; that figure is the write's wire time plus the device's reaction).

**The arm program.** On hardware agpt does not move the arm (``FixedArm``): the lab's arm program
does. The rig plays it: the gripper starts at the grasp pose (no approach move) with the fingers
open around the object; once both pads have squeezed the object (``steady_force_n`` per pad) with
the opening steady (within ``steady_opening_tol``) for ``steady_s``, the rig lifts the arm by
``lift_mm``; once the lift has arrived it starts the configured disturbances (pour, pull), timed
from that moment. ``rig.phase`` is ``"grasp"``, then ``"lifting"``, then ``"lifted"``; every step
is time-stamped in ``rig.events``.

Command line (runs until Ctrl-C; prints the two pty paths and the controller command to run in
another terminal)::

    agpt-emulate --object wine_bottle --pour 25
    python -m agpt.rigs.sim_rig --object milk_bottle --pull 3 --links /tmp/agpt
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agpt.hardware.base import ArmPose, Gripper, GripperCommand, GripperState, Pose
from agpt.hardware.emulated.arm_server import ArmLinkServer
from agpt.hardware.emulated.eg2_4b_slave import EG2FrameSlave
from agpt.hardware.emulated.faults import FaultConfig, FaultInjector
from agpt.hardware.emulated.modbus_slave import EG2ModbusSlave
from agpt.hardware.emulated.tactile_board import TactileBoardEmulator
from agpt.hardware.errors import HardwareError
from agpt.hardware.profiles import (
    EG2_4C2,
    FramedGripperProfile,
    GripperProfile,
    ModbusGripperProfile,
    get_profile,
)

if TYPE_CHECKING:
    from agpt.sim.world import SimArm, SimTruth, SimWorld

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
    profile: GripperProfile = EG2_4C2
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
    held: bool
    dropped: bool
    lift_mm: float
    frames_skipped: int
    modbus_requests: int
    setpoint_writes: int
    tactile_frames: int


class _LockedGripper(Gripper):
    """The simulated gripper as the Modbus slave sees it: every call under the rig's lock,
    every motion/stop/clear logged."""

    def __init__(self, rig: SimRig, inner: Gripper) -> None:
        self._rig = rig
        self._inner = inner
        self.max_force_n = inner.max_force_n
        self.stroke_mm = inner.stroke_mm

    def connect(self) -> None:
        pass  # the rig owns the simulated devices' lifecycle

    def disconnect(self) -> None:
        pass

    def read_state(self) -> GripperState:
        with self._rig.lock:
            self._rig.catch_up()
            return self._inner.read_state()

    def _log(self, kind: str, cmd: GripperCommand | None, accepted: bool) -> None:
        rig = self._rig
        rig.device_calls.append(DeviceCall(time.monotonic(), rig.world.t_s, kind, cmd, accepted))

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        with self._rig.lock:
            self._rig.catch_up()
            try:
                cmd = self._inner.command(opening, speed, force)
            except HardwareError:
                self._log("command", GripperCommand(opening, speed, force), False)
                raise
            self._log("command", cmd, True)
            return cmd

    def stop(self) -> None:
        with self._rig.lock:
            self._rig.catch_up()
            self._inner.stop()
            self._log("stop", None, True)

    def clear_error(self) -> None:
        with self._rig.lock:
            self._rig.catch_up()
            self._inner.clear_error()
            self._log("clear_error", None, True)


class _CatchUpArm(ArmPose):
    """The simulated arm as the arm link's server sees it (the server holds the rig's lock):
    the physics is brought up to the present before every call, so a target starts, and a pose
    is read, at the instant the line arrives."""

    def __init__(self, rig: SimRig, inner: SimArm) -> None:
        self._rig = rig
        self._inner = inner

    def read_pose(self) -> Pose:
        self._rig.catch_up()
        return self._inner.read_pose()

    def is_moving(self) -> bool:
        self._rig.catch_up()
        return self._inner.is_moving()

    def move_to(self, target: Pose, speed_m_s: float) -> None:
        self._rig.catch_up()
        self._inner.move_to(target, speed_m_s)


def make_world(config: RigConfig) -> SimWorld:
    """The rig's world: the object on the table, the gripper open at the grasp pose."""
    from agpt.sim.catalog import find_object
    from agpt.sim.world import SimWorld, TactileConfig

    obj = find_object(config.objects, config.object_name)
    approach_mm = config.approach_mm if config.arm == "link" else 0.0
    # The pty and the host's reader thread are the tactile link: no modelled wire on top.
    tactile = TactileConfig(rate_hz=config.rate_hz, transport_latency_s=0.0)
    return SimWorld(obj, seed=config.seed, approach_mm=approach_mm, tactile=tactile)


class SimRig:
    """A real-time SimWorld behind an emulated EG2 slave and an emulated tactile board.

    ``gripper_port`` / ``tactile_port`` are what the drivers open. Use as a context manager, or
    ``start()`` / ``close()`` (idempotent; joins every thread and closes both ptys).
    """

    def __init__(
        self,
        config: RigConfig | None = None,
        *,
        world: SimWorld | None = None,
        gripper_faults: FaultConfig | None = None,
        tactile_faults: FaultConfig | None = None,
        fault_seed: int = 0,
    ) -> None:
        self.config = cfg = config or RigConfig()
        self.world = world if world is not None else make_world(cfg)
        #: Guards every access to the world (MuJoCo data is not thread-safe).
        self.lock = threading.RLock()
        #: Faults on the gripper's replies and on the tactile frames (clean until configured).
        self.gripper_faults = FaultInjector(gripper_faults, seed=fault_seed)
        self.tactile_faults = FaultInjector(tactile_faults, seed=fault_seed + 1)
        self.device_calls: deque[DeviceCall] = deque(maxlen=100_000)
        self.events: list[RigEvent] = []
        self.phase = PHASES[0]
        self.error: BaseException | None = None
        self.frames = 0  # frames stepped by the rig
        self.frames_skipped = 0  # frames not simulated because the host stalled
        self.max_lag_s = 0.0  # worst lateness of a frame behind its wall-clock time
        self.lifted_at_s: float | None = None  # time.monotonic() when the lift arrived
        #: Simulator truth: the heaviest mass carried intact since the lift (as the controller's
        #: summary counts it on the simulator path).
        self.max_mass_held_g: float | None = None
        self._steady_since: float | None = None
        self._steady_lo = 0
        self._steady_hi = 0
        self._z0 = float(self.world.arm.read_pose().position_m[2])
        self.world.connect()
        self.gripper = _LockedGripper(self, self.world.gripper)
        #: The physics' clock: sim time = time.monotonic() - _t0 - _skipped_s (from start()).
        self._t0: float | None = None
        self._skipped_s = 0.0
        self._skips: list[tuple[float, float]] = []  # (time.monotonic(), _skipped_s from then)
        self.world.on_frame.append(self._on_world_frame)
        self.slave: EG2ModbusSlave | EG2FrameSlave
        if isinstance(cfg.profile, FramedGripperProfile):
            self.slave = EG2FrameSlave(
                self.gripper,
                cfg.profile,
                cfg.slave_id,
                injector=self.gripper_faults,
                turnaround_s=cfg.turnaround_s,
            )
        elif isinstance(cfg.profile, ModbusGripperProfile):
            self.slave = EG2ModbusSlave(
                self.gripper,
                cfg.profile,
                cfg.slave_id,
                injector=self.gripper_faults,
                turnaround_s=cfg.turnaround_s,
            )
        else:
            raise ValueError(f"no emulated device for profile {cfg.profile.name!r}")
        try:
            # Clocked by the physics: every frame the simulator samples is sent once, at once.
            self.board = TactileBoardEmulator(
                None, rate_hz=cfg.rate_hz, injector=self.tactile_faults
            )
        except BaseException:
            self.slave.close()
            raise
        self.arm_server: ArmLinkServer | None = None
        if cfg.arm == "link":
            self.arm_server = ArmLinkServer(
                _CatchUpArm(self, self.world.arm),
                self.world.grasp_pose,
                lock=self.lock,
                rate_hz=cfg.rate_hz,
                on_target=self._on_arm_target,
            )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False

    # -- what the host opens ------------------------------------------------------------------

    @property
    def gripper_port(self) -> str:
        return self.slave.path

    @property
    def tactile_port(self) -> str:
        return self.board.path

    @property
    def arm_port(self) -> str | None:
        """The arm link's pty (arm = "link"), None when the rig plays the arm program."""
        return None if self.arm_server is None else self.arm_server.path

    @property
    def object_width_mm(self) -> float:
        return float(self.world.object.width_mm)

    @property
    def host_profile(self) -> GripperProfile:
        """The register profile with the simulated gripper's force scale and stroke: what a host
        must use to read ``force_n`` in true newtons (the sim's force = 1000 is 20 N, the
        shipped ``eg2-4c2`` profile says 40 N; device units on the wire are the same)."""
        g = self.world.gripper
        return replace(self.config.profile, max_force_n=g.max_force_n, stroke_mm=g.stroke_mm)

    # -- lifecycle ----------------------------------------------------------------------------

    def start(self) -> SimRig:
        if self._closed:
            raise RuntimeError("SimRig is closed")
        if self._thread is None:
            self._event("start", f"{self.config.object_name}, {self.object_width_mm:g} mm")
            self._stop.clear()
            with self.lock:
                self._t0 = time.monotonic() - self.world.t_s
            self._thread = threading.Thread(target=self._run, name="sim-rig", daemon=True)
            self._thread.start()
            self.slave.start()
            self.board.start()
            if self.arm_server is not None:
                self.arm_server.start()
        return self

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.board.close()
        self.slave.close()
        if self.arm_server is not None:
            self.arm_server.close()
        with self.lock:
            self.world.disconnect()

    def __enter__(self) -> SimRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- stepping and the arm program -----------------------------------------------------------

    def _event(self, name: str, detail: str = "") -> None:
        self.events.append(RigEvent(time.monotonic(), self.world.t_s, name, detail))

    def _run(self) -> None:
        """Wake at every frame boundary and bring the physics up to the present (the devices'
        own calls do the same whenever they touch the world)."""
        period = self.world.frame_dt_s
        while not self._stop.is_set():
            assert self._t0 is not None
            due = self._t0 + self._skipped_s + (self.world.frame_index + 1) * period
            wait = due - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                return
            self.max_lag_s = max(self.max_lag_s, time.monotonic() - due)
            with self.lock:
                self.catch_up()
            if self.error is not None:
                return

    def sim_time_at(self, t_monotonic: float) -> float:
        """The physics' time at a ``time.monotonic()`` instant (since start(); after a skip
        ahead, instants before it map as if it had not happened)."""
        if self._t0 is None:
            raise RuntimeError("SimRig.sim_time_at() before start()")
        skipped = 0.0
        for t, total in self._skips:
            if t > t_monotonic:
                break
            skipped = total
        return t_monotonic - self._t0 - skipped

    def catch_up(self) -> None:
        """Advance the physics to the present moment (call with ``lock`` held): whole frames
        first (their callbacks run between them: the tactile frame, the arm program), then the
        physics steps of the frame in progress. Behind real time by more than ``max_lag_s``
        (the host stalled): skip ahead, counted in ``frames_skipped``, instead of a burst."""
        if self._t0 is None or self.error is not None or self._stop.is_set():
            return
        w = self.world
        target = time.monotonic() - self._t0 - self._skipped_s
        lag = target - w.t_s
        if lag > self.config.max_lag_s:
            skip = int(lag / w.frame_dt_s)
            self._skipped_s += skip * w.frame_dt_s
            self._skips.append((time.monotonic(), self._skipped_s))
            self.frames_skipped += skip
            target -= skip * w.frame_dt_s
        try:
            while (w.frame_index + 1) * w.frame_dt_s <= target + 1e-9:
                w.tick()
            w.step_until(target)
        except Exception as exc:  # the emulators keep answering; the error is reported
            self.error = exc
            self._event("error", f"{type(exc).__name__}: {exc}")

    def _on_world_frame(self, w: SimWorld) -> None:
        """After every frame of physics (lock held): send the tactile frame, play the arm
        program, keep the held mass."""
        self.frames = w.frame_index
        for f in w.tactile.drain():
            self.board.push(f.counts.copy(), f.t_us)
        self._arm_program()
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

    def _on_arm_target(self, target: Pose, speed_m_s: float) -> None:
        """The host moved the arm (arm link; called with the lock held)."""
        grasp_z = float(self.world.grasp_pose().position_m[2])
        z = float(target.position_m[2])
        self._event("arm", f"target z {1000 * (z - grasp_z):+.1f} mm at {1000 * speed_m_s:g} mm/s")
        if self.phase == "grasp" and z > grasp_z + 0.005:
            self.phase = "lifting"
            self._event("lift", f"the host lifts the arm {1000 * (z - grasp_z):g} mm")

    def _arm_program(self) -> None:
        """Called with the lock held after every frame."""
        cfg = self.config
        w = self.world
        if self.phase == "grasp" and cfg.arm == "program":
            truth = w.truth()
            if min(truth.normal_force_n) < cfg.steady_force_n:
                self._steady_since = None
                return
            opening = w.gripper.read_state().opening
            if self._steady_since is None:
                self._steady_since, self._steady_lo, self._steady_hi = w.t_s, opening, opening
                return
            lo, hi = min(self._steady_lo, opening), max(self._steady_hi, opening)
            if hi - lo > cfg.steady_opening_tol:
                self._steady_since, self._steady_lo, self._steady_hi = w.t_s, opening, opening
                return
            self._steady_lo, self._steady_hi = lo, hi
            if w.t_s - self._steady_since >= cfg.steady_s:
                w.arm.move_to(w.grasp_pose((0.0, 0.0, cfg.lift_mm)), cfg.lift_speed_mm_s / 1000.0)
                self.phase = "lifting"
                self._event(
                    "lift",
                    f"squeeze steady for {cfg.steady_s:g} s at opening {lo}..{hi}: lifting "
                    f"{cfg.lift_mm:g} mm at {cfg.lift_speed_mm_s:g} mm/s",
                )
        elif self.phase == "lifting" and not w.arm.is_moving():
            self.phase = "lifted"
            self.lifted_at_s = time.monotonic()
            self._event("lifted", f"arm {cfg.lift_mm:g} mm up")
            self._start_disturbances()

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

    # -- observing ----------------------------------------------------------------------------

    def truth(self) -> SimTruth:
        with self.lock:
            return self.world.truth()

    def lift_height_mm(self) -> float:
        """How far the arm is above the grasp pose now."""
        with self.lock:
            return (float(self.world.arm.read_pose().position_m[2]) - self._z0) * 1000.0

    def status(self) -> RigStatus:
        with self.lock:
            w = self.world
            truth = w.truth()
            state = w.gripper.read_state()
            z = float(w.arm.read_pose().position_m[2])
        return RigStatus(
            sim_t_s=truth.t_s,
            phase=self.phase,
            opening=state.opening,
            force_n=state.force_n,
            pad_force_n=truth.normal_force_n,
            water_g=truth.water_g,
            held=truth.grasped,
            dropped=truth.dropped,
            lift_mm=(z - self._z0) * 1000.0,
            frames_skipped=self.frames_skipped,
            modbus_requests=self.slave.stats.requests,
            setpoint_writes=len(self.setpoint_writes()),
            tactile_frames=self.board.stats.frames_sent,
        )

    def setpoint_writes(self) -> list[tuple[float, GripperCommand]]:
        """Every set-point block write the slave executed, as (time.monotonic(), command); on
        the framed protocol every accepted motion request, as the command it gave the device."""
        if isinstance(self.slave, EG2FrameSlave):
            return self.slave.motion_commands()
        p = self.config.profile
        assert isinstance(p, ModbusGripperProfile)
        out = []
        for w in list(self.slave.write_log):
            if w.address == p.setpoint_start and len(w.values) == p.setpoint_count:
                sp = dict(zip(p.setpoint_fields, w.values, strict=True))
                out.append((w.t_s, GripperCommand(sp["opening"], sp["speed"], sp["force"])))
        return out

    def wait_for(self, predicate: Callable[[SimRig], bool], timeout_s: float) -> bool:
        """Poll ``predicate(rig)`` every 10 ms; False after ``timeout_s`` or if the rig died."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            if self.error is not None:
                return False
            time.sleep(0.01)
        return bool(predicate(self))

    # -- injecting faults ---------------------------------------------------------------------

    def vanish_port(self, which: str) -> None:
        """The gripper's or the tactile board's port goes away (adapter pulled)."""
        device: Any = self.slave if which == "gripper" else self.board
        device.vanish()
        self._event("fault", f"{which} port vanished")

    def reappear_port(self, which: str) -> str:
        """... and comes back as a new pty (re-point ``--links`` symlinks); its path."""
        device: Any = self.slave if which == "gripper" else self.board
        path = str(device.reappear())
        self._event("fault", f"{which} port back as {path}")
        return path

    def silence_tactile(self, silent: bool = True) -> None:
        """The board stops sending (cable pulled) or resumes."""
        self.tactile_faults.configure(silent=silent)
        self._event("fault", f"tactile silence {'on' if silent else 'off'}")

    def inject_device_fault(self, code: int) -> None:
        """The gripper reports ``code`` in its error register until the host clears it."""
        self.gripper_faults.raise_device_fault(code)
        info = self.config.profile.fault_info(code)
        self._event("fault", f"device fault code {code} ({info.name})")

    def configure_gripper_link(self, **changes: object) -> None:
        """Fault rates on the Modbus replies, e.g. ``crc_corrupt_p=1.0`` (FaultConfig fields)."""
        self.gripper_faults.configure(**changes)
        self._event("fault", "gripper link: " + ", ".join(f"{k}={v}" for k, v in changes.items()))


# ------------------------------------------------------------------------------------------------
# Command line
# ------------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="agpt-emulate",
        description="The MuJoCo simulator in real time behind an emulated EG2 gripper (Modbus RTU) "
        "and an emulated tactile board, on two pseudo-terminals: run agpt-controller --backend hw "
        "against it from another terminal.",
    )
    p.add_argument("--object", default="wine_bottle", help="object name in the catalog")
    p.add_argument("--objects", default="test", help="'test', 'train' or a catalog TOML file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pour", type=float, default=0.0, help="pour rate g/s after the lift (0: off)")
    p.add_argument("--pour-delay", type=float, default=1.0, help="s after the lift (default 1)")
    p.add_argument("--pull", type=float, default=0.0, help="pull down with this force N (0: off)")
    p.add_argument("--pull-delay", type=float, default=1.0, help="s after the lift (default 1)")
    p.add_argument("--lift-mm", type=float, default=50.0, help="arm lift height (default 50)")
    p.add_argument(
        "--steady-s", type=float, default=0.5, help="steady squeeze before the lift (default 0.5)"
    )
    p.add_argument("--profile", default=EG2_4C2.name, help="register profile served")
    p.add_argument("--slave-id", type=int, default=1)
    p.add_argument(
        "--arm",
        choices=("program", "link"),
        default="program",
        help="program: the rig lifts on its own once the squeeze is steady; link: serve the arm "
        "link (a third pty) and let the controller move the arm (agpt-controller --arm-port)",
    )
    f = p.add_argument_group("faults (times in seconds after the lift has arrived)")
    f.add_argument("--crc-p", type=float, default=0.0, help="bad-CRC rate on Modbus replies")
    f.add_argument(
        "--crc-burst",
        metavar="LEN,PERIOD",
        help="LEN bad replies every PERIOD replies (survived by a driver with retries >= LEN)",
    )
    f.add_argument("--silence-after", type=float, help="the tactile board goes silent")
    f.add_argument("--fault-code", type=int, help="device fault code to latch")
    f.add_argument("--fault-after", type=float, default=0.0, help="when to latch --fault-code")
    f.add_argument(
        "--crc-persistent-after", type=float, help="every Modbus reply corrupt from then"
    )
    o = p.add_argument_group("output")
    o.add_argument("--links", type=Path, help="also make DIR/gripper and DIR/tactile symlinks")
    o.add_argument("--status-every", type=float, default=1.0, help="status line period (0: off)")
    o.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C)")
    return p


def _burst(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--crc-burst wants LEN,PERIOD (two integers), got {text!r}") from None
    return a, b


def _make_links(directory: Path, rig: SimRig) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    links = []
    ports = [("gripper", rig.gripper_port), ("tactile", rig.tactile_port)]
    if rig.arm_port is not None:
        ports.append(("arm", rig.arm_port))
    for name, target in ports:
        link = directory / name
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        os.symlink(target, link)
        links.append(link)
    return links


def _format_status(s: RigStatus) -> str:
    return (
        f"t {s.sim_t_s:7.2f} s  {s.phase:<7}  opening {s.opening:4d}  force {s.force_n:5.1f} N  "
        f"pads {s.pad_force_n[0]:4.1f}/{s.pad_force_n[1]:4.1f} N  lift {s.lift_mm:4.1f} mm  "
        f"water {s.water_g:5.1f} g  {'held' if s.held else 'free'}"
        f"{'  DROPPED' if s.dropped else ''}  modbus {s.modbus_requests} req / "
        f"{s.setpoint_writes} cmd  frames {s.tactile_frames}"
        + (f"  skipped {s.frames_skipped}" if s.frames_skipped else "")
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        burst_len, burst_period = _burst(args.crc_burst) if args.crc_burst else (0, 0)
        gripper_faults = FaultConfig(
            crc_corrupt_p=args.crc_p, crc_burst_len=burst_len, crc_burst_period=burst_period
        )
        config = RigConfig(
            object_name=args.object,
            objects=args.objects,
            seed=args.seed,
            lift_mm=args.lift_mm,
            steady_s=args.steady_s,
            pour_g_s=args.pour,
            pour_delay_s=args.pour_delay,
            pull_n=args.pull,
            pull_delay_s=args.pull_delay,
            arm=args.arm,
            profile=get_profile(args.profile),
            slave_id=args.slave_id,
        )
        rig = SimRig(config, gripper_faults=gripper_faults)
    except (ValueError, KeyError, OSError) as exc:
        print(f"agpt-emulate: error: {exc}", file=sys.stderr)
        return 2
    links: list[Path] = []
    # Ctrl-C and SIGTERM end the run cleanly (explicit handlers: a rig started in the background
    # by a non-interactive shell inherits SIGINT ignored, and `kill` sends SIGTERM). The handler
    # only sets a flag: taking a lock in a signal handler (Event.set) can deadlock the main thread.
    stopping: list[int] = []
    previous: list[tuple[signal.Signals, Any]] = []
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous.append((signum, signal.signal(signum, lambda n, f: stopping.append(n))))
    try:
        rig.start()
        if args.links is not None:
            links = _make_links(args.links, rig)
        gport, tport = (
            (str(links[0]), str(links[1])) if links else (rig.gripper_port, rig.tactile_port)
        )
        aport = str(links[2]) if len(links) > 2 else rig.arm_port
        arm_opt = f" --arm-port {aport}" if aport else ""
        p = config.profile
        print(f"agpt-emulate: {config.object_name} ({rig.object_width_mm:g} mm) on the simulator")
        protocol = "EG2-4B1 framed" if isinstance(p, FramedGripperProfile) else "EG2 Modbus RTU"
        print(f"  gripper port: {rig.gripper_port}   ({protocol}, profile {p.name}, ", end="")
        print(f"slave {config.slave_id}, {p.baudrate} 8N1)")
        print(f"  tactile port: {rig.tactile_port}   (tactile board, 921600 8N1, 160 Hz)")
        for link in links:
            print(f"  link: {link} -> {os.readlink(link)}")
        print("run the controller in another terminal:")
        print(
            f"  agpt-controller --backend hw --gripper-port {gport} --tactile-port {tport} "
            f"--profile {p.name} --slave-id {config.slave_id} "
            f"--object-width-mm {rig.object_width_mm:g}{arm_opt}"
        )
        print("Ctrl-C to stop.", flush=True)
        t_start = time.monotonic()
        next_status = t_start + args.status_every
        printed = 0
        pending = {"silence": args.silence_after, "crc": args.crc_persistent_after}
        fault_after = args.fault_after if args.fault_code is not None else None
        while args.duration is None or time.monotonic() - t_start < args.duration:
            time.sleep(0.05)
            if stopping:
                break
            now = time.monotonic()
            lifted = rig.lifted_at_s
            if lifted is not None:
                if pending["silence"] is not None and now - lifted >= pending["silence"]:
                    rig.silence_tactile()
                    pending["silence"] = None
                if pending["crc"] is not None and now - lifted >= pending["crc"]:
                    rig.configure_gripper_link(crc_corrupt_p=1.0)
                    pending["crc"] = None
                if fault_after is not None and now - lifted >= fault_after:
                    rig.inject_device_fault(int(args.fault_code))
                    fault_after = None
            for ev in rig.events[printed:]:
                print(f"[{ev.sim_t_s:7.2f} s] {ev.name}: {ev.detail}", flush=True)
            printed = len(rig.events)
            if rig.error is not None:
                break
            if args.status_every > 0 and now >= next_status:
                next_status = now + args.status_every
                print(_format_status(rig.status()), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        rig.close()
        for link in links:
            with contextlib.suppress(OSError):
                link.unlink()
        for signum, handler in previous:
            signal.signal(signum, handler)
    s = rig.slave.stats
    injected = [
        f"{where} {kind} {n}"
        for where, inj in (("modbus", rig.gripper_faults), ("tactile", rig.tactile_faults))
        for kind, n in inj.counts.items()
        if n
    ]
    print(
        f"agpt-emulate: stopped after {rig.frames} frames ({rig.frames_skipped} skipped, worst lag "
        f"{rig.max_lag_s * 1e3:.1f} ms); modbus {s.requests} requests, {s.crc_errors} bad-CRC "
        f"requests; {rig.board.stats.frames_sent} tactile frames; faults injected: "
        + (", ".join(injected) or "none")
        + (
            f"; heaviest mass held {rig.max_mass_held_g:.1f} g (simulator truth)"
            if rig.max_mass_held_g is not None
            else ""
        ),
        flush=True,
    )
    if rig.error is not None:
        print(f"agpt-emulate: error: simulation stopped: {rig.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
