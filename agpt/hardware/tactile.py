"""Tactile board driver: frame format, a pure stream parser, a reader thread and calibration.

Frame (DESIGN §3, configurable through :class:`FrameFormat`)::

    AA 55 | ver 0x01 | len 70 | seq u16 LE | t_us u32 LE | 32 x u16 LE | CRC16 LE
              '------------------ CRC-16/CCITT-FALSE over these ------------------'

76 bytes at the defaults. CRC-16/CCITT-FALSE is polynomial 0x1021, init 0xFFFF, no reflection, no
final xor -- exactly what :func:`binascii.crc_hqx` computes with ``value=0xFFFF``, so the check runs
in C (about 0.2 µs per frame) rather than a Python table loop.

:class:`FrameParser` is pure (bytes in, frames out, no I/O, no clock unless given one) and its
output does not depend on how the stream is cut into ``feed`` calls. :class:`SerialTactileSensor`
wraps it in a daemon reader thread behind the :class:`~agpt.hardware.base.TactileSensor` contract.
"""

from __future__ import annotations

import binascii
import collections
import contextlib
import struct
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from agpt.hardware.base import ADC_MAX_COUNTS, N_TAXELS, TactileFrame, TactileSensor
from agpt.hardware.errors import DeviceDisconnected, DeviceTimeout, HardwareError

# --------------------------------------------------------------------------------------------
# Format and CRC
# --------------------------------------------------------------------------------------------


def crc16_ccitt_false(data: bytes | bytearray | memoryview, init: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0). Check: 0x29B1."""
    return binascii.crc_hqx(data, init)


@dataclass(frozen=True, slots=True)
class FrameFormat:
    """Layout of one tactile frame. The defaults are our board's format (DESIGN §3)."""

    header: bytes = b"\xaa\x55"
    version: int = 0x01
    n_taxels: int = N_TAXELS
    crc_init: int = 0xFFFF

    def __post_init__(self) -> None:
        if not self.header:
            raise ValueError("FrameFormat.header must not be empty")
        if not 0 <= self.version <= 0xFF:
            raise ValueError("FrameFormat.version must fit in one byte")
        if not 0 < self.payload_len <= 0xFF:
            raise ValueError(f"{self.n_taxels} taxels do not fit a one-byte length field")

    @property
    def payload_len(self) -> int:
        """Value of the ``len`` byte: seq (2) + t_us (4) + counts (2 per taxel)."""
        return 6 + 2 * self.n_taxels

    @property
    def frame_len(self) -> int:
        """Whole frame in bytes: header, ver, len, payload, CRC."""
        return len(self.header) + 2 + self.payload_len + 2

    @property
    def min_baudrate(self) -> int:
        """Lowest 8N1 baud rate that carries this frame at 160 Hz (10 bits per byte)."""
        return self.frame_len * 10 * 160


DEFAULT_FORMAT = FrameFormat()


def encode_frame(
    seq: int,
    t_us: int,
    counts: Sequence[int] | npt.NDArray[Any],
    fmt: FrameFormat = DEFAULT_FORMAT,
) -> bytes:
    """One frame as the board sends it (for the emulated board and the tests)."""
    values = np.asarray(counts)
    if values.shape != (fmt.n_taxels,):
        raise ValueError(f"counts has shape {values.shape}, expected ({fmt.n_taxels},)")
    if values.min(initial=0) < 0 or values.max(initial=0) > 0xFFFF:
        raise ValueError("counts must fit in u16")
    body = (
        bytes((fmt.version, fmt.payload_len))
        + struct.pack("<HI", seq & 0xFFFF, t_us & 0xFFFFFFFF)
        + values.astype("<u2").tobytes()
    )
    return fmt.header + body + struct.pack("<H", crc16_ccitt_false(body, fmt.crc_init))


# --------------------------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------------------------


@dataclass(slots=True)
class ParserStats:
    """Link statistics of one :class:`FrameParser` (all counts since construction or reset)."""

    frames: int = 0  # frames decoded (header, version, length and CRC all good)
    crc_errors: int = 0  # candidates with a good header/version/length whose CRC failed
    header_rejects: int = 0  # header bytes followed by a wrong version or length byte
    resyncs: int = 0  # times the parser lost sync: maximal runs of discarded bytes
    seq_gaps: int = 0  # decoded frames whose seq is not the previous seq + 1 (mod 2^16)
    frames_lost: int = 0  # sum over the forward gaps (< 2^15) of the seq values skipped
    bytes_in: int = 0  # bytes fed
    bytes_discarded: int = 0  # bytes dropped outside decoded frames
    bytes_pending: int = 0  # bytes held back, waiting for the rest of a possible frame

    def copy(self) -> ParserStats:
        return replace(self)


class FrameParser:
    """Incremental parser for the tactile frame stream.

    Resynchronisation is byte by byte: on a wrong version/length byte or a CRC failure only the
    first header byte is dropped and the search restarts one byte later, so a false header inside
    garbage can never swallow an intact frame that starts within its 76-byte window. A decision is
    taken only when every byte it depends on has arrived, which makes the output independent of
    how the stream is split into ``feed`` calls.

    Invariant: ``bytes_in == frames * frame_len + bytes_discarded + bytes_pending``.
    """

    def __init__(
        self,
        fmt: FrameFormat = DEFAULT_FORMAT,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.fmt = fmt
        self.stats = ParserStats()
        self._clock = clock
        self._buf = bytearray()
        self._last_seq: int | None = None
        # Start "in sync" so that leading garbage (opening the port mid-stream) is one resync.
        self._in_sync = True
        # Precomputed layout, so that feed() does no attribute chasing per frame.
        self._header = fmt.header
        self._hlen = len(fmt.header)
        self._ver_len = bytes((fmt.version, fmt.payload_len))
        self._flen = fmt.frame_len
        self._crc_init = fmt.crc_init
        self._meta = struct.Struct("<HI")
        self._counts_dtype = np.dtype("<u2")
        self._n_taxels = fmt.n_taxels

    def reset(self) -> None:
        """Forget buffered bytes, sequence history and statistics."""
        self.stats = ParserStats()
        self._buf.clear()
        self._last_seq = None
        self._in_sync = True

    def _discard(self, n: int) -> None:
        if n <= 0:
            return
        self.stats.bytes_discarded += n
        if self._in_sync:
            self.stats.resyncs += 1
            self._in_sync = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[TactileFrame]:
        """Append ``data`` to the stream; return the frames it completed, oldest first."""
        stats = self.stats
        stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        header, hlen, ver_len, flen = self._header, self._hlen, self._ver_len, self._flen
        n = len(buf)
        pos = 0
        frames: list[TactileFrame] = []
        t_s = self._clock() if self._clock is not None else 0.0
        while True:
            i = buf.find(header, pos)
            if i < 0:
                # No header: keep only a tail that could be the start of one.
                keep = 0
                for k in range(min(hlen - 1, n - pos), 0, -1):
                    if buf[n - k :] == header[:k]:
                        keep = k
                        break
                self._discard(n - keep - pos)
                pos = n - keep
                break
            self._discard(i - pos)
            pos = i
            if n - i < hlen + 2:
                break  # version/length bytes not here yet
            if buf[i + hlen : i + hlen + 2] != ver_len:
                stats.header_rejects += 1
                self._discard(1)
                pos = i + 1
                continue
            if n - i < flen:
                break  # wait for the rest of the frame
            body_end = i + flen - 2
            crc = buf[body_end] | (buf[body_end + 1] << 8)
            if binascii.crc_hqx(memoryview(buf)[i + hlen : body_end], self._crc_init) != crc:
                stats.crc_errors += 1
                self._discard(1)
                pos = i + 1
                continue
            seq, t_us = self._meta.unpack_from(buf, i + hlen + 2)
            counts = np.frombuffer(
                buf, dtype=self._counts_dtype, count=self._n_taxels, offset=i + hlen + 8
            ).astype(np.uint16)  # astype copies: the frame must not alias the buffer
            frames.append(TactileFrame(seq=seq, t_us=t_us, counts=counts, t_s=t_s))
            if self._last_seq is not None:
                skipped = (seq - self._last_seq - 1) & 0xFFFF
                if skipped:
                    stats.seq_gaps += 1
                    # A jump of half the range or more is a restart or reordering, not loss.
                    if skipped < 0x8000:
                        stats.frames_lost += skipped
            self._last_seq = seq
            stats.frames += 1
            self._in_sync = True
            pos = i + flen
        # Compact once per feed (not per frame) so that a large feed stays linear in its size.
        if pos:
            del buf[:pos]
        stats.bytes_pending = len(buf)
        return frames


# --------------------------------------------------------------------------------------------
# Calibration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Calibration:
    """Per-taxel zero offset and gain: ``value = (counts - offset_counts) * gain``.

    Taken at start-up with the pads unloaded (:meth:`fit`). The offset is the unloaded mean. The
    gain equalises the taxels' remaining headroom ``full_scale_counts - offset``: each taxel is
    scaled by ``min(headroom) / headroom`` so that every taxel reaches the same calibrated value
    (the smallest headroom) when its ADC rails, instead of high-idling taxels saturating early at
    lower values. Unloaded frames cannot measure sensitivity; pass ``gain`` to :meth:`fit` to use
    a measured per-taxel sensitivity (e.g. from a weight calibration) instead.
    """

    offset_counts: npt.NDArray[np.float64]  # (n_taxels,)
    gain: npt.NDArray[np.float64]  # (n_taxels,), dimensionless
    noise_counts: npt.NDArray[np.float64]  # (n_taxels,) unloaded standard deviation
    n_frames: int = 0

    @classmethod
    def identity(cls, n_taxels: int = N_TAXELS) -> Calibration:
        """No offset, unit gain."""
        zeros = np.zeros(n_taxels)
        return cls(offset_counts=zeros, gain=np.ones(n_taxels), noise_counts=zeros.copy())

    @classmethod
    def fit(
        cls,
        frames: Iterable[TactileFrame] | npt.NDArray[np.integer[Any]],
        *,
        full_scale_counts: int = ADC_MAX_COUNTS,
        gain: npt.NDArray[np.float64] | None = None,
        max_noise_counts: float = 50.0,
        min_frames: int = 8,
    ) -> Calibration:
        """Fit from unloaded frames (or an (N, n_taxels) array of counts).

        Raises ValueError when there are fewer than ``min_frames`` frames, when a taxel's noise
        exceeds ``max_noise_counts`` (the pads were probably touched during the calibration), or
        when a taxel idles at the rail (no headroom: broken or pre-loaded taxel).
        """
        if isinstance(frames, np.ndarray):
            data = np.asarray(frames, dtype=np.float64)
        else:
            data = np.array([f.counts for f in frames], dtype=np.float64)
        if data.ndim != 2 or data.shape[0] < min_frames:
            raise ValueError(f"calibration needs at least {min_frames} frames, got {data.shape}")
        offset = data.mean(axis=0)
        noise = data.std(axis=0)
        noisy = np.flatnonzero(noise > max_noise_counts)
        if noisy.size:
            raise ValueError(
                f"taxels {noisy.tolist()} vary by more than {max_noise_counts} counts while "
                "unloaded: keep the pads free during calibration"
            )
        headroom = full_scale_counts - offset
        railed = np.flatnonzero(headroom < 0.05 * full_scale_counts)
        if railed.size:
            raise ValueError(f"taxels {railed.tolist()} idle at the ADC rail")
        if gain is None:
            gain_arr = headroom.min() / headroom
        else:
            gain_arr = np.asarray(gain, dtype=np.float64)
            if gain_arr.shape != offset.shape:
                raise ValueError(f"gain has shape {gain_arr.shape}, expected {offset.shape}")
        return cls(offset_counts=offset, gain=gain_arr, noise_counts=noise, n_frames=data.shape[0])

    def apply(
        self,
        counts: npt.NDArray[np.integer[Any]] | npt.NDArray[np.floating[Any]],
        out: npt.NDArray[np.float64] | None = None,
        clip_negative: bool = True,
    ) -> npt.NDArray[np.float64]:
        """Calibrated values for raw counts (any leading shape); writes into ``out`` when given.

        ``clip_negative`` clamps the unloaded noise below the offset to zero, so that a pad at
        rest reads 0 rather than small negative pressures.
        """
        if out is None:
            out = np.empty(np.shape(counts), dtype=np.float64)
        np.subtract(counts, self.offset_counts, out=out)
        np.multiply(out, self.gain, out=out)
        if clip_negative:
            np.maximum(out, 0.0, out=out)
        return out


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
        if isinstance(self._port_arg, str):
            return self._port_arg
        name = getattr(self._port_arg, "port", None)
        return name if isinstance(name, str) else f"<{type(self._port_arg).__name__}>"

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
