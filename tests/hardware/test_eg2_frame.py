"""The EG2-4B1 frame format (agpt.hardware.eg2_frame), property-tested against a reference
implementation written here from the protocol description, not from the module under test."""

from __future__ import annotations

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from agpt.hardware.eg2_frame import (
    REPLY_HEADER,
    REQUEST_HEADER,
    Frame,
    FrameScanner,
    checksum,
    decode,
    encode,
    encode_reply,
    encode_request,
    read_reply,
)
from agpt.hardware.errors import DeviceTimeout, FramingError


def ref_frame(header: bytes, device_id: int, cmd: int, data: bytes) -> bytes:
    """The frame as the protocol describes it: header, id, len = 1 + data bytes, cmd, data,
    sum = (id + len + cmd + data bytes) mod 256."""
    length = 1 + len(data)
    total = device_id + length + cmd
    for b in data:
        total += b
    return header + bytes([device_id, length, cmd]) + data + bytes([total % 256])


ids = st.integers(0, 255)
cmds = st.integers(0, 255)
payloads = st.binary(max_size=40)
headers = st.sampled_from([REQUEST_HEADER, REPLY_HEADER])


def test_documented_frames() -> None:
    # Hand-computed: read run state from id 1: 01 + 01 + 41 = 0x43.
    assert encode_request(1, 0x41) == bytes.fromhex("eb90 01 01 41 43")
    # Seek to opening 500 (0x01F4): 01 + 03 + 54 + F4 + 01 = 0x14D -> 0x4D.
    assert encode_request(1, 0x54, bytes.fromhex("f401")) == bytes.fromhex("eb90 01 03 54 f4 01 4d")
    assert encode_reply(1, 0x54, b"\x01") == bytes.fromhex("ee16 01 02 54 01 58")
    assert checksum(bytes.fromhex("0101 41")) == 0x43


@given(headers, ids, cmds, payloads)
def test_round_trip_and_reference(header: bytes, device_id: int, cmd: int, data: bytes) -> None:
    raw = encode(header, device_id, cmd, data)
    assert raw == ref_frame(header, device_id, cmd, data)
    assert decode(raw, header) == Frame(header, device_id, cmd, data)


@given(headers, ids, cmds, payloads, st.data())
def test_any_single_byte_corruption_is_caught(
    header: bytes, device_id: int, cmd: int, data: bytes, draw: st.DataObject
) -> None:
    raw = bytearray(ref_frame(header, device_id, cmd, data))
    i = draw.draw(st.integers(0, len(raw) - 1))
    raw[i] ^= draw.draw(st.integers(1, 255))
    # One changed byte: the header, the length or the sum no longer fit. Never a frame.
    with pytest.raises(FramingError):
        decode(bytes(raw), header)


@given(headers, ids, cmds, payloads, st.data())
def test_truncated_is_never_a_frame(
    header: bytes, device_id: int, cmd: int, data: bytes, draw: st.DataObject
) -> None:
    raw = ref_frame(header, device_id, cmd, data)
    cut = draw.draw(st.integers(0, len(raw) - 1))
    with pytest.raises(FramingError):
        decode(raw[:cut], header)
    scanner = FrameScanner(header)
    assert scanner.feed(raw[:cut]) == []
    assert scanner.feed(raw[cut:]) == [Frame(header, device_id, cmd, data)]  # then completed


@settings(max_examples=200)
@given(
    ids,
    cmds,
    payloads,
    st.binary(max_size=60),
    st.binary(max_size=60),
    st.lists(st.integers(1, 16), min_size=1, max_size=20),
)
def test_scanner_finds_frames_among_foreign_bytes(
    device_id: int, cmd: int, data: bytes, before: bytes, after: bytes, chunks: list[int]
) -> None:
    frame = ref_frame(REQUEST_HEADER, device_id, cmd, data)
    stream = before + frame + after + frame
    # The header occurs only where the two frames start (a foreign EB 90 would be a frame
    # candidate whose sum is right once in 256).
    assume(stream.count(REQUEST_HEADER) == 2 and frame.count(REQUEST_HEADER) == 1)
    scanner = FrameScanner(REQUEST_HEADER)
    out: list[Frame] = []
    pos = 0
    k = 0
    while pos < len(stream):  # in arbitrary chunks
        n = chunks[k % len(chunks)]
        out += scanner.feed(stream[pos : pos + n])
        pos += n
        k += 1
    expected = Frame(REQUEST_HEADER, device_id, cmd, data)
    assert out == [expected, expected]
    assert scanner.stats.frames == 2 and scanner.pending == 0
    assert scanner.stats.bytes_discarded == len(before) + len(after)


class FakePort:
    """A serial-like port: ``read`` hands out a fixed byte string, then nothing; each call
    advances a fake clock by 1 ms, so a wait for the deadline ends after a bounded number of
    reads, whatever the machine's load."""

    def __init__(self, data: bytes, chunk: int = 64) -> None:
        self.data = data
        self.chunk = chunk
        self.timeout: float | None = None
        self.now = 0.0
        self.reads = 0

    def clock(self) -> float:
        return self.now

    def read(self, n: int) -> bytes:
        self.reads += 1
        self.now += 0.001
        out, self.data = self.data[: min(n, self.chunk)], self.data[min(n, self.chunk) :]
        return out


def run_read(data: bytes, chunk: int = 64, **kw: int) -> tuple[Frame, FakePort]:
    port = FakePort(data, chunk)
    args = {"device_id": 1, "cmd": 0x41, "data_len": 7, **kw}
    frame = read_reply(port, 0.05, args["device_id"], args["cmd"], args["data_len"], port.clock)
    return frame, port


STATE = bytes([6, 0, 31]) + (480).to_bytes(2, "little") + (300).to_bytes(2, "little")


@given(st.integers(1, 20))
def test_read_reply_in_any_chunking(chunk: int) -> None:
    frame, port = run_read(ref_frame(REPLY_HEADER, 1, 0x41, STATE), chunk)
    assert frame.data == STATE and frame.u16(3) == 480 and frame.u16(5) == 300
    assert port.reads <= 13


@pytest.mark.parametrize(
    ("raw", "match"),
    [
        (ref_frame(REPLY_HEADER, 2, 0x41, STATE), "from id 2"),  # wrong id
        (ref_frame(REPLY_HEADER, 1, 0x14, STATE), "reply to 0x14"),  # wrong command
        (ref_frame(REPLY_HEADER, 1, 0x41, STATE[:5]), "5 data bytes"),  # wrong length
        (ref_frame(REQUEST_HEADER, 1, 0x41, STATE), "header"),  # a request echoed back
        (ref_frame(REPLY_HEADER, 1, 0x41, STATE)[:-1] + b"\x00", "sum"),
        (ref_frame(REPLY_HEADER, 1, 0x41, STATE)[:9], "truncated"),
        (b"\xee", "truncated"),
    ],
)
def test_read_reply_rejects(raw: bytes, match: str) -> None:
    with pytest.raises(FramingError, match=match):
        run_read(raw)


def test_read_reply_wrong_header_fails_at_once_and_silence_times_out() -> None:
    port = FakePort(b"\x00\x01" + ref_frame(REPLY_HEADER, 1, 0x41, STATE))
    with pytest.raises(FramingError, match="header"):
        read_reply(port, 0.05, 1, 0x41, 7, port.clock)
    assert port.reads <= 2  # no wait for the deadline
    port = FakePort(b"")
    with pytest.raises(DeviceTimeout):
        read_reply(port, 0.05, 1, 0x41, 7, port.clock)
    assert port.reads <= 51  # bounded by the deadline (1 ms per read on the fake clock)
    port = FakePort(ref_frame(REPLY_HEADER, 1, 0x41, STATE)[:6])
    with pytest.raises(FramingError, match="truncated"):
        read_reply(port, 0.05, 1, 0x41, 7, port.clock)


def test_encode_checks_its_inputs() -> None:
    for bad in (
        lambda: encode(b"\xeb", 1, 1),
        lambda: encode_request(256, 1),
        lambda: encode_request(1, 1, bytes(255)),
    ):
        with pytest.raises(ValueError):
            bad()
