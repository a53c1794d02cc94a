"""The tactile board's frame: its format, an encoder, and a pure stream parser.

Frame (docs/hardware.md#tactile-board-agpthardwaretactile, configurable through
:class:`FrameFormat`)::

    AA 55 | ver 0x01 | len 70 | seq u16 LE | t_us u32 LE | 32 x u16 LE | CRC16 LE
              '------------------ CRC-16/CCITT-FALSE over these ------------------'

76 bytes at the defaults. CRC-16/CCITT-FALSE is polynomial 0x1021, init 0xFFFF, no reflection, no
final xor -- exactly what :func:`binascii.crc_hqx` computes with ``value=0xFFFF``, so the check runs
in C (about 0.2 µs per frame) rather than a Python table loop.

:class:`FrameParser` is pure (bytes in, frames out, no I/O, no clock unless given one) and its
output does not depend on how the stream is cut into ``feed`` calls.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.hardware.base import N_TAXELS, TactileFrame

# --------------------------------------------------------------------------------------------
# Format and CRC
# --------------------------------------------------------------------------------------------


def crc16_ccitt_false(data: bytes | bytearray | memoryview, init: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0). Check: 0x29B1."""
    return binascii.crc_hqx(data, init)


@dataclass(frozen=True, slots=True)
class FrameFormat:
    """Layout of one tactile frame. The defaults are our board's format (docs/hardware.md)."""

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
