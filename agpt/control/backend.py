"""Backends: where the controller's devices live and how time advances.

The contract is :class:`agpt.hardware.backend.Backend` (below the data layer, so that a recorded
run replays as one: :class:`agpt.data.replay.ReplayBackend`). Here:

* :class:`SimBackend` -- a :class:`agpt.sim.world.SimWorld`; lock-step (one physics frame per
  tick, as fast as the computer goes); knows where the grasp, lift and place poses are.
* :class:`HardwareBackend` -- any Gripper / TactileSensor / ArmPose (the EG2 driver, the serial
  tactile reader, a fixed or externally driven arm); real time at the control rate.
"""

from __future__ import annotations

import contextlib
import gc
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from agpt.hardware.arm_link import ArmLink
from agpt.hardware.backend import Backend
from agpt.hardware.base import ArmPose, Gripper, Pose, TactileFrame, TactileSensor
from agpt.hardware.errors import DeviceDisconnected, HardwareError
from agpt.hardware.link import GripperLink, LinkConfig, LinkStats

if TYPE_CHECKING:
    from agpt.sim.disturbances import Disturbance
    from agpt.sim.world import SimWorld


class SimBackend(Backend):
    """The simulator. Disturbances are given relative to the moment the object is first held,
    so that "pour from 1 s after lift" means the same whatever the approach took."""

    lockstep = True

    def __init__(self, world: SimWorld, disturbances: Sequence[Disturbance] = ()) -> None:
        self.world = world
        self.gripper = world.gripper
        self.tactile = world.tactile
        self.arm = world.arm
        self._pending = list(disturbances)

    def now_s(self) -> float:
        return self.world.t_s

    def advance(self, period_s: float) -> None:
        self.world.tick()

    def arm_target(self, name: str, lift_mm: float) -> Pose | None:
        if name == "lift":
            return self.world.grasp_pose((0.0, 0.0, lift_mm))
        return self.world.grasp_pose()  # grasp and place: the object's spot on the table

    def on_hold(self) -> None:
        t0 = self.world.t_s
        for d in self._pending:
            self.world.add_disturbance(replace(d, start_s=d.start_s + t0))
        self._pending = []

    def truth(self) -> dict[str, float] | None:
        return self.world.truth().as_columns()

    def connect(self) -> None:
        self.world.connect()


class TactileSync:
    """Phase-locks the control ticks to the tactile board's frames.

    The board samples on its own clock at the control rate; a loop on the PC's clock beside it
    sits at an arbitrary phase to the frames, and wherever that phase is near a frame's arrival
    the loop sees a frame twice and skips the next one (every time the two clocks slip past
    each other, on real hardware for seconds at a time), which doubles one tick's taxel change
    and zeroes the next. Locked, every tick gets the next frame, ``phase`` of a period after
    the earliest a frame arrives: late enough that this frame is in whatever the reader thread's
    jitter, early enough that the next one cannot be.

    The board's microsecond stamps (``t_us``, unwrapped) against the host's receive times give
    the board->host offset; its running minimum (leaking upwards by ``leak_s`` per tick, so that
    it follows a drift and recovers from a board reset) is the earliest arrival. Each tick the
    next deadline moves by ``gain`` of its phase error, at most ``max_step_s``. Off when the
    board's frame period is not the control period (within 2 %) or no frames come.
    """

    def __init__(
        self,
        phase: float = 0.7,
        *,
        gain: float = 0.1,
        max_step_s: float = 0.0002,
        leak_s: float = 2e-6,
    ) -> None:
        if not 0.0 < phase < 1.0:
            raise ValueError(f"TactileSync.phase={phase} must be in (0, 1)")
        self.phase = phase
        self.gain = gain
        self.max_step_s = max_step_s
        self.leak_s = leak_s
        self.offset_s: float | None = None  # host time - board time, earliest arrival
        self.frame_period_s: float | None = None  # measured from the board's stamps
        self.locked = False  # the last correction was within one max_step
        self.corrections = 0
        self._last_us: int | None = None
        self._last_seq = -1
        self._board_s = 0.0  # the newest frame's stamp, unwrapped, s

    def correction(self, frame: TactileFrame | None, deadline_s: float, period_s: float) -> float:
        """Real-time. How far to move the next tick's ``deadline_s`` (s, add it)."""
        if frame is None or frame.seq == self._last_seq:
            return 0.0
        if self._last_us is None:
            self._board_s = frame.t_us * 1e-6
        else:
            step = (frame.t_us - self._last_us) & 0xFFFFFFFF
            frames = (frame.seq - self._last_seq) & 0xFFFF
            if step >= 0x80000000 or frames == 0 or step > 2_000_000:
                self._reset()  # the board restarted (or a stall of seconds): start again
                self._board_s = frame.t_us * 1e-6
            else:
                self._board_s += step * 1e-6
                p = step * 1e-6 / frames
                fp = self.frame_period_s
                self.frame_period_s = p if fp is None else fp + 0.05 * (p - fp)
        self._last_us, self._last_seq = frame.t_us, frame.seq
        offset = frame.t_s - self._board_s
        if self.offset_s is None or abs(offset - self.offset_s) > 0.05:
            self.offset_s = offset
        else:
            self.offset_s = min(self.offset_s + self.leak_s, offset)
        fp = self.frame_period_s
        if fp is None or abs(fp - period_s) > 0.02 * period_s:
            self.locked = False
            return 0.0
        arrival = self._board_s + self.offset_s  # the earliest this frame could have arrived
        error = (deadline_s - arrival - self.phase * period_s) % period_s
        if error > 0.5 * period_s:
            error -= period_s
        step_s = max(-self.max_step_s, min(self.max_step_s, -self.gain * error))
        self.locked = abs(error) <= self.max_step_s
        self.corrections += 1
        return step_s

    def _reset(self) -> None:
        self.offset_s = None
        self.frame_period_s = None
        self.locked = False


class HardwareBackend(Backend):
    """Real devices, real time: ``advance`` sleeps to the next tick deadline, counting overruns.

    With an arm that reports a taught grasp pose (:class:`agpt.hardware.arm_link.ArmLink`), the
    controller moves it as on the simulator: ``arm_target`` gives the grasp pose, the grasp pose
    raised by ``lift_mm``, and the grasp pose again to place. With a :class:`FixedArm` it gives
    None (the lab's own arm program moves the arm).

    The tick deadlines are phase-locked to the tactile frames (:class:`TactileSync`) unless
    ``tactile_sync`` is None; by default the phase comes from the gripper link's configuration
    (``LinkConfig.tactile_phase``; 0 there turns the lock off).
    """

    def __init__(
        self,
        gripper: Gripper,
        tactile: TactileSensor,
        arm: ArmPose,
        *,
        tactile_sync: TactileSync | str | None = "auto",
    ) -> None:
        self.gripper = gripper
        self.tactile = tactile
        self.arm = arm
        self._next: float | None = None
        if tactile_sync == "auto":
            link_cfg = getattr(gripper, "config", None)
            phase = link_cfg.tactile_phase if isinstance(link_cfg, LinkConfig) else 0.7
            tactile_sync = TactileSync(phase) if phase > 0 else None
        assert not isinstance(tactile_sync, str), tactile_sync
        self.sync: TactileSync | None = tactile_sync
        #: The oldest newest-frame a tick ended with (s since it arrived): what the tactile
        #: watchdog is measured against, for sizing it (summary: link.tactile.worst_age_ms).
        self.worst_tactile_age_s = 0.0
        #: What became of the last safe command at close: "sent", "not needed", "port gone".
        self.last_command = ""
        self._closed = False

    def now_s(self) -> float:
        return time.monotonic()

    def advance(self, period_s: float) -> None:
        now = time.monotonic()
        if self._next is None:
            self._next = now
        self._next += period_s
        try:
            frame = self.tactile.latest()
        except HardwareError:
            frame = None  # the controller's next read faults on it
        if frame is not None and now - frame.t_s > self.worst_tactile_age_s:
            self.worst_tactile_age_s = now - frame.t_s
        if self.sync is not None:
            self._next += self.sync.correction(frame, self._next, period_s)
        delay = self._next - now
        if delay > 0:
            time.sleep(delay)
        else:
            self.overruns += 1
            self._next = now  # skip the missed ticks rather than bursting to catch up

    def arm_target(self, name: str, lift_mm: float) -> Pose | None:
        grasp_pose = getattr(self.arm, "grasp_pose", None)
        if grasp_pose is None:
            return None
        if name == "lift":
            return grasp_pose((0.0, 0.0, lift_mm))  # type: ignore[no-any-return]
        return grasp_pose()  # type: ignore[no-any-return]

    def connect(self) -> None:
        # Real time from here on: collect once and move everything alive into the permanent
        # generation, so that no full collection of the start-up heap (the models, MuJoCo in an
        # emulator beside us, pyarrow) stops every thread for 100 ms or more in the middle of a
        # grasp (seen here: the tactile reader starved past the watchdog on the first run).
        # Before the ports open: in a long-lived process that collection alone took 300 ms, and
        # made the first frame and pose stale once the devices' readers were running.
        gc.collect()
        gc.freeze()
        super().connect()
        connect_arm = getattr(self.arm, "connect", None)
        if connect_arm is not None:
            connect_arm()

    @property
    def disconnected(self) -> DeviceDisconnected | None:
        """The first device whose port went away, None while all ports work."""
        for dev in (self.gripper, self.tactile, self.arm):
            err = getattr(dev, "error", None)
            if isinstance(err, DeviceDisconnected):
                return err
        return None

    def link_stats(self) -> dict[str, Any]:
        """What the links rode through, for the summary and the run log."""
        out: dict[str, Any] = {}
        stats = getattr(self.gripper, "stats", None)
        if isinstance(stats, LinkStats):
            out["gripper"] = stats.as_dict()
        link_stats = getattr(self.tactile, "link_stats", None)
        if link_stats is not None:
            t = link_stats()
            out["tactile"] = {
                "frames": t.parser.frames,
                "crc_errors": t.parser.crc_errors,
                "frames_lost": t.parser.frames_lost,
                "read_errors": t.read_errors,
                "worst_age_ms": 1000.0 * self.worst_tactile_age_s,
            }
            if self.sync is not None:
                out["tactile"]["phase_locked"] = self.sync.locked
        if self.last_command:
            out["last_command"] = self.last_command
        err = self.disconnected
        if err is not None:
            out["disconnected"] = {"device": err.device, "port": err.port, "error": str(err)}
        return out

    def close(self) -> None:
        """Send what is pending (the fault's "open", say) while the port allows it, then leave
        every device safe: the gripper's disconnect sends stop, the arm's stop where it is.
        Idempotent."""
        if self._closed:
            return
        self._closed = True
        gc.unfreeze()  # what connect() froze may be collected again (a process runs many grasps)
        flush = getattr(self.gripper, "flush", None)
        flushed = True
        if flush is not None and not isinstance(getattr(self.gripper, "error", None), Exception):
            flushed = bool(flush(0.5))  # the pending command (the fault's "open") goes first
        for dev in (self.tactile, self.gripper, self.arm):
            disconnect = getattr(dev, "disconnect", None)
            if disconnect is None:
                continue
            # Closing must not hide the error that got us here.
            with contextlib.suppress(Exception):
                disconnect()
        driver = getattr(self.gripper, "driver", self.gripper)
        if getattr(driver, "stopped_on_disconnect", False):
            self.last_command = "stop sent" if flushed else "stop sent (a pending command was not)"
        elif isinstance(self.disconnected, DeviceDisconnected) and (
            self.disconnected.device == "gripper"
        ):
            self.last_command = "none: the gripper port is gone"
        else:
            self.last_command = "none: the gripper did not answer"


def make_hw_backend(
    gripper_port: str,
    tactile_port: str,
    arm_port: str | None = None,
    *,
    profile: Any = None,
    slave_id: int = 1,
    gripper_baud: int = 115200,
    tactile_baud: int = 921600,
    link: LinkConfig | None = None,
    rate_hz: float = 160.0,
) -> HardwareBackend:
    """The hardware path as agpt-controller builds it: the EG2 driver (behind the I/O thread
    unless ``link.io_thread`` is off), the tactile reader, and an ArmLink or a FixedArm."""
    from agpt.hardware.eg2 import EG2Config, EG2Gripper
    from agpt.hardware.profiles import EG2_4C2
    from agpt.hardware.tactile import SerialTactileSensor

    link = link or LinkConfig()
    driver = EG2Gripper(
        gripper_port,
        slave_id=slave_id,
        baudrate=gripper_baud,
        profile=profile if profile is not None else EG2_4C2,
        config=EG2Config.from_ms(link.attempt_timeout_ms, link.retries, link.call_budget_ms),
    )
    gripper: Gripper = GripperLink(driver, link, tick_s=1.0 / rate_hz) if link.io_thread else driver
    tactile = SerialTactileSensor(tactile_port, baudrate=tactile_baud)
    arm: ArmPose = FixedArm() if arm_port is None else ArmLink(arm_port, stale_ms=link.stale_ms)
    return HardwareBackend(gripper, tactile, arm)


class FixedArm(ArmPose):
    """An arm agpt only reads: a fixed pose (the lab's own arm program moves it)."""

    def __init__(self, position_m: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self._pos = np.asarray(position_m, dtype=np.float64)

    def read_pose(self) -> Pose:
        return Pose(t_s=time.monotonic(), position_m=self._pos.copy())
