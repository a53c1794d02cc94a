"""Marks during keyboard teleoperation: the operator's marking keys, the sensors' marks and
suggestions, and the episode bookkeeping they go into (``meta.json`` and the marks sidecar).

:class:`TeleopMarks` is the marking half of :class:`agpt.demo.teleop.KeyboardTeleop`, which
owns the state declared here and drives the devices.
"""

from __future__ import annotations

import json
from typing import Any, TextIO

from agpt.data.recorder import RunRecorder
from agpt.demo.labels import MARKS_SIDECAR, Mark
from agpt.demo.suggest import TactileWatch
from agpt.demo.teleop_keys import Suggestion, TeleopConfig
from agpt.hardware.base import (
    Pose,
)


class TeleopMarks:
    """The marking half of the teleoperation loop (mixed into ``KeyboardTeleop``)."""

    config: TeleopConfig
    recorder: RunRecorder
    watch: TactileWatch
    out: TextIO
    object_name: str | None
    demo: int
    marks: list[Mark]
    suggestions: list[Suggestion]
    disturbing: bool
    frame: int
    message: str
    action: str
    summary: dict[str, Any]
    _z0: float | None
    _z: float
    _arm_moved_up: bool
    _arm_base: Pose | None
    _arm_offset_mm: float
    _started: bool

    def _arm_known(self) -> bool:
        """Whether agpt sees the arm move (False for a fixed pose)."""
        raise NotImplementedError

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
