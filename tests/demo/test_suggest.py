"""What the sensors tell on their own (agpt.demo.suggest.TactileWatch), on synthetic pads."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agpt.demo.suggest import TactileWatch, WatchConfig, WatchEvent

RNG = np.random.default_rng(0)


def frame(load: float = 0.0, row: float = 1.5) -> npt.NDArray[np.float64]:
    """32 taxel counts: 80 + noise, plus ``load`` counts per pad spread over two rows around
    ``row`` (0..3, down the pad)."""
    counts = 80.0 + RNG.normal(0.0, 4.0, 32)
    if load:
        rows = np.arange(16) // 4
        w = np.clip(1.0 - np.abs(rows - row), 0.0, None)
        w = w / w.sum()
        counts[:16] += load * w
        counts[16:] += load * w
    return np.clip(np.round(counts), 0, 4095)


def feed(
    w: TactileWatch, frames: list[npt.NDArray[np.float64]], start: int = 0
) -> list[WatchEvent]:
    out: list[WatchEvent] = []
    for k, f in enumerate(frames, start=start):
        out += w.update(k, f)
    return out


def test_contact_and_contact_lost() -> None:
    w = TactileWatch()
    assert w.update(0, None) == []  # no frame yet: nothing, not even calibration
    ev = feed(w, [frame() for _ in range(16)])
    assert [e.kind for e in ev] == ["calibrated"] and w.calibration is not None
    ev = feed(w, [frame() for _ in range(20)] + [frame(1500) for _ in range(40)], start=16)
    assert [(e.kind, e.frame) for e in ev] == [("contact", 36)]
    assert w.in_contact and min(w.pads) > 1000
    ev = feed(w, [frame() for _ in range(20)], start=76)
    assert [(e.kind, e.frame) for e in ev] == [("contact_lost", 76)]
    w.reset()
    assert w.calibration is None and not w.in_contact


def test_calibration_needs_free_pads() -> None:
    w = TactileWatch()
    frames = [frame(1500 * (k % 2)) for k in range(16)]  # touched during the calibration
    (ev,) = feed(w, frames)
    assert ev.kind == "calibration_failed" and "keep the pads free" in ev.detail
    assert feed(w, [frame(1500) for _ in range(10)], start=16) == []


def test_a_centroid_jump_is_a_slip_unless_the_grip_stepped() -> None:
    def held_then_jump(w: TactileWatch) -> list[WatchEvent]:
        feed(w, [frame() for _ in range(16)])
        frames = [frame(1500, row=1.0) for _ in range(60)]
        frames += [frame(1500, row=1.0 + 0.1 * k) for k in range(1, 11)]  # 5 mm in 10 ticks
        frames += [frame(1500, row=2.0) for _ in range(80)]
        return [e for e in feed(w, frames, start=16) if e.kind == "slip"]

    (slip,) = held_then_jump(TactileWatch())
    assert 76 <= slip.frame <= 80 and slip.end_frame is not None and slip.end_frame <= 100
    # The same pattern right after a command is the grip's own step.
    w = TactileWatch(WatchConfig(command_blank_s=1.0))
    w.commanded(70)
    assert held_then_jump(w) == []


def test_a_long_slide_is_reported_while_it_goes_on() -> None:
    w = TactileWatch()
    feed(w, [frame() for _ in range(16)])
    feed(w, [frame(1500, row=1.0) for _ in range(40)], start=16)
    # Stick-slip vibration: the taxels jump by hundreds of counts from frame to frame, 1 s long.
    shaking = [frame(1500 + 600 * (k % 2), row=1.0) for k in range(160)]
    slips = [e for e in feed(w, shaking, start=56) if e.kind == "slip"]
    assert len(slips) == 1  # after slip_max_s (0.5 s), while it still goes on ...
    slips += w.flush()  # ... and the rest at the end of the episode
    assert len(slips) == 2
    assert slips[0].frame == 57 and all(e.end_frame is not None for e in slips)
    assert all(e.end_frame - e.frame <= 80 for e in slips if e.end_frame is not None)


def test_the_foam_creeping_back_is_no_new_contact() -> None:
    """After a firm squeeze the pads read well above zero for seconds: a release is seen, and
    the slowly falling residual does not count as the next contact; a real one does."""
    w = TactileWatch()
    feed(w, [frame() for _ in range(16)])
    frames = [frame(8000) for _ in range(40)]
    frames += [frame(110 - k * 0.1) for k in range(300)]  # ~140 counts summed, creeping back
    frames += [frame(1500) for _ in range(10)]
    ev = [(e.kind, e.frame) for e in feed(w, frames, start=16)]
    assert ev == [("contact", 16), ("contact_lost", 56), ("contact", 356)], ev
