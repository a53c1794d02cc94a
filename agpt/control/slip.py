"""Slip from the skin: a calibrated statistic of frame-to-frame taxel changes (docs/controller.md,
"Grip", the reflex).

Gross slip shakes the pad skin (stick-slip above the frame rate), so the taxels change between
frames far more than a still grasp's do. The statistic is the mean over the taxels of
``dS^2 / (var0 + (slip_rel_noise * S)^2)``: ``var0`` is the readout's frame-to-frame variance,
measured on the unloaded calibration frames, ``slip_rel_noise`` the variation of a still loaded
taxel. It is about 1 while the object is held still and tens to thousands while it slides.
Right after the grip's own step, which changes every loaded taxel too, a second statistic
decides: the same sum over what is left of each pad's change once its projection on the pad's
own pattern is removed (a firmer press scales the pattern, a slide moves it).

Real-time: :meth:`SkinSlip.update` runs every tick of the hold and allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from agpt.control.config import ControllerConfig
from agpt.features import skin_change_stat
from agpt.hardware.tactile import Calibration

F64 = npt.NDArray[np.float64]


class SkinSlip:
    """The slip statistic and what follows from it, tick by tick."""

    def __init__(self, cfg: ControllerConfig, n_taxels: int, n_pads: int = 2) -> None:
        self.cfg = cfg
        self._num = np.zeros(n_taxels)
        self._den = np.zeros(n_taxels)
        self._res = np.zeros(n_taxels)
        per = n_taxels // n_pads
        self._pads = [slice(k * per, (k + 1) * per) for k in range(n_pads)]
        self._res_pads = [self._res[sl] for sl in self._pads]
        # Per-pad views of the input buffers, made again only when other buffers come in (the
        # loop passes the same feature buffers every tick: no views made per tick).
        self._t_src: F64 | None = None
        self._d_src: F64 | None = None
        self._t_pads: list[F64] = []
        self._d_pads: list[F64] = []
        # The readout's frame-to-frame variance (counts^2): 2 x (4 counts)^2 until calibrated.
        self.var0 = 32.0
        self.reset()

    def reset(self) -> None:
        """Real-time. A new grasp: no slip going on (the calibration stays)."""
        self.stat = 0.0  # this tick's statistic (about 1 while still)
        # ... of the change left once each pad's scaling is taken out (only computed inside the
        # blank, where it decides; 0 otherwise)
        self.shear_stat = 0.0
        self.event = False  # a slip this tick
        self.continuing = False  # ... and it is the last one still going on
        self.reanchor = False  # this tick the skin is still again after a slip
        self.shift_at_slip = 0.0  # the load shift just before the slip
        self._latch = 0  # ticks the margin stays negative, so the debounce sees the slip
        self._force_n = 0.0  # the grip set-point the blanking last saw
        self._blank = 0
        self._own_stat = 0.0  # the statistic the grip's own last step could explain
        self._still_left = -1  # still ticks left before the re-anchoring
        self._last_shift = 0.0  # the load shift the previous tick

    def calibrate(self, cal: Calibration) -> None:
        """Frame-to-frame variance of an unloaded taxel: twice its variance (median over the
        taxels, in calibrated units), never below one count squared."""
        var = 2.0 * (cal.noise_counts * cal.gain) ** 2
        self.var0 = max(float(np.median(var)), 1.0)

    def measure(self, taxels: F64, delta_taxels: F64) -> float:
        """Real-time. This tick's statistic alone (``stat``, also returned), with none of what
        :meth:`update` makes of it: the learned grip's shell reads it (agpt.control.shell)."""
        self.stat = skin_change_stat(
            taxels, delta_taxels, self.var0, self.cfg.slip_rel_noise, self._num, self._den
        )
        return self.stat

    def update(
        self,
        taxels: F64,
        delta_taxels: F64,
        grip_force_n: float,
        shift_mm: float,
        shear_ok: bool = True,
    ) -> bool:
        """Real-time. This tick's statistic from the calibrated taxels and their change; True
        while the margin is to be held negative (for ``unstable_ticks`` after a slip). A tick
        above ``slip_stat`` is a slip; for ``slip_blank_s`` after the grip's own step (a firmer
        press changes the taxels too, by about the step's fraction) only a statistic above
        four times what that step alone gives counts, so a slip that goes on is caught again,
        or, with ``shear_ok`` (a rigid object), a ``shear_stat`` above ``slip_shear_stat``.
        ``reanchor`` is set on the tick the skin has been still for ``slip_blank_s`` after a
        slip: the object slid in the fingers, and the load estimate should carry on from
        ``shift_at_slip``, the shift on the tick before the slip."""
        cfg = self.cfg
        self.event = False
        self.reanchor = False
        self.measure(taxels, delta_taxels)
        step = abs(grip_force_n - self._force_n) / max(self._force_n, 0.1)
        if step > 0.05:
            self._force_n = grip_force_n
            self._blank = cfg.ticks(cfg.slip_blank_s)
            self._own_stat = 4.0 * (step / max(cfg.slip_rel_noise, 1e-6)) ** 2
        bar = cfg.slip_stat
        moved = False
        self.shear_stat = 0.0
        if self._blank > 0:
            self._blank -= 1
            bar = max(bar, self._own_stat)
            if shear_ok and cfg.slip_shear_stat > 0.0 and self.stat <= bar:
                self.shear_stat = self._shear(taxels, delta_taxels)
                moved = self.shear_stat > cfg.slip_shear_stat
        if self.stat > bar or moved:
            self.event = True
            self._latch = cfg.unstable_ticks
            self.continuing = self._still_left > 0
            if not self.continuing:
                # The previous tick's: on the slip's own tick the pads' centroids already jump
                # with the object (or a pad loses contact for a frame), and an offset taken
                # from that would stay in the load estimate after the re-anchoring.
                self.shift_at_slip = self._last_shift
            self._still_left = cfg.ticks(cfg.slip_blank_s)
        elif self._still_left > 0 and self.stat < cfg.slip_stat:
            self._still_left -= 1
            if self._still_left == 0:
                self.reanchor = True
                self._still_left = -1
        self._last_shift = shift_mm
        if self._latch > 0:
            self._latch -= 1
            return True
        return False

    def _shear(self, taxels: F64, delta_taxels: F64) -> float:
        """Real-time. The statistic of what is left of each pad's change once its projection on
        the pad's own pattern is removed: a firmer press scales the pattern, a slip moves it.
        Uses this tick's denominator (``_den``)."""
        if taxels is not self._t_src:
            self._t_src, self._t_pads = taxels, [taxels[sl] for sl in self._pads]
        if delta_taxels is not self._d_src:
            self._d_src, self._d_pads = delta_taxels, [delta_taxels[sl] for sl in self._pads]
        res = self._res
        for t, d, r in zip(self._t_pads, self._d_pads, self._res_pads, strict=True):
            tt = float(np.dot(t, t))
            np.multiply(t, float(np.dot(d, t)) / tt if tt > 0.0 else 0.0, out=r)
            np.subtract(d, r, out=r)
        np.square(res, out=res)
        np.divide(res, self._den, out=res)
        return float(res.mean())

    def severity(self) -> float:
        """Real-time. How much harder than the ordinary step this slip asks for: the square
        root of the statistic over ``slip_stat_severe`` (about the slip speed), 1 to
        ``slip_severity_max``; 1 for a slip's first tick (a single violent tick is also what a
        contact's jolt looks like)."""
        cfg = self.cfg
        if not self.continuing:
            return 1.0
        return min(max(math.sqrt(self.stat / cfg.slip_stat_severe), 1.0), cfg.slip_severity_max)
