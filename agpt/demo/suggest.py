"""What the sensors can tell on their own during a demonstration: contact, contact lost, slip.

:class:`TactileWatch` is fed one tactile frame per tick (raw counts, finger 0 then finger 1) and
reports events with the tick they refer to:

* ``calibrated`` / ``calibration_failed`` -- after the first ``calib_ticks`` frames of an
  episode (the pads must be free then, as for the controller's start-up calibration);
* ``contact`` -- either pad's calibrated counts, summed, ``contact_counts`` above the lowest
  reading since the last contact ended, for ``contact_ticks`` ticks (the tick is the first of
  them): a mark (:mod:`agpt.demo.labels`);
* ``contact_lost`` -- both pads below ``release_counts`` for ``release_ticks`` ticks after a
  contact: with the arm up and no open command, a *drop suggestion*;
* ``slip`` (first, last tick) -- a gross slip: a taxel changes from one frame to the next by
  more than ``slip_ds_counts`` + ``slip_ds_rel`` x the largest reading (stick-slip vibration,
  the controller's force-mode rule), or a pad's pressure centroid moves more than
  ``slip_centroid_mm`` within ``slip_window_s`` (the skin dragged by shear); not within
  ``command_blank_s`` of a gripper command (the grip's own step); jumps closer than
  ``slip_merge_s`` are one slip, reported once it is over or every ``slip_max_s`` while it goes
  on. While held, a *slip suggestion*.

Suggestions are offered to the operator, who confirms or rejects them (agpt-teleop: y / r); they
are never labels by themselves. The thresholds are the controller's (contact, taxel change) or
set on the simulator's skin; ``tools/watch_report.py DATA`` measures them against truth on a
simulated dataset (on 240 scripted trials, seed 0: contact 1-14 ticks after the first touch;
4 of the 13 slips of the lifted holds reported, the slow creeping ones not, and no report
without a slip). Re-tune them on the lab's own pads (docs/lab_workflow.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agpt.hardware.base import N_FINGERS, TAXEL_COLS, TAXEL_ROWS
from agpt.hardware.tactile import Calibration
from agpt.profiles import PAD_4X4

N_PAD = TAXEL_ROWS * TAXEL_COLS


@dataclass(frozen=True, slots=True)
class WatchConfig:
    calib_ticks: int = 16
    contact_counts: float = 150.0  # per pad, calibrated, summed (the controller's contact guard)
    contact_ticks: int = 2
    #: As high as contact_counts: after a firm squeeze the foam creeps back for seconds (the
    #: simulator's pads read 100-140 summed for 3 s after opening, against ~30 never touched).
    release_counts: float = 150.0
    release_ticks: int = 8  # 50 ms
    slip_ds_counts: float = 70.0
    slip_ds_rel: float = 0.05
    slip_centroid_mm: float = 1.5
    slip_window_s: float = 0.1
    command_blank_s: float = 0.15
    slip_merge_s: float = 0.25
    slip_max_s: float = 0.5  # a longer slide is reported every this long (it is still going)
    taxel_pitch_mm: float = PAD_4X4.pitch_mm


@dataclass(frozen=True, slots=True)
class WatchEvent:
    kind: str  # calibrated | calibration_failed | contact | contact_lost | slip
    frame: int
    end_frame: int | None = None
    detail: str = ""


class TactileWatch:
    """Per-episode tactile events (see the module doc); ``reset()`` at each new episode."""

    def __init__(self, config: WatchConfig | None = None, rate_hz: float = 160.0) -> None:
        self.config = c = config or WatchConfig()
        self.rate_hz = rate_hz
        self._window = max(1, round(c.slip_window_s * rate_hz))
        self._blank = round(c.command_blank_s * rate_hz)
        self._merge = round(c.slip_merge_s * rate_hz)
        self._max = round(c.slip_max_s * rate_hz)
        rows = np.arange(N_PAD) // TAXEL_COLS
        self._row_mm = (rows - (TAXEL_ROWS - 1) / 2.0) * c.taxel_pitch_mm
        self.reset()

    def reset(self) -> None:
        self.calibration: Calibration | None = None
        self._calib: list[npt.NDArray[np.float64]] = []
        self.in_contact = False
        self._above = 0
        self._below = 0
        self._lost_from = -1
        self._prev: npt.NDArray[np.float64] | None = None
        self._prev_loaded = False
        self._floor = 0.0  # lowest summed pad reading since the last contact ended (0: calibrated)
        self._centroids: list[tuple[float, float]] = []
        self._last_command = -(10**9)
        self._slip: list[int] | None = None  # [first, last] of the slip being tracked
        self.pads = (0.0, 0.0)
        self.calibration_error = ""

    def commanded(self, frame: int) -> None:
        """A gripper command went out this tick (its own taxel step is not a slip)."""
        self._last_command = frame

    def flush(self) -> list[WatchEvent]:
        """The slip still being tracked, if any (at the end of an episode)."""
        if self._slip is None:
            return []
        ev = WatchEvent("slip", self._slip[0], self._slip[1])
        self._slip = None
        return [ev]

    def update(self, frame: int, counts: npt.ArrayLike | None) -> list[WatchEvent]:
        """One tick; ``counts`` None = no tactile frame yet."""
        if counts is None:
            return []
        raw = np.asarray(counts, dtype=np.float64).reshape(-1)
        c = self.config
        if self.calibration is None:
            if self.calibration_error:
                return []
            self._calib.append(raw)
            if len(self._calib) < c.calib_ticks:
                return []
            try:
                self.calibration = Calibration.fit(np.stack(self._calib), min_frames=c.calib_ticks)
            except ValueError as exc:
                self.calibration_error = str(exc)
                return [WatchEvent("calibration_failed", frame, detail=str(exc))]
            return [WatchEvent("calibrated", frame)]
        s = self.calibration.apply(raw)
        p0, p1 = float(s[:N_PAD].sum()), float(s[N_PAD:].sum())
        self.pads = (p0, p1)
        events: list[WatchEvent] = []
        # contact / contact lost, with hysteresis; a new contact must rise contact_counts above
        # the lowest reading since the last one ended (the foam's creep back after a squeeze)
        top = max(p0, p1)
        if not self.in_contact:
            self._floor = min(self._floor, top)
        if top > c.contact_counts + (self._floor if not self.in_contact else 0.0):
            self._above += 1
            self._below = 0
        else:
            self._above = 0
            self._below = self._below + 1 if top < c.release_counts else 0
        if not self.in_contact and self._above >= c.contact_ticks:
            self.in_contact = True
            events.append(WatchEvent("contact", frame - c.contact_ticks + 1))
        elif self.in_contact and self._below >= c.release_ticks:
            self.in_contact = False
            self._floor = top
            events.append(WatchEvent("contact_lost", frame - c.release_ticks + 1))
        # slip: taxel change or centroid move, while both pads are loaded (this tick and the last)
        jump = False
        loaded = min(p0, p1) > c.contact_counts
        if self._prev is not None and loaded and self._prev_loaded:
            ds = float(np.abs(s - self._prev).max())
            jump = ds > c.slip_ds_counts + c.slip_ds_rel * float(s.max())
            cen = (
                float(s[:N_PAD] @ self._row_mm) / p0,
                float(s[N_PAD:] @ self._row_mm) / p1,
            )
            self._centroids.append(cen)
            if len(self._centroids) > self._window:
                old = self._centroids[-1 - self._window]
                moved = max(abs(cen[i] - old[i]) for i in range(N_FINGERS))
                jump = jump or moved > c.slip_centroid_mm
                del self._centroids[: -self._window - 1]
        else:
            self._centroids.clear()
        if jump and frame - self._last_command <= self._blank:
            jump = False
        if jump:
            if self._slip is None:
                self._slip = [frame, frame]
            else:
                self._slip[1] = frame
        if self._slip is not None and (
            frame - self._slip[1] > self._merge
            or not self.in_contact
            or self._slip[1] - self._slip[0] >= self._max
        ):
            events.append(WatchEvent("slip", self._slip[0], self._slip[1]))
            self._slip = None
        self._prev, self._prev_loaded = s, loaded
        return events
