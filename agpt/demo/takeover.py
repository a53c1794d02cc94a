"""Human-gated DAgger on a running learned grip: a person corrects it from the terminal.

    agpt-teleop --policy --sim spice_jar --out runs/corrections
    agpt-teleop --policy --gripper-port /dev/ttyUSB0 --tactile-port /dev/ttyACM0 \
        --object-width-mm 58 --out runs/corrections

The controller runs its whole cycle with the learned grip (``grip_mode = "policy"``,
docs/controller.md "Learned grip"); the operator takes the grip over with the teleoperation's
force keys and hands it back:

``f`` firmer / ``s`` softer
    take the grip over: the operator's set-point :data:`STEP` times the present one, or the
    present one over it (again to go on; kept within the shell's floor and caps, which still
    guard it, with its rate limits);
``h`` or space
    hand the grip back to the policy;
``x``
    the object slipped (a ``slipped`` mark);
``q``
    end the run (the gripper is left safe, the log closed).

Each takeover becomes a ``takeover`` mark over its ticks, from the tick after the first key
(the first the operator's ask reaches) to the hand-back (or the end of the hold); the
controller's own states give the ``contact``, ``stable`` (the lift starts) and ``lifted`` (the
first hold) marks, so that ``agpt-dataset build --logs`` labels the run as a demonstration: the
takeover ticks are its ``takeover`` segments, in the adaptation set, where ``shell.teacher_n`` is
the person's ask (``action.force`` the grip the shell let through) and ``shell.anchor_n`` the
anchor the policy read (agpt.demo.labels). The marks go into the episode's ``meta.json`` entry
at the close and, as they are made, into the log's ``marks.jsonl`` (a crash keeps them).

Keys are read and the status line drawn by a thread; the tick only takes the keys it left
(:meth:`Takeover.on_tick`: no I/O, nothing formatted). On the simulator the hook also paces the
loop to the wall clock (``pace``: sim seconds per wall second), since a person reacts in wall
time; on hardware the devices pace it.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from pathlib import Path
from typing import TextIO

from agpt.control.loop import Controller
from agpt.control.states import State
from agpt.demo.labels import MARKS_SIDECAR, Mark
from agpt.demo.teleop_keys import KEYS, read_keys

#: A force key multiplies the operator's set-point by this factor (f) or divides it (s).
STEP = 1.25
#: The status line is redrawn this often (Hz).
STATUS_HZ = 10.0
HELP = (
    "learned grip running: [f]irmer / [s]ofter take the grip over, [h]/space hand it back, "
    "[x] slipped, [q]uit"
)
_HELD = (State.HOLD, State.ADAPT)


class Takeover:
    """The operator's takeover of the learned grip (see the module doc): a tick hook
    (:meth:`on_tick`) and a thread for the terminal (:meth:`start` / :meth:`stop`)."""

    def __init__(
        self, ctrl: Controller, fd: int, out: TextIO, log_dir: Path, pace: float | None = None
    ) -> None:
        self.ctrl = ctrl
        self.pace = pace
        self._wall0: float | None = None
        self._t0 = 0.0
        self._t_start: float | None = None
        self.fd = fd
        self.out = out
        self.log_dir = log_dir
        self.marks: list[Mark] = []
        self.quit = False
        self.takeovers = 0
        self._keys: collections.deque[str] = collections.deque()
        self._since: int | None = None  # the first tick of the takeover going on
        self._seen: set[str] = set()  # the controller's marks made so far
        self._saved = 0  # marks written to the sidecar
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._terminal, name="agpt-takeover", daemon=True)

    # -- the tick ------------------------------------------------------------------------------
    def on_tick(self, ctrl: Controller) -> None:
        """Real-time: the keys the thread left, and the controller's own marks."""
        k = ctrl.log.n - 1  # this tick's row: its frame in the episode
        if k < 0:
            return
        state = ctrl.fsm.state
        self._controller_marks(state, k)
        shell = ctrl.shell
        while self._keys:
            act = KEYS.get(self._keys.popleft())
            if act in ("firmer", "softer") and state in _HELD and not shell.probing:
                base = shell.teacher_n if shell.teacher_n is not None else shell.force_n
                want = base * STEP if act == "firmer" else base / STEP
                # Within what the shell lets through: a key past a cap would otherwise seem dead.
                shell.teacher_n = min(max(want, ctrl.cfg.grip_min_n), shell.cap_n)
                if self._since is None:
                    self._since = k + 1  # this tick's row holds the policy's set-point
                    self.takeovers += 1
            elif act == "hold":
                self._hand_back(k)
            elif act == "mark_slipped":
                self.marks.append(Mark("slipped", k, "key"))
            elif act == "quit":
                self.quit = True
        if self._since is not None and state not in _HELD:
            self._hand_back(k - 1)  # the hold ended (release, drop, fault)
        if self.pace is not None:
            self._wait_for_the_wall_clock(ctrl.backend.now_s())

    def _wait_for_the_wall_clock(self, t_s: float) -> None:
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0, self._t0 = now, t_s
            return
        ahead = (t_s - self._t0) / self.pace - (now - self._wall0) if self.pace else 0.0
        if ahead > 0.0:
            time.sleep(ahead)

    def _hand_back(self, last: int) -> None:
        if self._since is None:
            return
        if last >= self._since:  # not when the hold ended on the key's own tick
            self.marks.append(Mark("takeover", self._since, "key", end_frame=last))
        self._since = None
        self.ctrl.shell.teacher_n = None

    def _controller_marks(self, state: State, k: int) -> None:
        """The marks the controller's states give: its sensors found contact (the initial
        grasp starts), the grasp held (the lift starts) and the object is up (the first hold)."""
        for kind, entered in (
            ("contact", State.INITIAL_GRASP),
            ("stable", State.LIFT),
            ("lifted", State.HOLD),
        ):
            if state is entered and kind not in self._seen:
                self._seen.add(kind)
                self.marks.append(Mark(kind, k, "sensor"))

    def stop_requested(self, ctrl: Controller) -> bool:
        return self.quit

    # -- the terminal --------------------------------------------------------------------------
    def start(self) -> Takeover:
        self.out.write(HELP + "\n")
        self.out.flush()
        self._thread.start()
        return self

    def stop(self) -> list[Mark]:
        """End the thread; the marks of the run, a takeover still going on closed at the last
        tick."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self._since is not None:
            self._hand_back(self.ctrl.log.n - 1)
        self._save_marks()
        self.out.write("\n")
        self.out.flush()
        return self.marks

    def _terminal(self) -> None:
        while not self._stop.wait(1.0 / STATUS_HZ):
            keys = read_keys(self.fd)
            self._keys.extend(keys)
            if "q" in keys:
                self.quit = True
            self._save_marks()
            self.out.write(self.status_line())
            self.out.flush()

    def status_line(self) -> str:
        c = self.ctrl
        who = "OPERATOR" if c.shell.teacher_n is not None else "policy"
        if self._t_start is None:
            self._t_start = c.backend.now_s()  # the hardware's clock is the machine's
        return (
            f"\r\x1b[Kt={c.backend.now_s() - self._t_start:6.2f}s {c.fsm.state.value:<13s} grip "
            f"{c.shell.force_n:5.2f} N ({who}) anchor {c.shell.anchor_n:4.2f} N "
            f"takeovers {self.takeovers} marks {len(self.marks)}"
        )

    def _save_marks(self) -> None:
        """The sidecar line for the episode when its marks changed (crash-safe: last wins)."""
        n = len(self.marks)
        if n == self._saved:
            return
        self._saved = n
        line = {"episode_index": 0, "marks": [m.as_json() for m in self.marks[:n]]}
        with open(self.log_dir / MARKS_SIDECAR, "a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")
