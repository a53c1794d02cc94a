"""The EG2-4B1's framed serial protocol: frames, sums, and reading one reply against a deadline.

Written once, used by the driver (:mod:`agpt.hardware.eg2_4b`), the emulated device
(:mod:`agpt.hardware.emulated.eg2_4b_slave`) and the port probe::

    request  EB 90 | id | len | cmd | data... | sum
    reply    EE 16 | id | len | cmd | data... | sum

``len`` = 1 + the number of data bytes (it counts ``cmd``), ``sum`` = (sum of the bytes from
``id`` through the last data byte) & 0xFF, multi-byte values u16 little-endian. (After the public
EG2-4B1 driver; docs/hardware.md lists what was confirmed there and what is inferred.)

* :func:`encode` / :func:`decode`: one whole frame to and from bytes; ``decode`` is strict (header,
  length, sum) and raises :class:`~agpt.hardware.errors.FramingError`.
* :class:`FrameScanner`: frames out of a byte stream with foreign bytes in it; resynchronises
  byte by byte (the emulated device reads requests with it).
* :func:`read_reply`: the host side. Reads exactly one reply from a serial-like port before an
  absolute deadline, checks header, id, command, length and sum, and raises ``DeviceTimeout`` when
  nothing arrived and ``FramingError`` for anything else that is not the expected reply -- a
  truncated reply ends at the deadline as a ``FramingError``, never as a state.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from agpt.hardware.errors import DeviceTimeout, FramingError

REQUEST_HEADER = b"\xeb\x90"
REPLY_HEADER = b"\xee\x16"
#: Header (2) + id + len + sum: the bytes of a frame around ``cmd`` and the data.
OVERHEAD = 5
#: ``len`` is one byte and counts ``cmd``: at most 254 data bytes.
MAX_DATA = 254


def checksum(body: bytes | bytearray) -> int:
    """The frame sum over ``id | len | cmd | data``."""
    return sum(body) & 0xFF


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame (request or reply)."""

    header: bytes
    device_id: int
    cmd: int
    data: bytes = b""

    def u16(self, offset: int) -> int:
        """The little-endian u16 at byte ``offset`` of the data (FramingError when short)."""
        if offset + 2 > len(self.data):
            raise FramingError(
                f"reply to 0x{self.cmd:02x} has {len(self.data)} data bytes, no u16 at {offset}"
            )
        return int(struct.unpack_from("<H", self.data, offset)[0])

    def u8(self, index: int) -> int:
        if index >= len(self.data):
            raise FramingError(
                f"reply to 0x{self.cmd:02x} has {len(self.data)} data bytes, no byte #{index}"
            )
        return self.data[index]


def u16le(*values: int) -> bytes:
    """Data bytes for u16 values (each must fit 0..65535)."""
    for v in values:
        if not 0 <= v <= 0xFFFF:
            raise ValueError(f"{v} does not fit a u16")
    return struct.pack(f"<{len(values)}H", *values)


def encode(header: bytes, device_id: int, cmd: int, data: bytes = b"") -> bytes:
    """One frame: ``header | id | len | cmd | data | sum``."""
    if len(header) != 2:
        raise ValueError("the header is two bytes")
    if not 0 <= device_id <= 0xFF or not 0 <= cmd <= 0xFF:
        raise ValueError("id and cmd are bytes")
    if len(data) > MAX_DATA:
        raise ValueError(f"at most {MAX_DATA} data bytes")
    body = bytes((device_id, 1 + len(data), cmd)) + bytes(data)
    return header + body + bytes((checksum(body),))


def encode_request(device_id: int, cmd: int, data: bytes = b"") -> bytes:
    return encode(REQUEST_HEADER, device_id, cmd, data)


def encode_reply(device_id: int, cmd: int, data: bytes = b"") -> bytes:
    return encode(REPLY_HEADER, device_id, cmd, data)


def frame_length(prefix: bytes | bytearray) -> int | None:
    """Whole frame length from its first 4 bytes (None while fewer have arrived)."""
    if len(prefix) < 4:
        return None
    return OVERHEAD + prefix[3]


def decode(raw: bytes | bytearray, header: bytes = REPLY_HEADER) -> Frame:
    """One whole frame, strictly: header, length byte, sum. FramingError otherwise."""
    raw = bytes(raw)
    if raw[:2] != header:
        raise FramingError(f"bad header {raw[:2].hex(' ')} (expected {header.hex(' ')})")
    if len(raw) < OVERHEAD + 1:
        raise FramingError(f"frame of {len(raw)} bytes is shorter than {OVERHEAD + 1}")
    length = raw[3]
    if length < 1:
        raise FramingError("length byte 0 (it counts the command byte)")
    expected = OVERHEAD + length
    if len(raw) != expected:
        raise FramingError(f"frame of {len(raw)} bytes, its length byte says {expected}")
    body = raw[2:-1]
    if checksum(body) != raw[-1]:
        raise FramingError(f"bad sum 0x{raw[-1]:02x} (computed 0x{checksum(body):02x})")
    return Frame(header, raw[2], raw[4], raw[5:-1])


@dataclass(slots=True)
class ScanStats:
    frames: int = 0
    sum_errors: int = 0
    bytes_in: int = 0
    bytes_discarded: int = 0


@dataclass(slots=True)
class FrameScanner:
    """Frames with ``header`` out of a byte stream; foreign bytes are skipped one at a time, a
    candidate with a bad sum is dropped by its first byte only (a real frame may start inside)."""

    header: bytes = REQUEST_HEADER
    stats: ScanStats = field(default_factory=ScanStats)
    _buf: bytearray = field(default_factory=bytearray)

    @property
    def pending(self) -> int:
        return len(self._buf)

    def clear(self) -> None:
        self.stats.bytes_discarded += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[Frame]:
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            start = buf.find(self.header)
            if start < 0:
                # Keep a last byte that may be the first half of a header.
                keep = 1 if buf[-1:] == self.header[:1] else 0
                self.stats.bytes_discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            if start:
                self.stats.bytes_discarded += start
                del buf[:start]
            need = frame_length(buf)
            if need is None or need < OVERHEAD + 1 or len(buf) < need:
                if need is not None and need < OVERHEAD + 1:  # length byte 0: not a frame
                    self.stats.bytes_discarded += 1
                    del buf[:1]
                    continue
                return out
            try:
                frame = decode(buf[:need], self.header)
            except FramingError:
                self.stats.sum_errors += 1
                self.stats.bytes_discarded += 1
                del buf[:1]
                continue
            del buf[:need]
            self.stats.frames += 1
            out.append(frame)


def read_reply(
    port: Any,
    deadline: float,
    device_id: int,
    cmd: int,
    data_len: int | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> Frame:
    """Read one reply from ``port`` (pyserial-like: ``timeout`` attribute, ``read(n)``) before the
    absolute ``deadline`` on ``clock``, and check it is the reply to ``cmd`` from ``device_id``
    (with ``data_len`` data bytes, when given).

    DeviceTimeout when no byte arrived at all; FramingError for a wrong header (at once, without
    waiting for the rest), a truncated reply (at the deadline), a bad sum, a wrong id, command or
    length. The bytes read are in the error message.
    """
    buf = bytearray()
    need = 2
    while len(buf) < need:
        remaining = deadline - clock()
        if remaining <= 0:
            break
        port.timeout = remaining
        chunk = port.read(need - len(buf))
        if not chunk:
            continue  # the timeout ran out (or a spurious wake-up): check the deadline again
        buf += chunk
        if len(buf) >= 2 and bytes(buf[:2]) != REPLY_HEADER:
            raise FramingError(f"bad reply header {bytes(buf[:2]).hex(' ')} from id {device_id}")
        if len(buf) >= 4:
            need = frame_length(buf) or need
            if need < OVERHEAD + 1:
                raise FramingError(f"reply length byte 0 from id {device_id}")
        elif len(buf) >= 2:
            need = 4
    if not buf:
        raise DeviceTimeout(f"no reply from id {device_id} to 0x{cmd:02x}")
    if len(buf) < need or len(buf) < 4:
        raise FramingError(
            f"truncated reply from id {device_id} to 0x{cmd:02x}: {len(buf)} of "
            f"{need if len(buf) >= 4 else '?'} bytes ({bytes(buf).hex(' ')})"
        )
    frame = decode(buf)
    if frame.device_id != device_id:
        raise FramingError(f"reply from id {frame.device_id}, expected {device_id}")
    if frame.cmd != cmd:
        raise FramingError(f"reply to 0x{frame.cmd:02x} from id {device_id}, expected 0x{cmd:02x}")
    if data_len is not None and len(frame.data) != data_len:
        raise FramingError(
            f"reply to 0x{cmd:02x} from id {device_id} has {len(frame.data)} data bytes, "
            f"expected {data_len}"
        )
    return frame
