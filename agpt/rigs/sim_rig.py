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
    python -m agpt.cli.emulate --object milk_bottle --pull 3 --links /tmp/agpt

(the command line is :mod:`agpt.cli.emulate`; the configuration and status types are in
:mod:`agpt.rigs.config`, the locking device wrappers in :mod:`agpt.rigs.devices`).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from agpt.hardware.base import GripperCommand
from agpt.hardware.emulated.arm_server import ArmLinkServer
from agpt.hardware.emulated.eg2_4b_slave import EG2FrameSlave
from agpt.hardware.emulated.faults import FaultConfig, FaultInjector
from agpt.hardware.emulated.modbus_slave import EG2ModbusSlave
from agpt.hardware.emulated.tactile_board import TactileBoardEmulator
from agpt.hardware.profiles import DeviceProfile, FramedGripperProfile, ModbusGripperProfile
from agpt.profiles import EG2_SIM
from agpt.rigs.arm_program import ArmProgram
from agpt.rigs.config import PHASES, DeviceCall, RigConfig, RigEvent, RigStatus
from agpt.rigs.devices import CatchUpArm, LockedGripper

if TYPE_CHECKING:
    from agpt.sim.truth import SimTruth
    from agpt.sim.world import SimWorld

__all__ = ["PHASES", "DeviceCall", "RigConfig", "RigEvent", "RigStatus", "SimRig", "make_world"]


def make_world(config: RigConfig) -> SimWorld:
    """The rig's world: the object on the table, the gripper open at the grasp pose."""
    from agpt.sim.catalog import find_object
    from agpt.sim.gripper import GripperConfig
    from agpt.sim.world import SimWorld, TactileConfig

    obj = find_object(config.objects, config.object_name)
    approach_mm = config.approach_mm if config.arm == "link" else 0.0
    # The pty and the host's reader thread are the tactile link: no modelled wire on top.
    tactile = TactileConfig(rate_hz=config.rate_hz, transport_latency_s=0.0)
    # The simulated fingers have the served profile's stroke (its opening units mean the same
    # millimetres); the force scale stays the simulator's, announced as host_profile.
    sim_gripper = replace(EG2_SIM, stroke_mm=config.profile.stroke_mm)
    return SimWorld(
        obj,
        seed=config.seed,
        approach_mm=approach_mm,
        tactile=tactile,
        gripper=GripperConfig(profile=sim_gripper),
    )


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
        self.error: BaseException | None = None
        self.frames = 0  # frames stepped by the rig
        self.frames_skipped = 0  # frames not simulated because the host stalled
        self.max_lag_s = 0.0  # worst lateness of a frame behind its wall-clock time
        #: The lab's arm program, played on the world (phase, lift time, heaviest mass held).
        self.program = ArmProgram(self.world, cfg, self._event)
        # Heights are above the grasp pose (with an arm link the world starts above it).
        self._z0 = float(self.world.grasp_pose().position_m[2])
        self.world.connect()
        self.gripper = LockedGripper(self.world.gripper, self.lock, self.catch_up, self._log_call)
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
                CatchUpArm(self.world.arm, self.catch_up),
                self.world.grasp_pose,
                lock=self.lock,
                rate_hz=cfg.rate_hz,
                on_target=self.program.on_arm_target,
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
    def protocol_name(self) -> str:
        """What the gripper port speaks: ``"modbus"`` (EG2 Modbus RTU) or ``"framed"`` (the
        EG2-4B1's own framed protocol)."""
        return "framed" if isinstance(self.config.profile, FramedGripperProfile) else "modbus"

    @property
    def host_profile(self) -> DeviceProfile:
        """The served profile with the simulated gripper's force scale and stroke: what a host
        must use to read ``force_n`` in true newtons (the sim's force = 1000 is 20 N, the
        shipped profiles' 40 N is a placeholder; device units on the wire are the same).
        ``agpt-emulate`` prints it as ``--max-force-n`` in the controller command."""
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

    def _log_call(self, kind: str, cmd: GripperCommand | None, accepted: bool) -> None:
        """A call that reached the simulated gripper (lock held)."""
        self.device_calls.append(DeviceCall(time.monotonic(), self.world.t_s, kind, cmd, accepted))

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
        self.program.on_frame()

    @property
    def phase(self) -> str:
        """The arm program's phase: ``"grasp"``, ``"lifting"``, then ``"lifted"``."""
        return self.program.phase

    @property
    def lifted_at_s(self) -> float | None:
        """``time.monotonic()`` when the lift arrived; None before."""
        return self.program.lifted_at_s

    @property
    def max_mass_held_g(self) -> float | None:
        """Simulator truth: the heaviest mass carried intact since the lift."""
        return self.program.max_mass_held_g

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
            on_table=truth.on_table,
            lift_mm=(z - self._z0) * 1000.0,
            frames_skipped=self.frames_skipped,
            protocol=self.protocol_name,
            gripper_requests=self.slave.stats.requests,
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
