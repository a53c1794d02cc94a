"""Keyboard teleoperation: a person demonstrates by driving the gripper from a terminal.

    .venv/bin/python -m agpt.demo.teleop --sim spice_jar --out runs/demo1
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
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import sys
import termios
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from agpt.data.recorder import RunRecorder, sim_row, tick_row
from agpt.demo.labels import MARKS_SIDECAR, Mark
from agpt.demo.suggest import TactileWatch, WatchConfig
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

KEYS: dict[str, str] = {
    "c": "close",
    "o": "open",
    " ": "hold",
    "h": "hold",
    ",": "nudge_close",
    ".": "nudge_open",
    "+": "faster",
    "=": "faster",
    "-": "slower",
    "f": "firmer",
    "s": "softer",
    "u": "arm_up",
    "j": "arm_down",
    "q": "quit",
    "\x1b": "quit",  # Esc
    "g": "mark_stable",
    "d": "mark_disturb",
    "x": "mark_slipped",
    "l": "mark_lifted",
    "y": "accept",
    "r": "reject",
    "z": "undo",
    "k": "discard",
    "t": "next",
}
#: Keys that make marks (ignored before the recording has its first row).
MARKING_KEYS = frozenset("gdxlyrzkt")
HELP = "[c]lose [o]pen [space]hold [,.]nudge [+-]speed [f/s]force [u/j]arm [q]uit"
MARK_HELP = (
    "marks: [g]rasp holds [d]isturbance start/end [x]slipped [l]ifted "
    "[y/r] accept/reject a suggestion [z]undo [k]discard [t]next demo"
)
#: Short names of the marks on the status line.
MARK_SHORT = {
    "contact": "contact",
    "stable": "holds",
    "lifted": "lifted",
    "disturb_start": "dist>",
    "disturb_end": "<dist",
    "slipped": "SLIPPED",
    "unstable": "slip",
    "discard": "DISCARD",
}


@dataclass(frozen=True, slots=True)
class TeleopConfig:
    speed: int = 300  # initial speed set-point
    force: int = 300  # initial force limit (6 N on the 20 N EG2 profile)
    speed_step: int = 100
    force_step: int = 50
    nudge: int = 10
    arm_step_mm: float = 10.0
    arm_speed_m_s: float = 0.05
    rate_hz: float = 160.0
    status_hz: float = 20.0
    #: The arm counts as up this far above where the demonstration started.
    arm_up_mm: float = 5.0
    #: Hardware: no tactile frame this long after the start is an error.
    tactile_wait_s: float = 5.0
    #: Hardware: no good gripper read this long is an error (single misses are ridden through).
    gripper_miss_s: float = 1.0


class StaticArm(ArmPose):
    """A fixed end-effector pose, for a hardware demonstration without an arm interface."""

    def __init__(self, pose: Pose | None = None) -> None:
        self._pose = pose or Pose(t_s=0.0)

    def read_pose(self) -> Pose:
        return self._pose


@contextlib.contextmanager
def cbreak_terminal(fd: int) -> Iterator[None]:
    """Non-canonical, no-echo, non-blocking reads on ``fd``; restored on exit (even on error)."""
    if not os.isatty(fd):
        yield
        return
    old = termios.tcgetattr(fd)
    new = termios.tcgetattr(fd)
    new[3] &= ~(termios.ICANON | termios.ECHO)  # lflags: key by key, no echo; ISIG kept
    new[6][termios.VMIN] = 0
    new[6][termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, new)
    try:
        yield
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def read_keys(fd: int) -> str:
    """Every key pressed since the last call, without blocking ('' if none)."""
    ready, _, _ = select.select([fd], [], [], 0.0)
    if not ready:
        return ""
    try:
        data = os.read(fd, 64)
    except (BlockingIOError, InterruptedError):
        return ""
    if not data:
        return "q"  # end of input: stop like a quit key
    return data.decode("utf-8", errors="ignore")


@dataclass(slots=True)
class Suggestion:
    """Something the sensors saw, waiting for the operator's y / r."""

    kind: str  # "slipped" (a drop) | "unstable" (a slip while held)
    frame: int
    end_frame: int | None = None
    outcome: str = "pending"  # pending | accepted | rejected | superseded (by a drop)

    def as_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind, "frame": self.frame, "outcome": self.outcome}
        if self.end_frame is not None:
            d["end_frame"] = self.end_frame
        return d

    def describe(self, rate_hz: float) -> str:
        t = self.frame / rate_hz
        if self.kind == "slipped":
            return f"drop at {t:.2f}s (pads lost contact)"
        assert self.end_frame is not None
        return f"slip at {t:.2f}-{self.end_frame / rate_hz:.2f}s"


class KeyboardTeleop:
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

    # -- marks ---------------------------------------------------------------------------------
    def _episode_info(self) -> dict[str, Any]:
        info: dict[str, Any] = {"demonstration": self.demo}
        if self.object_name:
            info["object"] = self.object_name
        return info

    def _begin(self) -> None:
        self.recorder.begin_episode(**self._episode_info())
        self.marks, self.suggestions = [], []
        self.disturbing = False
        self.watch.reset()
        self._z0 = None
        self._arm_moved_up = False
        self._arm_base = None
        self._arm_offset_mm = 0.0

    def _end(self) -> None:
        if self.recorder.episode_index < 0:
            return
        self.recorder.end_episode(
            marks=[m.as_json() for m in self.marks],
            suggestions=[s.as_json() for s in self.suggestions],
        )
        self.summary["demonstrations"] += 1

    def _save_marks(self) -> None:
        """Append the episode's marks to the sidecar (crash-safe; the last line wins)."""
        line = {
            "episode_index": self.recorder.episode_index,
            "marks": [m.as_json() for m in self.marks],
        }
        with open(self.recorder.path / MARKS_SIDECAR, "a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")

    def add_mark(self, mark: Mark) -> None:
        self.marks.append(mark)
        self.summary["marks"] += 1
        self._save_marks()
        t = mark.frame / self.config.rate_hz
        span = f"..{mark.end_frame / self.config.rate_hz:.2f}s" if mark.end_frame else ""
        self._say(
            f"mark: {mark.kind} at t={t:.2f}s{span} (tick {mark.frame}, {mark.source}) "
            f"demo {self.demo}"
        )

    def _say(self, text: str) -> None:
        """A line above the status line (it stays on the screen)."""
        self.out.write(f"\r\x1b[K{text}\n")
        self.out.flush()

    def _has(self, kind: str) -> bool:
        return any(m.kind == kind for m in self.marks)

    def _arm_up(self) -> bool:
        if self._has("lifted"):
            return True
        if self._z0 is not None and (self._z - self._z0) * 1000.0 > self.config.arm_up_mm:
            return True
        # No arm agpt can see move (a fixed pose): after "grasp holds" the arm may be up.
        return not self._arm_moved_up and self._has("stable") and not self._arm_known()

    def _arm_known(self) -> bool:
        return not isinstance(self.arm, StaticArm)

    def mark_key(self, act: str) -> None:
        """Apply one marking key at the current tick."""
        k = self.frame
        if act == "mark_stable":
            if self._has("stable"):
                self.message = "already marked 'grasp holds' (z undoes it)"
                return
            self.add_mark(Mark("stable", k))
        elif act == "mark_lifted":
            self.add_mark(Mark("lifted", k))
        elif act == "mark_disturb":
            self.add_mark(Mark("disturb_end" if self.disturbing else "disturb_start", k))
            self.disturbing = not self.disturbing
        elif act == "mark_slipped":
            self.add_mark(Mark("slipped", k))
        elif act == "discard":
            self.add_mark(Mark("discard", k))
        elif act in ("accept", "reject"):
            pending = [s for s in self.suggestions if s.outcome == "pending"]
            if not pending:
                self.message = "no suggestion to answer"
                return
            sug = pending[0]
            if act == "reject":
                sug.outcome = "rejected"
                self._say(f"rejected: {sug.describe(self.config.rate_hz)}")
                return
            sug.outcome = "accepted"
            self.add_mark(Mark(sug.kind, sug.frame, "suggestion", end_frame=sug.end_frame))
        elif act == "undo":
            mine = [i for i, m in enumerate(self.marks) if m.source != "sensor"]
            if not mine:
                self.message = "nothing to undo"
                return
            m = self.marks.pop(mine[-1])
            if m.kind in ("disturb_start", "disturb_end"):
                self.disturbing = m.kind == "disturb_end"  # back to before that key
            self._save_marks()
            self._say(f"undone: {m.kind} at tick {m.frame}")
        elif act == "next":
            if self.watch.in_contact:
                # The next demonstration's first ticks calibrate the pads: they must be free.
                self.message = "the pads are loaded: open the gripper, then t"
                return
            self._end()
            self.demo += 1
            self._begin()
            self._say(f"demonstration {self.demo}: open the gripper, pads free, then close")
            self._started = True

    def _on_watch(self, ev: Any) -> None:
        if ev.kind == "calibration_failed":
            self.message = f"tactile calibration failed ({ev.detail}); open and press t"
        elif ev.kind == "contact":
            self.add_mark(Mark("contact", ev.frame, "sensor"))
        elif ev.kind == "contact_lost":
            if self._arm_up() and self.action != "open" and not self._has("slipped"):
                self._suggest(Suggestion("slipped", ev.frame))
        elif ev.kind == "slip":
            held = self._has("stable") or self._has("lifted")
            if held and self._arm_up() and not self._has("slipped"):
                self._suggest(Suggestion("unstable", ev.frame, ev.end_frame))

    def _suggest(self, sug: Suggestion) -> None:
        pending = [s for s in self.suggestions if s.outcome == "pending"]
        if sug.kind == "slipped":
            # A drop labels the whole grasp unstable: the slips before it need no answer.
            for s in pending:
                if s.kind == "unstable":
                    s.outcome = "superseded"
        elif pending and pending[-1].kind == "unstable":
            last = pending[-1]
            end = last.end_frame if last.end_frame is not None else last.frame
            if sug.frame <= end + self.watch.config.slip_merge_s * self.config.rate_hz:
                last.end_frame = max(end, sug.end_frame if sug.end_frame is not None else end)
                return  # the same slide, still going: the pending suggestion grows
        self.suggestions.append(sug)
        self._say(f"suggestion: {sug.describe(self.config.rate_hz)} -- [y]es / [r]eject")

    def _auto_lifted(self, arm_moving: bool) -> None:
        """The arm agpt moves has arrived up with the object held: the hold starts here."""
        if (
            self._arm_moved_up
            and not arm_moving
            and not self._has("lifted")
            and self._has("stable")
            and self.watch.in_contact
            and self._z0 is not None
            and (self._z - self._z0) * 1000.0 > self.config.arm_up_mm
        ):
            self.add_mark(Mark("lifted", self.frame, "sensor"))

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


def _paced(step: Callable[[], float], speed_factor: float) -> Callable[[], float]:
    """Wrap a simulator step so that sim time follows the wall clock (x ``speed_factor``)."""
    t_wall0 = time.monotonic()

    def advance() -> float:
        t = step()
        ahead = t / speed_factor - (time.monotonic() - t_wall0)
        if ahead > 0:
            time.sleep(ahead)
        return t

    return advance


def _hw_clock(rate_hz: float) -> Callable[[], float]:
    """Fixed-rate tick on hardware: sleep to the next deadline, return time since start."""
    t0 = time.monotonic()
    k = 0

    def advance() -> float:
        nonlocal k
        k += 1
        deadline = t0 + k / rate_hz
        now = time.monotonic()
        if deadline > now:
            time.sleep(deadline - now)
        return time.monotonic() - t0

    return advance


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="agpt-teleop",
        description="Keyboard demonstration: drive the gripper, mark the moments the datasets "
        "need (agpt.demo.teleop; then agpt-dataset build)",
    )
    p.add_argument("--out", type=Path, required=True, help="run log directory to create")
    p.add_argument("--object", help="name of the object demonstrated (the dataset's split)")
    p.add_argument("--sim", metavar="OBJECT", help="demonstrate on the simulator with OBJECT")
    p.add_argument("--objects", default="train", help="catalog for --sim ('train', 'test', file)")
    p.add_argument("--grasp-height-mm", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed-factor", type=float, default=1.0, help="sim time per wall second")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--overwrite", action="store_true")
    hw = p.add_argument_group("hardware")
    hw.add_argument("--gripper-port", help="gripper serial port (RS-485 adapter)")
    hw.add_argument("--tactile-port", help="tactile board serial port")
    hw.add_argument("--arm-port", help="arm link (agpt.hardware.arm_link): u / j move the arm")
    hw.add_argument(
        "--profile", default="eg2-4c2", help="gripper profile: eg2-4c2 (Modbus RTU) or eg2-4b1"
    )
    hw.add_argument("--max-force-n", type=float, help="grip force of set-point 1000 (N), measured")
    hw.add_argument("--slave-id", type=int, default=1)
    hw.add_argument("--gripper-baud", type=int, default=115200)
    hw.add_argument("--tactile-baud", type=int, default=921600)
    hw.add_argument("--gripper-timeout-ms", type=float, default=40.0, help="reply timeout (40)")
    hw.add_argument("--gripper-retries", type=int, default=2, help="retries per call (2)")
    hw.add_argument("--gripper-budget-ms", type=float, default=130.0, help="per call (130)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = _parser()
    args = p.parse_args(argv)
    if bool(args.sim) == bool(args.gripper_port):
        p.error("give either --sim OBJECT or --gripper-port/--tactile-port")
    try:
        summary = _run_sim(p, args) if args.sim else _run_hw(p, args)
    except HardwareError as exc:
        print(
            f"\nagpt-teleop: error: {exc} (the log so far is kept in {args.out})", file=sys.stderr
        )
        return 2
    print(
        f"recorded {summary['rows']} ticks to {args.out}: {summary['demonstrations']} "
        f"demonstration(s), {summary['marks']} mark(s)"
    )
    return 0


def _run_sim(p: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    from agpt.sim.catalog import resolve_objects
    from agpt.sim.world import SimWorld

    catalog = resolve_objects(args.objects)
    if args.sim not in catalog:
        p.error(f"object {args.sim!r} not in {args.objects!r}: {', '.join(sorted(catalog))}")
    world = SimWorld(catalog[args.sim], seed=args.seed, grasp_height_mm=args.grasp_height_mm)
    world.connect()
    rec = RunRecorder(
        args.out,
        sim=True,
        source="sim",
        object_name=args.sim,
        seed=args.seed,
        info={
            "demonstrator": "keyboard",
            "catalog": args.objects,
            "max_force_n": world.gripper.max_force_n,
        },
        overwrite=args.overwrite,
    )

    def truth() -> dict[str, float]:
        return sim_row(world.truth())

    try:
        with rec:
            tele = KeyboardTeleop(
                world.gripper,
                world.tactile,
                world.arm,
                rec,
                advance=_paced(world.tick, args.speed_factor),
                truth=truth,
                object_name=args.sim,
            )
            return tele.run(args.duration)
    finally:
        world.disconnect()


def _run_hw(p: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    import dataclasses

    from agpt.hardware.eg2 import EG2Config
    from agpt.hardware.factory import open_gripper
    from agpt.hardware.profiles import PROFILES
    from agpt.hardware.tactile import SerialTactileSensor

    if not args.tactile_port:
        p.error("hardware needs --tactile-port too")
    if args.profile not in PROFILES:
        p.error(f"unknown gripper profile {args.profile!r}; known: {sorted(PROFILES)}")
    profile = PROFILES[args.profile]
    if args.max_force_n is not None:
        profile = dataclasses.replace(profile, max_force_n=args.max_force_n)
    driver = EG2Config(
        attempt_timeout_s=args.gripper_timeout_ms / 1000.0,
        retries=args.gripper_retries,
        call_budget_s=args.gripper_budget_ms / 1000.0,
        connect_budget_s=max(0.5, 5 * args.gripper_budget_ms / 1000.0),
    )
    gripper = open_gripper(
        args.gripper_port, profile, slave_id=args.slave_id, baudrate=args.gripper_baud,
        config=driver, connect=False,
    )  # fmt: skip
    tactile = SerialTactileSensor(args.tactile_port, baudrate=args.tactile_baud)
    arm: ArmPose = StaticArm()
    opened: list[Any] = []
    try:
        gripper.connect()
        opened.append(gripper)
        tactile.connect()
        opened.append(tactile)
        if args.arm_port:
            from agpt.hardware.arm_link import ArmLink

            link = ArmLink(args.arm_port)
            link.connect()
            opened.append(link)
            arm = link
        rec = RunRecorder(
            args.out,
            source="hw",
            object_name=args.object,
            info={
                "demonstrator": "keyboard",
                "max_force_n": gripper.max_force_n,
                "profile": profile.name,
                "gripper_port": args.gripper_port,
                "tactile_port": args.tactile_port,
                "arm_port": args.arm_port,
            },
            overwrite=args.overwrite,
        )
        with rec:
            tele = KeyboardTeleop(
                gripper,
                tactile,
                arm,
                rec,
                advance=_hw_clock(160.0),
                object_name=args.object,
                hardware=True,
            )
            return tele.run(args.duration)
    finally:
        for dev in reversed(opened):
            with contextlib.suppress(Exception):
                dev.disconnect()


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        raise SystemExit(main())
