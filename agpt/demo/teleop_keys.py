"""The operator's side of keyboard teleoperation: the key map, the settings, the terminal, and
the sensors' suggestions waiting for an answer (see :mod:`agpt.demo.teleop`)."""

from __future__ import annotations

import contextlib
import os
import select
import termios
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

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
