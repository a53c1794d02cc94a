"""The simulated tactile board: the two pads' frames at 160 Hz, delivered after the wire latency.

The world samples the skin once per frame and hands the frame in through :meth:`SimTactile.deliver`;
a controller reads it through the :class:`agpt.hardware.base.TactileSensor` interface once the
simulation clock has passed its receive time.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from agpt.hardware.base import TactileFrame, TactileSensor
from agpt.hardware.errors import HardwareError
from agpt.sim.host import SimHost


@dataclass(frozen=True, slots=True)
class TactileConfig:
    rate_hz: float = 160.0
    # A 76-byte frame at 230400 baud 8N1 takes 3.3 ms on the wire.
    transport_latency_s: float = 0.0033
    buffer_frames: int = 4096


class SimTactile(TactileSensor):
    """The two pads' board stream: frames at 160 Hz, delivered after the wire latency."""

    def __init__(self, world: SimHost, config: TactileConfig) -> None:
        self.rate_hz = config.rate_hz
        self.config = config
        self._w = world
        self._frames: deque[TactileFrame] = deque(maxlen=config.buffer_frames)
        self._drained = 0  # frames already handed out by drain()
        self._pushed = 0
        self._connected = False

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def deliver(self, frame: TactileFrame) -> None:
        """Queue a sampled frame (stamped with its receive time ``t_s``); the world calls this."""
        if self._connected:
            self._frames.append(frame)
            self._pushed += 1

    def _available(self) -> int:
        """Frames (counted from the start) whose receive time has passed."""
        now = self._w.t_s + 1e-12
        n = self._pushed
        for f in reversed(self._frames):
            if f.t_s <= now:
                break
            n -= 1
        return n

    def latest(self) -> TactileFrame | None:
        if not self._connected:
            raise HardwareError("SimTactile is not connected: call connect() first")
        n = self._available()
        if n == 0:
            return None
        return self._frames[len(self._frames) - (self._pushed - n) - 1]

    def drain(self) -> list[TactileFrame]:
        if not self._connected:
            raise HardwareError("SimTactile is not connected: call connect() first")
        n = self._available()
        first = max(self._drained, self._pushed - len(self._frames))
        base = self._pushed - len(self._frames)
        out = [self._frames[i - base] for i in range(first, n)]
        self._drained = n
        return out
