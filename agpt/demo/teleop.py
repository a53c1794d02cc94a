"""Keyboard teleoperation: a person demonstrates by driving the gripper from a terminal.

    .venv/bin/python -m agpt.cli.teleop --sim spice_jar --out runs/demo1
    agpt-teleop --gripper-port /dev/ttyUSB0 --tactile-port /dev/ttyACM0 --object cup \
        --out runs/hw-demo1

Keys (no Enter needed):  c close   o open   space/h hold here   , . nudge the opening -/+ 10
+ / - speed up / down    f / s force limit up / down   u / j arm up / down 10 mm   q quit

Marks (the labels of the datasets, agpt.demo.labels; each logged with its tick):
g grasp holds   d disturbance starts / ends   x slipped   l the arm is up (when agpt does not
move the arm)   y / r accept / reject the sensors' suggestion   z undo the last mark
k discard this demonstration   t next demonstration (a new episode: open the gripper first)

The sensors add what they can tell on their own (:mod:`agpt.demo.suggest`): first contact (a
mark), the arm up after ``u`` (a mark), and two *suggestions* the operator confirms or rejects:
a drop (the pads lose contact while the arm is up, without an open command) and a slip (a
taxel or centroid jump while held). Marks and suggestions go into each episode's ``meta.json``
entry and, as they are made, into ``marks.jsonl`` (a crash keeps them); the status line shows
the last marks and the pending suggestion. ``agpt-dataset build`` turns the logs into the sets.

The terminal is switched to non-canonical, no-echo mode (termios) and read without blocking
(select + os.read) once per 160 Hz tick; a status line is redrawn 20 times a second. The same
loop drives the simulator (``SimWorld``, paced to the wall clock) or real devices through the
:class:`~agpt.hardware.base.Gripper` / ``TactileSensor`` / ``ArmPose`` interfaces, and every
tick goes to the run log through :class:`~agpt.data.recorder.RunRecorder` (tactile, opening,
pose, the command as sent, the operator's last action as ``phase``). Rows start with the first
tactile frame. Ctrl-C, ``q`` or the end of ``--duration`` restore the terminal and close the log.

The key map, the settings and the terminal are :mod:`agpt.demo.teleop_keys`; the marks
:mod:`agpt.demo.teleop_marks`; the command line (``agpt-teleop``) :mod:`agpt.cli.teleop`.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

from agpt.control.backend import FixedArm
from agpt.data.recorder import RunRecorder, tick_row
from agpt.demo.labels import Mark
from agpt.demo.suggest import TactileWatch, WatchConfig
from agpt.demo.teleop_keys import (
    HELP,
    KEYS,
    MARK_HELP,
    MARK_SHORT,
    MARKING_KEYS,
    Suggestion,
    TeleopConfig,
    cbreak_terminal,
    read_keys,
)
from agpt.demo.teleop_marks import TeleopMarks
from agpt.hardware.base import (
    UNITS_MAX,
    ArmPose,
    Gripper,
    GripperCommand,
    GripperState,
    Pose,
    TactileFrame,
    TactileSensor,
)
from agpt.hardware.errors import HardwareError

__all__ = [
    "HELP",
    "KEYS",
    "MARKING_KEYS",
    "MARK_HELP",
    "MARK_SHORT",
    "KeyboardTeleop",
    "Suggestion",
    "TeleopConfig",
    "cbreak_terminal",
    "read_keys",
]


class KeyboardTeleop(TeleopMarks):
    """The teleoperation loop over any backend (see module doc).

    ``object_name`` and ``episode_info`` go into each episode's ``meta.json`` entry; ``hardware``
    makes a missing tactile stream or a gripper that stops answering an error (on the simulator
    neither can happen)."""

    def __init__(
        self,
        gripper: Gripper,
        tactile: TactileSensor,
        arm: ArmPose,
        recorder: RunRecorder,
        *,
        advance: Callable[[], float],
        truth: Callable[[], dict[str, float]] | None = None,
        config: TeleopConfig | None = None,
        input_fd: int | None = None,
        out: TextIO | None = None,
        object_name: str | None = None,
        watch: WatchConfig | None = None,
        hardware: bool = False,
    ) -> None:
        self.gripper = gripper
        self.tactile = tactile
        self.arm = arm
        self.recorder = recorder
        self.advance = advance  # moves time on by one tick, returns the new time (s)
        self.truth = truth
        self.config = c = config or TeleopConfig()
        self.fd = sys.stdin.fileno() if input_fd is None else input_fd
        self.out = out or sys.stdout
        self.object_name = object_name
        self.hardware = hardware
        self.speed = c.speed
        self.force = c.force
        self.target = UNITS_MAX
        self.action = "idle"
        self.last = GripperCommand(opening=UNITS_MAX, speed=0, force=0)
        self._pending = False
        self._arm_offset_mm = 0.0
        self._arm_base: Pose | None = None
        self._arm_moved_up = False
        self.message = ""
        self.quit = False
        self.watch = TactileWatch(watch, rate_hz=c.rate_hz)
        self.demo = 0
        self.marks: list[Mark] = []
        self.suggestions: list[Suggestion] = []
        self.disturbing = False
        self.frame = 0  # tick of the row being made (frame_index in the episode)
        self._z0: float | None = None  # arm height at the start of the demonstration
        self._z = 0.0
        self._episode_t0 = 0.0
        self._started = False
        self.misses = 0
        self._state: GripperState | None = None
        self._last_good_read = 0.0
        self.summary: dict[str, Any] = {"marks": 0, "demonstrations": 0}
        self._width = 400  # terminal columns (run() asks the terminal)

    def _arm_known(self) -> bool:
        return not isinstance(self.arm, FixedArm)  # a hardware demonstration without an arm link

    # -- keys ----------------------------------------------------------------------------------
    def handle(self, key: str, opening_now: int) -> None:
        """Apply one key press to the operator's set-points or marks."""
        c = self.config
        act = KEYS.get(key)
        if act is None:
            return
        self.message = ""
        if act == "quit":
            self.quit = True
        elif act.startswith("mark_") or act in ("accept", "reject", "undo", "discard", "next"):
            self.mark_key(act)
            return
        elif act == "close":
            self.target, self.action = 0, "close"
        elif act == "open":
            self.target, self.action = UNITS_MAX, "open"
        elif act == "hold":
            self.target, self.action = opening_now, "hold"
        elif act in ("nudge_close", "nudge_open"):
            sign = -1 if act == "nudge_close" else 1
            self.target = int(np.clip(opening_now + sign * c.nudge, 0, UNITS_MAX))
            self.action = "hold"
        elif act in ("faster", "slower"):
            step = c.speed_step if act == "faster" else -c.speed_step
            self.speed = int(np.clip(self.speed + step, 50, UNITS_MAX))
        elif act in ("firmer", "softer"):
            step = c.force_step if act == "firmer" else -c.force_step
            self.force = int(np.clip(self.force + step, 10, UNITS_MAX))
        elif act in ("arm_up", "arm_down"):
            self._move_arm(c.arm_step_mm if act == "arm_up" else -c.arm_step_mm)
            return
        if act != "quit" and self.action != "idle":
            self._pending = True  # (re)send with the new set-points

    def _move_arm(self, dz_mm: float) -> None:
        try:
            if self._arm_base is None:
                self._arm_base = self.arm.read_pose()
            self._arm_offset_mm += dz_mm
            base = self._arm_base
            target = Pose(
                t_s=base.t_s,
                position_m=base.position_m + np.array([0.0, 0.0, self._arm_offset_mm / 1000.0]),
                quat_wxyz=base.quat_wxyz,
            )
            self.arm.move_to(target, self.config.arm_speed_m_s)
            if dz_mm > 0:
                self._arm_moved_up = True
        except NotImplementedError:
            self.message = "this arm cannot be commanded (press l once the arm is up)"
        except HardwareError as exc:
            self.message = f"arm: {exc}"

    # -- the loop ------------------------------------------------------------------------------
    def status_line(self, t_s: float, opening: int, force_n: float) -> str:
        rate = self.config.rate_hz
        marks = " ".join(f"{MARK_SHORT[m.kind]}@{m.frame / rate:.1f}" for m in self.marks[-4:])
        pending = [s for s in self.suggestions if s.outcome == "pending"]
        ask = f" | ? {pending[0].describe(rate)} [y/r]" if pending else ""
        dist = " DISTURBING" if self.disturbing else ""
        link = f" misses={self.misses}" if self.misses else ""
        line = (
            f"t={t_s:6.2f}s opening={opening:4d} force={force_n:5.2f}N "
            f"cmd={self.action:<5s}->{self.target:4d} speed={self.speed:4d} "
            f"force_limit={self.force:4d} rows={self.recorder.rows}{link} | demo {self.demo}"
            f"{dist} marks: {marks or '-'}{ask}" + (f" | {self.message}" if self.message else "")
        )
        # One terminal line (a wrapped one would scroll at every redraw); the keys were
        # printed at the start.
        return "\r\x1b[K" + line[: self._width - 1]

    def _read_state(self, now: float) -> GripperState:
        try:
            state = self.gripper.read_state()
        except HardwareError as exc:
            self.misses += 1
            if self._state is None or now - self._last_good_read > self.config.gripper_miss_s:
                raise HardwareError(
                    f"the gripper has not answered for {now - self._last_good_read:.2f} s: {exc}"
                ) from exc
            return self._state
        self._state, self._last_good_read = state, now
        return state

    def run(self, duration_s: float | None = None) -> dict[str, Any]:
        """Drive until ``q`` (or ``duration_s`` of backend time); returns a small summary."""
        redraw = max(1, round(self.config.rate_hz / self.config.status_hz))
        n = 0
        t = 0.0
        wall0 = time.monotonic()
        self._last_good_read = wall0
        try:
            self._width = os.get_terminal_size(self.out.fileno()).columns
        except (OSError, ValueError, AttributeError):
            self._width = 400  # not a terminal (a test's pipe): keep the whole line
        if self._width < 40:
            self._width = 400  # a pty without a size
        with cbreak_terminal(self.fd):
            self.out.write(HELP + "\n" + MARK_HELP + "\n")
            try:
                while not self.quit and (duration_s is None or t < duration_s):
                    self._tick(t, n, redraw, wall0)
                    n += 1
                    t = self.advance()
            finally:
                for ev in self.watch.flush():
                    self._on_watch(ev)
                self._end()
                self.out.write("\n")
                self.out.flush()
        self.summary.update({"ticks": n, "t_s": t, "rows": self.recorder.rows})
        return self.summary

    def _tick(self, t: float, n: int, redraw: int, wall0: float) -> None:
        now = time.monotonic()
        state = self._read_state(now)
        frame: TactileFrame | None = self.tactile.latest()
        if frame is None and not self._started:
            # No rows before the first tactile frame: the first ticks of a log calibrate the
            # pads (agpt-train, the watch), and a zero frame would spoil that.
            if self.hardware and now - wall0 > self.config.tactile_wait_s:
                raise HardwareError(
                    f"no tactile frame in {self.config.tactile_wait_s:g} s: is the board "
                    "streaming (port, baud rate)?"
                )
            for key in read_keys(self.fd):
                if key in MARKING_KEYS:
                    continue  # nothing recorded yet to mark
                self.handle(key, state.opening)
            if n % redraw == 0:
                self.message = "waiting for the first tactile frame"
                self.out.write(self.status_line(t, state.opening, state.force_n))
                self.out.flush()
            return
        if not self._started:
            self._started = True
            self.message = ""
            self._begin()
            self._episode_t0 = t
        self.frame = self.recorder.frame_index
        if self.frame == 0:
            self._episode_t0 = t
        try:
            pose = self.arm.read_pose()
            self._z = float(pose.position_m[2])
            if self._z0 is None:
                self._z0 = self._z
            moving = bool(self.arm.is_moving())
        except HardwareError as exc:
            self.message = f"arm: {exc}"
            pose, moving = Pose(t_s=t), False
        for key in read_keys(self.fd):
            self.handle(key, state.opening)
            if self.frame != self.recorder.frame_index:  # 't' began a new episode
                self.frame = self.recorder.frame_index
                self._episode_t0 = t
        sent = False
        if self._pending:
            try:
                self.last = self.gripper.command(self.target, self.speed, self.force)
                self._pending, sent = False, True
                self.watch.commanded(self.frame)
            except HardwareError as exc:
                self.misses += 1
                self.message = f"command not sent, retrying: {exc}"
        for ev in self.watch.update(self.frame, frame.counts if frame is not None else None):
            self._on_watch(ev)
        self._auto_lifted(moving)
        row = tick_row(
            frame=frame,
            state=state,
            pose=pose,
            command=self.last,
            sent=sent,
            phase=self.action,
        )
        row["timestamp"] = t - self._episode_t0
        if self.truth is not None:
            row.update(self.truth())
        self.recorder.append(row)
        if n % redraw == 0:
            self.out.write(self.status_line(t, state.opening, state.force_n))
            self.out.flush()
