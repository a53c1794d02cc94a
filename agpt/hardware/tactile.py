"""Tactile board driver: a reader thread behind the :class:`~agpt.hardware.base.TactileSensor`
contract.

:class:`SerialTactileSensor` wraps the pure :class:`~agpt.hardware.tactile_frame.FrameParser` in a
daemon reader thread. The frame format, its encoder and the parser are in
:mod:`agpt.hardware.tactile_frame`; the calibration in :mod:`agpt.hardware.tactile_calibration`.
Both are re-exported here.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from agpt.hardware.base import TactileFrame, TactileSensor
from agpt.hardware.errors import DeviceDisconnected, DeviceTimeout, HardwareError, port_label
from agpt.hardware.tactile_calibration import Calibration
from agpt.hardware.tactile_frame import (
    DEFAULT_FORMAT,
    FrameFormat,
    FrameParser,
    ParserStats,
    crc16_ccitt_false,
    encode_frame,
)

__all__ = [
    "DEFAULT_FORMAT",
    "Calibration",
    "FrameFormat",
    "FrameParser",
    "ParserStats",
    "SerialLike",
    "SerialTactileSensor",
    "TactileLinkStats",
    "crc16_ccitt_false",
    "encode_frame",
    "open_serial",
]

# --------------------------------------------------------------------------------------------
# Reader thread
# --------------------------------------------------------------------------------------------


class SerialLike(Protocol):
    """The part of ``serial.Serial`` that the drivers use."""

    timeout: float | None

    def read(self, size: int = ...) -> bytes: ...
    def write(self, data: bytes, /) -> int | None: ...
    def close(self) -> None: ...
    @property
    def is_open(self) -> bool: ...


@dataclass(slots=True)
class TactileLinkStats:
    """Reader statistics: the parser's counts plus what the thread saw."""

    parser: ParserStats = field(default_factory=ParserStats)
    reads: int = 0  # read() calls that returned data
    read_errors: int = 0  # OSError / SerialException while reading (3 in a row: disconnected)
    frames_overflowed: int = 0  # frames dropped because drain() was not called often enough
    last_frame_t_s: float = float("nan")  # host time of the newest frame
    running: bool = False


def open_serial(port: str, baudrate: int, timeout_s: float, write_timeout_s: float) -> Any:
    """Open ``port`` with pyserial in 8N1 raw mode, as typed errors."""
    import serial  # local import: the parser and calibration need no pyserial

    try:
        return serial.Serial(
            port=port,
            baudrate=baudrate,
            bytesize=8,
            parity="N",
            stopbits=1,
            timeout=timeout_s,
            write_timeout=write_timeout_s,
        )
    except (serial.SerialException, OSError, ValueError) as exc:
        raise HardwareError(f"cannot open serial port {port!r}: {exc}") from exc


class SerialTactileSensor(TactileSensor):
    """The tactile board over a serial port, read by a daemon thread.

    ``latest()`` returns the newest frame without blocking (for the control loop); ``drain()``
    returns every frame since the previous call (for the recorder), from a bounded queue so that
    memory stays bounded if nobody drains -- overflow is counted, never silent.
    """

    def __init__(
        self,
        port: str | SerialLike,
        baudrate: int = 921600,
        fmt: FrameFormat = DEFAULT_FORMAT,
        *,
        read_timeout_s: float = 0.02,
        queue_frames: int = 4096,
        calibration: Calibration | None = None,
        clock: Callable[[], float] = time.monotonic,
        rate_hz: float = 160.0,
    ) -> None:
        if isinstance(port, str) and baudrate < fmt.min_baudrate:
            raise ValueError(f"baudrate {baudrate} below {fmt.min_baudrate} needed at 160 Hz")
        self._port_arg = port
        self.baudrate = baudrate
        self.fmt = fmt
        self.n_taxels = fmt.n_taxels
        self.rate_hz = rate_hz
        self.read_timeout_s = read_timeout_s
        self.calibration = calibration
        self._clock = clock
        self._parser = FrameParser(fmt, clock=clock)
        self._queue: collections.deque[TactileFrame] = collections.deque(maxlen=queue_frames)
        self._lock = threading.Lock()
        self._latest: TactileFrame | None = None
        self._stats = TactileLinkStats()
        self._serial: Any = None
        self._owns_serial = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._new_frame = threading.Condition(self._lock)
        # Lists that wait_for_frames() is filling; the thread appends every new frame to each.
        self._collectors: list[list[TactileFrame]] = []
        #: Consecutive failed reads after which the port counts as gone.
        self.disconnect_after_errors = 3
        #: Set by the reader thread when the port failed at the OS level (it then stops).
        self.error: DeviceDisconnected | None = None

    # -- lifecycle --

    def connect(self) -> None:
        if self._thread is not None:
            return
        if isinstance(self._port_arg, str):
            self._serial = open_serial(self._port_arg, self.baudrate, self.read_timeout_s, 0.1)
            self._owns_serial = True
        else:
            self._serial = self._port_arg
            self._serial.timeout = self.read_timeout_s
            self._owns_serial = False
        # Bytes queued before we opened belong to no frame we can time-stamp: drop them.
        reset = getattr(self._serial, "reset_input_buffer", None)
        if reset is not None:
            try:
                reset()
            except Exception as exc:  # termios.error is not an OSError
                if self._owns_serial:
                    with contextlib.suppress(Exception):
                        self._serial.close()
                self._serial = None
                raise HardwareError(f"tactile port {self.port_name} failed: {exc}") from exc
        self.error = None
        self._stop.clear()
        self._stats.running = True
        self._thread = threading.Thread(target=self._run, name="tactile-reader", daemon=True)
        self._thread.start()

    def disconnect(self) -> None:
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            # The thread wakes at least every read_timeout_s; the join bound is a safety net.
            thread.join(timeout=max(1.0, 10 * self.read_timeout_s))
        if self._serial is not None and self._owns_serial:
            with contextlib.suppress(Exception):  # OSError, SerialException, termios.error
                self._serial.close()
        self._serial = None
        self._stats.running = False

    def __enter__(self) -> SerialTactileSensor:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def _run(self) -> None:
        ser = self._serial
        # Read what is there, or wait for one byte up to the timeout; chunks of a few frames keep
        # the per-call overhead low without delaying the newest frame.
        chunk = 4 * self.fmt.frame_len
        errors = 0  # consecutive failed reads
        while not self._stop.is_set():
            try:
                if not ser.is_open:
                    raise ValueError("the port was closed")
                waiting = getattr(ser, "in_waiting", 0)
                data = ser.read(min(max(int(waiting), 1), chunk))
            except Exception as exc:
                self._stats.read_errors += 1
                errors += 1
                # One failed read may be a glitch; the same failure again is a port that is gone
                # (a pulled adapter fails every read at once with EIO).
                if errors >= self.disconnect_after_errors or not getattr(ser, "is_open", True):
                    self._disconnected(exc)
                    return
                self._stop.wait(self.read_timeout_s)
                continue
            errors = 0
            if not data:
                continue
            frames = self._parser.feed(data)
            with self._lock:
                self._stats.reads += 1
                self._stats.parser = self._parser.stats.copy()
                if frames:
                    room = self._queue.maxlen or 0
                    overflow = len(self._queue) + len(frames) - room
                    if overflow > 0:
                        self._stats.frames_overflowed += overflow
                    self._queue.extend(frames)
                    self._latest = frames[-1]
                    self._stats.last_frame_t_s = frames[-1].t_s
                    for collector in self._collectors:
                        collector.extend(frames)
                    self._new_frame.notify_all()

    def _disconnected(self, exc: BaseException) -> None:
        detail = f"{type(exc).__module__}.{type(exc).__name__}: {exc}".removeprefix("builtins.")
        self.error = DeviceDisconnected(
            f"tactile port {self.port_name} failed ({detail})", self.port_name, "tactile"
        )
        with self._lock:
            self._stats.running = False
            self._new_frame.notify_all()

    @property
    def port_name(self) -> str:
        """The port as a user named it (the path, or the serial object's own name)."""
        return port_label(self._port_arg)

    # -- data --

    def latest(self) -> TactileFrame | None:
        """The newest frame (a reference read is atomic; no lock on the control-loop path).
        Raises DeviceDisconnected once the reader thread has seen the port go."""
        if self.error is not None:
            raise self.error
        return self._latest

    def drain(self) -> list[TactileFrame]:
        with self._lock:
            frames = list(self._queue)
            self._queue.clear()
        return frames

    def wait_for_frames(self, n: int, timeout_s: float) -> list[TactileFrame]:
        """Block until ``n`` frames newer than the call arrived; DeviceTimeout after ``timeout_s``.

        The frames also stay in the ``drain()`` queue (the recorder loses nothing). For start-up
        (calibration, probing), never for the control loop.
        """
        deadline = time.monotonic() + timeout_s
        collected: list[TactileFrame] = []
        with self._lock:
            self._collectors.append(collected)
            try:
                while len(collected) < n:
                    if self.error is not None:
                        raise self.error
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or self._thread is None:
                        raise DeviceTimeout(
                            f"{len(collected)}/{n} tactile frames within {timeout_s:.3f} s"
                        )
                    self._new_frame.wait(remaining)
            finally:
                self._collectors.remove(collected)
        return collected[:n]

    def calibrate(
        self, n_frames: int = 160, timeout_s: float = 3.0, **fit_kwargs: Any
    ) -> Calibration:
        """Take a calibration from ``n_frames`` unloaded frames and keep it (``.calibration``)."""
        frames = self.wait_for_frames(n_frames, timeout_s)
        self.calibration = Calibration.fit(frames, **fit_kwargs)
        return self.calibration

    def link_stats(self) -> TactileLinkStats:
        """A consistent snapshot of the link statistics."""
        with self._lock:
            snap = replace(self._stats, parser=self._stats.parser.copy())
        return snap
