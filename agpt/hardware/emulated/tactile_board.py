"""An emulated tactile board: frames streamed on a pseudo-terminal from any TactileSensor.

Two ways to clock it:

* **its own clock** (``source`` given): at ``rate_hz`` the board takes ``source.latest()``,
  stamps it with its own sequence number and microsecond clock (as the real board's firmware
  does -- the host sees gaps in *board* sequence numbers when frames are lost on the link),
  encodes it (:func:`agpt.hardware.tactile.encode_frame`) and writes it, through the fault
  injector if one is given. The schedule is absolute (tick k at ``t0 + k / rate_hz``), so the
  average rate stays exact under scheduling jitter; ticks missed by more than one period are
  skipped, not bunched. The source's frames are resampled on that clock: a frame may be sent
  twice or not at all when the two clocks slip.
* **clocked by the sampler** (``source=None``): whoever samples the pads calls :meth:`push`
  with each frame as it is sampled (the simulator rig, from the physics' own frame clock); the
  board's thread sends every pushed frame once, in order, at once -- what the real board's
  firmware does with its ADC's frames. ``t_us`` is then the sampler's clock.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass
from typing import Any

import numpy.typing as npt

from agpt.hardware.base import TactileSensor
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.pty import PtyDevice
from agpt.hardware.tactile import DEFAULT_FORMAT, FrameFormat, encode_frame


@dataclass(slots=True)
class BoardStats:
    frames_sent: int = 0  # frames handed to the link (after fault injection, if not silenced)
    frames_silenced: int = 0  # frames swallowed by the fault injector
    ticks_skipped: int = 0  # schedule ticks lost to host scheduling delays
    source_empty: int = 0  # ticks where the source had no frame yet
    frames_pushed: int = 0  # frames handed in by push() (clocked by the sampler)


class TactileBoardEmulator(PtyDevice):
    """Streams frames on a pty; ``path`` is what the driver opens. ``source=None``: the frames
    come from :meth:`push` (see the module docstring)."""

    thread_name = "tactile-board"

    def __init__(
        self,
        source: TactileSensor | None,
        *,
        rate_hz: float = 160.0,
        fmt: FrameFormat = DEFAULT_FORMAT,
        injector: FaultInjector | None = None,
        first_seq: int = 0,
    ) -> None:
        self.source = source
        self.rate_hz = rate_hz
        self.fmt = fmt
        self.injector = injector
        self.stats = BoardStats()
        self.seq = first_seq & 0xFFFF  # next sequence number to send
        super().__init__()
        self._t0 = time.monotonic()
        self._pushed: queue.SimpleQueue[tuple[npt.NDArray[Any], int] | None] = queue.SimpleQueue()

    def push(self, counts: npt.NDArray[Any], t_us: int | None = None) -> None:
        """A frame as it is sampled (``source=None`` only): sent once, as soon as the board's
        thread runs. ``counts`` is kept (pass a copy); ``t_us``: the sampler's clock (default:
        the board's). Non-blocking, safe from any thread (under the simulator's lock too)."""
        if self.source is not None:
            raise RuntimeError("push() is for a board clocked by its sampler (source=None)")
        if t_us is None:
            t_us = int((time.monotonic() - self._t0) * 1e6)
        self.stats.frames_pushed += 1
        self._pushed.put((counts, int(t_us)))

    def _wake(self) -> None:
        self._pushed.put(None)  # wakes a thread waiting for a pushed frame

    @property
    def bytes_dropped(self) -> int:
        """Bytes lost because nobody read the port (the pty buffer was full)."""
        return self._pty.bytes_dropped

    def _run(self) -> None:
        if self.source is None:
            self._run_pushed()
            return
        period = 1.0 / self.rate_hz
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            t_next = t0 + k * period
            wait = t_next - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                return
            late = time.monotonic() - t_next
            if late > period:
                skipped = int(late / period)
                self.stats.ticks_skipped += skipped
                k += skipped
            k += 1
            if self._port_request is not None:
                self._apply_port_request()
            self._tick()

    def _run_pushed(self) -> None:
        while not self._stop.is_set():
            try:
                item = self._pushed.get(timeout=0.05)
            except queue.Empty:
                item = None
            if self._port_request is not None:
                self._apply_port_request()
            if item is not None and not self._stop.is_set():
                self._send(*item)

    def _tick(self) -> None:
        assert self.source is not None
        frame = self.source.latest()
        if frame is None:
            self.stats.source_empty += 1
            return
        self._send(frame.counts, int((time.monotonic() - self._t0) * 1e6))

    def _send(self, counts: npt.NDArray[Any], t_us: int) -> None:
        data = encode_frame(self.seq, t_us & 0xFFFFFFFF, counts, self.fmt)
        self.seq = (self.seq + 1) & 0xFFFF
        if self.injector is not None:
            out = self.injector.process(data)
            if out is None:
                self.stats.frames_silenced += 1
                return
            delay_s, data = out
            if delay_s > 0 and self._stop.wait(delay_s):
                return
        self._pty.write(data)
        self.stats.frames_sent += 1
