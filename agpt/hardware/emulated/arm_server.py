"""The arm end of the arm link (:mod:`agpt.hardware.arm_link`) on a pty, driven by any ArmPose.

Reports the arm's pose at ``rate_hz`` (``P`` lines), answers ``H`` with the grasp pose (``G``),
executes ``M`` targets with ``arm.move_to`` and ``S`` by a move to where the arm is. Every call
into the arm happens under ``lock`` (the simulator's data is not thread-safe). ``on_target`` is
called (under the lock) with each accepted target, so the rig can follow the arm program the host
runs.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agpt.hardware.arm_link import format_pose, parse_pose
from agpt.hardware.base import ArmPose, Pose
from agpt.hardware.emulated.pty import PtyDevice


@dataclass(slots=True)
class ArmServerStats:
    reports: int = 0  # P lines sent
    targets: int = 0  # M lines executed
    stops: int = 0
    bad_lines: int = 0


class ArmLinkServer(PtyDevice):
    """The emulated arm controller; ``path`` is what :class:`~agpt.hardware.arm_link.ArmLink`
    opens."""

    thread_name = "arm-server"

    def __init__(
        self,
        arm: ArmPose,
        grasp_pose: Callable[[], Pose],
        *,
        lock: Any = None,
        rate_hz: float = 160.0,
        on_target: Callable[[Pose, float], None] | None = None,
        max_speed_m_s: float = 1.0,
    ) -> None:
        self.arm = arm
        self.grasp_pose = grasp_pose
        self.lock = lock if lock is not None else threading.RLock()
        self.rate_hz = rate_hz
        self.on_target = on_target
        self.max_speed_m_s = max_speed_m_s
        self.stats = ArmServerStats()
        self.ack = 0
        super().__init__()
        self.silent = False  # stop reporting (a stalled arm controller), for fault tests

    def _send(self, line: str) -> None:
        self._pty.write((line + "\n").encode("ascii"))

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        buf = bytearray()
        next_t = time.monotonic()
        while not self._stop.is_set():
            data = self._pty.read(max(0.0, next_t - time.monotonic()))
            if data:
                buf += data
                while (end := buf.find(b"\n")) >= 0:
                    line = bytes(buf[:end]).decode("ascii", "replace").strip()
                    del buf[: end + 1]
                    if line:
                        self._handle(line)
                if len(buf) > 4096:
                    buf.clear()
                continue
            now = time.monotonic()
            if now < next_t:
                continue
            next_t = max(next_t + period, now)
            if self.silent:
                continue
            with self.lock:
                pose = self.arm.read_pose()
                moving = self.arm.is_moving()
            self._send(f"P {self.ack} {int(moving)} {format_pose(pose)}")
            self.stats.reports += 1

    def _handle(self, line: str) -> None:
        parts = line.split()
        try:
            if parts[0] == "H":
                with self.lock:
                    g = self.grasp_pose()
                self._send(f"G {format_pose(g)}")
            elif parts[0] == "M":
                seq = int(parts[1])
                target = parse_pose(parts[2:9], 0.0)
                speed = float(parts[9])
                if not 0.0 < speed <= self.max_speed_m_s:
                    self._send(f"E {seq} speed {speed:g} m/s outside 0..{self.max_speed_m_s:g}")
                    return
                with self.lock:
                    self.arm.move_to(target, speed)
                    self.ack = seq
                    if self.on_target is not None:
                        self.on_target(target, speed)
                self.stats.targets += 1
            elif parts[0] == "S":
                with self.lock:
                    here = self.arm.read_pose()
                    with contextlib.suppress(ValueError):
                        self.arm.move_to(here, self.max_speed_m_s)
                self.stats.stops += 1
            else:
                raise ValueError(parts[0])
        except (ValueError, IndexError):
            self.stats.bad_lines += 1
