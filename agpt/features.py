"""The feature pipeline: one definition shared by training and runtime.

Per tick, from the raw tactile counts, the measured opening theta (device units) and the pose P:

* S = calibrated taxels: ``max(0, (counts - offset) * gain)``
  (:class:`agpt.hardware.tactile.Calibration`, taken with the pads unloaded before contact),
  finger 0 row-major then finger 1;
* dS = S_t - S_{t-1}, dtheta = theta_t - theta_{t-1} (zero on the first tick after ``reset``);
* the stability vector X = (S, theta, P), d = n + 8 (float64, for the GMM);
* the adaptation step x_t = (dS, S, theta, dtheta), 2n + 2 (float32, for the attention policy);
* the initial grasp input (S, theta), n + 1 (float32);

with n taxels of the pad profile (our 4 x 4 pads: 32, so 40, 66 and 33).

A layout with the skin's change (``Layout.of(pad, skin_change=True)``,
:data:`agpt.layout.LAYOUT_SKIN`) appends two features to X: ``skin_change`` = log1p(mean over
the taxels of dS^2 / (SKIN_VAR0 + (SKIN_REL_NOISE * S)^2)) -- the controller's slip statistic
(:class:`agpt.control.slip.SkinSlip`) with a fixed readout variance, so that training and
runtime compute the same number -- and ``skin_change_max4``, its largest value over the last
SKIN_WINDOW ticks (this one included): a sliding object shakes the skin most ticks, not every
one.

Normalisation is not done here: its statistics live in each model file and the C++ core applies
them, so training and runtime cannot disagree. Layouts: :mod:`agpt.layout` (one per pad
profile; the default is the shipped models' ``LAYOUT``).

:meth:`FeaturePipeline.update` is real-time code: it writes into buffers allocated at construction
and allocates no arrays. :func:`features_from_log` is the offline form (whole episodes at once) that
training uses; a test checks the two agree tick for tick.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from agpt.hardware.tactile import Calibration
from agpt.layout import LAYOUT, SKIN_WINDOW, Layout

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

N_POSE = 7
#: The skin's change feature: a still loaded taxel varies by this fraction of its reading ...
SKIN_REL_NOISE = 0.02
#: ... over a readout variance of one calibrated count squared (counts^2), fixed so that
#: training and runtime agree; the running maximum's window is agpt.layout.SKIN_WINDOW.
SKIN_VAR0 = 1.0


def skin_change_stat(
    taxels: F64, delta_taxels: F64, var0: float, rel_noise: float, num: F64, den: F64
) -> float:
    """Real-time. The mean over the taxels of dS^2 / (var0 + (rel_noise * S)^2), about 1 on a
    still skin, far above while it slides. Writes the denominator into ``den`` (the slip
    detector's shear statistic reuses it) and the terms into ``num``; allocates no array.
    Shared by :class:`agpt.control.slip.SkinSlip` (its var0 measured at start) and the
    stability vector's ``skin_change`` (a fixed var0)."""
    np.multiply(taxels, rel_noise, out=den)
    np.square(den, out=den)
    den += var0
    np.square(delta_taxels, out=num)
    np.divide(num, den, out=num)
    return float(num.mean())


class FeaturePipeline:
    """Builds the three models' inputs in place, tick by tick."""

    def __init__(self, calibration: Calibration | None = None, layout: Layout = LAYOUT) -> None:
        self.layout = layout
        n = self.n_taxels = layout.n_taxels
        self.calibration = calibration or Calibration.identity(n)
        #: Outputs, overwritten by every update(); pass them straight to the core.
        self.stability_x = np.zeros(len(layout.stability_features), dtype=np.float64)
        self.policy_x = np.zeros(len(layout.adaptation_features), dtype=np.float32)
        self.grasp_x = np.zeros(len(layout.initial_grasp_features), dtype=np.float32)
        # Views into the outputs, made once (slicing per tick would create objects).
        self._stab_s = self.stability_x[:n]
        self._stab_pose = self.stability_x[n + 1 : n + 1 + N_POSE]
        self._pol_ds = self.policy_x[:n]  # the paper's step only (not the learned grip's)
        self._pol_s = self.policy_x[n : 2 * n]
        self._grasp_s = self.grasp_x[:n]
        self._s = np.zeros(n)
        self._s_prev = np.zeros(n)
        self._ds = np.zeros(n)
        self._theta_prev = 0.0
        self._first = True
        # The skin's change (layouts that carry it): scratch buffers and the running window.
        self._skin = layout.skin_change
        self._grip = layout.grip  # the learned grip's step: the skin's change and the cues
        self._sk_num = np.zeros(n)
        self._sk_den = np.zeros(n)
        self._sk_hist = np.zeros(SKIN_WINDOW)
        self._sk_i = 0

    def set_calibration(self, calibration: Calibration) -> None:
        """Use a new calibration (e.g. taken at start-up); the next tick restarts the deltas."""
        n = self.n_taxels
        if calibration.offset_counts.shape != (n,) or calibration.gain.shape != (n,):
            raise ValueError(f"calibration must have {n} taxels")
        self.calibration = calibration
        self.reset()

    def reset(self) -> None:
        """Forget the previous tick: the next update has dS = 0 and dtheta = 0 (and the skin's
        change starts its window again)."""
        self._first = True

    def update(self, counts: npt.NDArray[np.integer], opening: float, pose: F64) -> None:
        """Real-time. Compute every feature vector for this tick into the output buffers.

        ``counts``: the pad's raw taxel counts (32 on ours); ``opening``: measured theta in
        device units; ``pose``: P as (x, y, z, qw, qx, qy, qz). A layout with the grip inputs
        reads the load cue and the probe's anchor too (:meth:`set_grip_inputs`).
        """
        s = self._s
        self.calibration.apply(counts, out=s)  # (counts - offset) * gain, clipped at 0
        theta = float(opening)
        if self._first:
            self._ds.fill(0.0)
            dtheta = 0.0
            self._first = False
            self._sk_hist.fill(0.0)  # the window starts with the episode, as offline
            self._sk_i = 0
        else:
            np.subtract(s, self._s_prev, out=self._ds)
            dtheta = theta - self._theta_prev
        np.copyto(self._s_prev, s)
        self._theta_prev = theta
        n = self.n_taxels
        np.copyto(self._stab_s, s)
        self.stability_x[n] = theta
        np.copyto(self._stab_pose, pose)
        if not self._grip:
            np.copyto(self._pol_ds, self._ds)
            np.copyto(self._pol_s, s)
            self.policy_x[2 * n] = theta
            self.policy_x[2 * n + 1] = dtheta
        np.copyto(self._grasp_s, s)
        self.grasp_x[n] = theta
        if self._skin or self._grip:
            stat = skin_change_stat(
                s, self._ds, SKIN_VAR0, SKIN_REL_NOISE, self._sk_num, self._sk_den
            )
            v = math.log1p(stat)
            if self._skin:
                self._sk_hist[self._sk_i] = v
                self._sk_i = (self._sk_i + 1) % SKIN_WINDOW
                self.stability_x[n + 1 + N_POSE] = v
                self.stability_x[n + 2 + N_POSE] = float(self._sk_hist.max())
            if self._grip:
                self.policy_x[0] = v
                self.policy_x[1:] = 0.0  # set_grip_inputs, once the loop has them

    def set_grip_inputs(self, shift_mm: float, anchor_shift_mm: float, anchor_n: float) -> None:
        """Real-time. The grip inputs after the skin's change (layouts with them; a no-op
        otherwise): the pads' pressure centroid against its place before the lift, mm
        (agpt.control.load.LoadCue, from this tick's taxels), and the lift's probe: the load cue
        and the force (N) at its end (agpt.control.shell; zeros until then). The loop sets
        them between :meth:`update` and the core's call."""
        if self._grip:
            x = self.policy_x
            x[-3] = shift_mm
            x[-2] = anchor_shift_mm
            x[-1] = anchor_n

    @property
    def taxels(self) -> F64:
        """The calibrated taxels S: a buffer made at construction, overwritten by each update."""
        return self._s

    @property
    def delta_taxels(self) -> F64:
        return self._ds


def features_from_log(
    counts: npt.NDArray[np.integer],
    opening: npt.ArrayLike,
    pose: npt.ArrayLike,
    calibration: Calibration | None = None,
    layout: Layout = LAYOUT,
    load_shift_mm: npt.ArrayLike | None = None,
    anchor_shift_mm: npt.ArrayLike | None = None,
    anchor_n: npt.ArrayLike | None = None,
) -> tuple[F64, F32, F32]:
    """Offline: one episode's (stability X [n, 40], adaptation x [n, 66], grasp input [n, 33])
    on our pads; in general [n, t + 8], [n, 2t + 2], [n, t + 1] for t taxels of ``layout``
    (X [n, t + 10] with the skin's change; the learned grip's x [n, 4], the grip inputs,
    which read
    ``load_shift_mm`` [n], the load cue the run's log records: ``load.raw_shift_mm``,
    agpt.control.load.LoadCue's ``raw_shift_mm``, and the probe's ``anchor_shift_mm`` and
    ``anchor_n`` [n], the log's ``shell.anchor_shift_mm`` and ``shell.anchor_n``).

    ``counts`` [n, t], ``opening`` [n], ``pose`` [n, 7]; rows in tick order, one episode (the
    deltas start from zero at row 0, as :meth:`FeaturePipeline.update` after ``reset``)."""
    n_taxels = layout.n_taxels
    c = np.asarray(counts, dtype=np.float64)
    theta = np.asarray(opening, dtype=np.float64)
    p = np.asarray(pose, dtype=np.float64)
    n = c.shape[0]
    if c.shape != (n, n_taxels) or theta.shape != (n,) or p.shape != (n, N_POSE):
        raise ValueError(
            f"expected counts [n, {n_taxels}], opening [n], pose [n, {N_POSE}]; "
            f"got {c.shape}, {theta.shape}, {p.shape}"
        )
    cal = calibration or Calibration.identity(n_taxels)
    s = cal.apply(c)
    ds = np.zeros_like(s)
    ds[1:] = s[1:] - s[:-1]
    dtheta = np.zeros(n)
    dtheta[1:] = theta[1:] - theta[:-1]
    stab = np.hstack([s, theta[:, None], p])
    v = np.log1p(np.mean(ds**2 / (SKIN_VAR0 + (SKIN_REL_NOISE * s) ** 2), axis=1))
    if layout.skin_change:
        vmax = v.copy()
        for lag in range(1, SKIN_WINDOW):  # the running maximum, within the episode
            np.maximum(vmax[lag:], v[:-lag], out=vmax[lag:])
        stab = np.hstack([stab, v[:, None], vmax[:, None]])
    pol = np.hstack([ds, s, theta[:, None], dtheta[:, None]])
    if layout.grip:  # the learned grip's step: the grip inputs
        if load_shift_mm is None or anchor_shift_mm is None or anchor_n is None:
            raise ValueError(
                "a layout with the grip inputs needs the load cue and the probe's anchor "
                "(load_shift_mm, anchor_shift_mm, anchor_n)"
            )
        cols = [v]
        for name, got in (
            ("load_shift_mm", load_shift_mm),
            ("anchor_shift_mm", anchor_shift_mm),
            ("anchor_n", anchor_n),
        ):
            a = np.asarray(got, dtype=np.float64)
            if a.shape != (n,):
                raise ValueError(f"expected {name} [n] = [{n}], got {a.shape}")
            cols.append(a)
        pol = np.stack(cols, axis=1)
    pol32: F32 = pol.astype(np.float32)
    grasp = np.hstack([s, theta[:, None]]).astype(np.float32)
    return stab, pol32, grasp
