"""Transducer (skin) model: per-taxel contact forces in, 12-bit ADC counts out.

The physics gives, for each pad, the normal force on each of the 16 taxel domes and the total
tangential force the object exerts on the pad. A real piezoresistive pad (electrode array under
conductive foam and an elastic silicone skin) does not report those forces directly; this module
turns them into what the board would read, stage by stage, each with its own config field:

1. **Spread.** The elastic skin spreads a point load over neighbouring electrodes: a Gaussian
   kernel of width ``spread_sigma_mm`` (about the skin thickness), normalised so that a load in the
   middle of the pad keeps its total; load near the edge partly leaks off the array.
2. **Shear shift.** Tangential load drags the skin sideways before anything slips, so the whole
   pressure pattern moves by ``F_t / shear_stiffness_n_per_mm`` (capped at
   ``max_shear_shift_mm``). This is the cue a tactile-only stability estimator needs: the centroid
   moves with load while the object is still stuck.
3. **Crosstalk.** Row/column electrodes share lines, so each taxel picks up a fraction of the
   others in its row and its column (ghosting).
4. **Response and saturation.** Conductive foam is strongly sub-linear: counts rise as
   ``span * (1 - exp(-f / force_sat_n))`` and flatten towards full scale.
5. **Scatter.** Each taxel has its own gain and offset (seeded, fixed for a sensor instance).
6. **Creep and drift.** The foam creeps under a held load (a slow first-order rise of
   ``creep_fraction``) and the offsets wander (mean-reverting random walk).
7. **Slip vibration.** Gross slip excites stick-slip vibration above the frame rate; sampled at
   160 Hz it shows as extra noise on the loaded taxels, growing with slip speed.
8. **Noise and ADC.** White noise of ``noise_counts``, then rounding and clipping to 0..4095.

Everything random comes from one seeded generator: same seed, same readings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agpt.profiles import PAD_4X4, PadProfile

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SkinConfig:
    """Parameters of the transducer model (defaults: a soft 20x20 mm piezoresistive pad). The
    taxel grid, its pitch and the ADC's range are the pad profile's (:class:`PadProfile`)."""

    spread_sigma_mm: float = 2.5  # elastic skin about 2-3 mm thick
    shear_stiffness_n_per_mm: float = 2.0  # pad-level tangential skin stiffness
    max_shear_shift_mm: float = 2.5  # the skin cannot stretch further than this
    crosstalk_row: float = 0.03  # fraction picked up from each other taxel in the same row
    crosstalk_col: float = 0.03  # ... and in the same column
    force_sat_n: float = 3.0  # per-taxel force at which the response reaches 63 % of span
    span_counts: float = 3800.0  # response at infinite load, above the offset
    offset_counts: float = 80.0  # unloaded reading (bias of the readout)
    offset_scatter_counts: float = 12.0  # per-taxel offset spread (1 sigma)
    gain_scatter: float = 0.08  # per-taxel relative gain spread (1 sigma)
    creep_fraction: float = 0.04  # extra reading after a long constant load
    creep_tau_s: float = 8.0
    drift_counts_per_sqrt_s: float = 1.0  # offset random walk ...
    drift_tau_s: float = 60.0  # ... pulled back to the offset on this time scale
    slip_vibration: float = 0.08  # relative noise on loaded taxels at the reference slip speed
    slip_vibration_ref_mm_s: float = 5.0
    noise_counts: float = 4.0  # white readout noise (1 sigma)


def _axis_mm(n: int, pitch_mm: float) -> F64:
    """Taxel centres along one axis of ``n`` taxels, about the pad's centre."""
    return (np.arange(n, dtype=np.float64) - (n - 1) / 2.0) * pitch_mm


def taxel_centres_mm(pad: PadProfile = PAD_4X4) -> F64:
    """(rows x cols, 2) centres as (u, v): u along the columns (+y of the gripper), v down the
    rows."""
    c = _axis_mm(pad.cols, pad.pitch_mm)
    r = _axis_mm(pad.rows, pad.pitch_mm)
    vv, uu = np.meshgrid(r, c, indexing="ij")  # row-major: index = row * cols + col
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def pressure_centroid_mm(values: npt.ArrayLike, pad: PadProfile = PAD_4X4) -> F64:
    """Weighted centre (u, v) in mm of one pad's values (forces or offset-free counts)."""
    w = np.clip(np.asarray(values, dtype=np.float64).reshape(pad.taxels_per_pad), 0.0, None)
    total = float(w.sum())
    if total <= 0.0:
        return np.zeros(2)
    return np.asarray(w @ taxel_centres_mm(pad) / total, dtype=np.float64)


class _Work:
    """Buffers, views and constants for :meth:`SkinModel.sample` (built once per model).

    ``sample`` runs every frame on 32 numbers, so numpy's per-call overhead is the cost: it
    works in place in these buffers, through views made here, with scalars as 0-d arrays (the
    cheapest operand), computes both pads and both kernel axes in single calls and draws all of
    a frame's normals in one call. Element by element it is the same arithmetic in the same order
    as :meth:`SkinModel.sample_reference`, so the counts are bit-identical (tests/sim checks).
    """

    def __init__(self, skin: SkinModel) -> None:
        self.config = cfg = skin.config
        pad = skin.pad
        n_p, n_r, n_c = pad.pads, pad.rows, pad.cols
        shape = (n_p, pad.taxels_per_pad)
        n_ax = n_p * 2  # rows r = pad * 2 + axis (0: u along the columns, 1: v)
        # Square pads (rows == cols): both kernel axes share one set of centres.
        axes = np.stack([skin._axis_u, skin._axis_v])
        self.axes_j = np.tile(axes, (n_p, 1))  # (r, j): centre_j
        self.axes_i = self.axes_j[:, :, None].copy()  # (r, i, 1): centre_i
        self.shift = np.empty((n_p, 2))
        self.shift_u, self.shift_v = self.shift[:, 0], self.shift[:, 1]
        self.shift_col = self.shift.reshape(n_ax, 1)
        self.norm = np.empty(n_p)
        self.src = np.empty((n_ax, n_c))  # centre_j + shift
        self.src3 = self.src.reshape(n_ax, 1, n_c)
        self.dist = np.empty((n_ax, n_r, n_c))
        self.w = np.empty((n_ax, n_r, n_c))
        w4 = self.w.reshape(n_p, 2, n_r, n_c)
        self.wv = w4[:, 1]
        self.wu_t = w4[:, 0].transpose(0, 2, 1)
        self.m = np.empty((n_p, n_r, n_c))
        self.spread = np.empty((n_p, n_r, n_c))
        self.spread_flat = self.spread.reshape(shape)
        self.crosstalk_t = skin._crosstalk.T  # a view, as in sample_reference
        self.local = np.empty(shape)
        self.response = np.empty(shape)
        self.tmp = np.empty(shape)
        self.reading = np.empty(shape)
        self.reading_flat = self.reading.reshape(pad.n_taxels)
        self.z = np.empty((3, *shape))  # drift, slip vibration, white noise
        self.z_first = [self.z[:n] for n in range(4)]
        self.drift_on = cfg.drift_counts_per_sqrt_s > 0.0
        self.vibration_on = cfg.slip_vibration > 0.0
        self.noise_on = cfg.noise_counts > 0.0
        self.n_draw_base = int(self.drift_on) + int(self.noise_on)

        def c(x: float) -> F64:
            return np.array(x, dtype=np.float64)

        self.c_zero, self.c_one = c(0.0), c(1.0)
        self.c_shear_k = c(cfg.shear_stiffness_n_per_mm)
        self.c_inv = c(-1.0 / (2.0 * cfg.spread_sigma_mm**2))
        self.c_kernel_norm = c(skin._kernel_norm)
        self.c_neg_sat = c(-cfg.force_sat_n)
        self.c_span = c(cfg.span_counts)
        self.c_creep_fraction = c(cfg.creep_fraction)
        self.c_noise = c(cfg.noise_counts)
        self.c_adc_max = c(float(pad.adc_max_counts))
        self.dt_s = math.nan
        self.c_creep_a, self.c_neg_drift_decay, self.c_drift_scale = c(0.0), c(0.0), c(0.0)

    def set_dt(self, dt_s: float) -> None:
        """The frame-interval constants (same expressions as sample_reference)."""
        cfg = self.config
        self.dt_s = dt_s
        self.c_creep_a[...] = dt_s / (cfg.creep_tau_s + dt_s)
        self.c_neg_drift_decay[...] = -(dt_s / cfg.drift_tau_s)
        self.c_drift_scale[...] = cfg.drift_counts_per_sqrt_s * math.sqrt(dt_s)


class SkinModel:
    """Stateful transducer for both pads; call :meth:`sample` once per frame (160 Hz)."""

    def __init__(
        self, config: SkinConfig | None = None, seed: int = 0, pad: PadProfile = PAD_4X4
    ) -> None:
        if pad.rows != pad.cols:
            raise ValueError(f"pad {pad.name}: the skin model needs a square pad (rows == cols)")
        self.config = cfg = config or SkinConfig()
        self.pad = pad
        n_pad = pad.taxels_per_pad
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5C1A]))
        self._centres = taxel_centres_mm(pad)
        self._axis_u = _axis_mm(pad.cols, pad.pitch_mm)
        self._axis_v = _axis_mm(pad.rows, pad.pitch_mm)
        # Kernel normalisation: the sampled Gaussian summed over an unbounded grid is 1.
        k = np.arange(-20, 21) * pad.pitch_mm
        line = float(np.exp(-(k**2) / (2.0 * cfg.spread_sigma_mm**2)).sum())
        self._kernel_norm = 1.0 / line**2
        rows = np.arange(n_pad) // pad.cols
        cols = np.arange(n_pad) % pad.cols
        same_row = (rows[:, None] == rows[None, :]) & ~np.eye(n_pad, dtype=bool)
        same_col = (cols[:, None] == cols[None, :]) & ~np.eye(n_pad, dtype=bool)
        self._crosstalk = (
            np.eye(n_pad) + cfg.crosstalk_row * same_row + cfg.crosstalk_col * same_col
        )
        shape = (pad.pads, n_pad)
        self.gain = 1.0 + cfg.gain_scatter * self._rng.standard_normal(shape)
        self.offset_counts = (
            cfg.offset_counts + cfg.offset_scatter_counts * self._rng.standard_normal(shape)
        )
        self._drift = np.zeros(shape)
        self._creep = np.zeros(shape)
        self._work = _Work(self)

    def spread(self, normal_n: F64, shift_mm: F64) -> F64:
        """Stages 1-2: normal (P, 16) forces, (P, 2) shifts (u, v) -> (P, 16) spread forces.

        The Gaussian kernel is separable, so the 16x16 map is two 4x4 maps (rows, columns).
        """
        cfg = self.config
        inv = -1.0 / (2.0 * cfg.spread_sigma_mm**2)
        # du[p, i, j] = centre_i - (centre_j + shift_p) along u; likewise along v.
        du = self._axis_u[None, :, None] - (
            self._axis_u[None, None, :] + shift_mm[:, 0, None, None]
        )
        dv = self._axis_v[None, :, None] - (
            self._axis_v[None, None, :] + shift_mm[:, 1, None, None]
        )
        wu = np.exp(inv * du * du)
        wv = np.exp(inv * dv * dv)
        grid = normal_n.reshape(-1, self.pad.rows, self.pad.cols)
        out = self._kernel_norm * (wv @ grid @ wu.transpose(0, 2, 1))
        return np.asarray(out.reshape(-1, self.pad.taxels_per_pad), dtype=np.float64)

    def shear_shift_mm(self, tangential_n: F64) -> F64:
        """Stage 2: (2,) tangential pad force (u, v) -> (2,) pattern shift in mm, capped."""
        cfg = self.config
        shift = np.asarray(tangential_n, dtype=np.float64) / cfg.shear_stiffness_n_per_mm
        norm = float(np.hypot(shift[0], shift[1]))
        if norm > cfg.max_shear_shift_mm:
            shift = shift * (cfg.max_shear_shift_mm / norm)
        return shift

    def sample(
        self,
        normal_n: F64,
        tangential_n: F64,
        slip_speed_mm_s: float,
        dt_s: float,
    ) -> npt.NDArray[np.uint16]:
        """One frame: normal (2, 16) N per taxel, tangential (2, 2) N per pad (u, v) -> (32,)."""
        cfg, k = self.config, self._work
        if k.config is not cfg:  # the config was replaced: rebuild the constants
            k = self._work = _Work(self)
        if dt_s != k.dt_s:
            k.set_dt(dt_s)
        tmp = k.tmp
        # Stage 2: pattern shift per pad (u, v), capped (the arithmetic of shear_shift_mm).
        shift = np.divide(tangential_n, k.c_shear_k, out=k.shift)
        np.hypot(k.shift_u, k.shift_v, out=k.norm)
        for p, norm in enumerate(k.norm.tolist()):
            if norm > cfg.max_shear_shift_mm:
                shift[p] *= cfg.max_shear_shift_mm / norm
        # Stage 1 (the arithmetic of spread): kernel weights of both pads and axes in one pass.
        np.add(k.axes_j, k.shift_col, out=k.src)
        np.subtract(k.axes_i, k.src3, out=k.dist)
        w = np.multiply(k.c_inv, k.dist, out=k.w)
        np.multiply(w, k.dist, out=w)
        np.exp(w, out=w)
        np.matmul(k.wv, normal_n.reshape(k.m.shape), out=k.m)
        np.matmul(k.m, k.wu_t, out=k.spread)
        np.multiply(k.c_kernel_norm, k.spread, out=k.spread)
        # Stage 3: crosstalk.
        np.matmul(k.spread_flat, k.crosstalk_t, out=k.local)
        # Stage 4: saturating response.
        response = np.maximum(k.local, k.c_zero, out=k.response)
        np.divide(response, k.c_neg_sat, out=response)  # (-x) / s == x / (-s), exactly
        np.exp(response, out=response)
        np.subtract(k.c_one, response, out=response)
        np.multiply(k.c_span, response, out=response)
        # Creep: first-order rise towards creep_fraction of the present response.
        np.multiply(k.c_creep_fraction, response, out=tmp)
        np.subtract(tmp, self._creep, out=tmp)
        np.multiply(k.c_creep_a, tmp, out=tmp)
        np.add(self._creep, tmp, out=self._creep)
        # This frame's normals in one call, in the order drift, vibration, noise.
        vibration = k.vibration_on and slip_speed_mm_s > 0.0
        n_draw = k.n_draw_base + int(vibration)
        if n_draw:
            self._rng.standard_normal(out=k.z_first[n_draw])
        i = 0
        # Drift: Ornstein-Uhlenbeck offset wander.
        if k.drift_on:
            z = k.z[i]
            np.multiply(self._drift, k.c_neg_drift_decay, out=tmp)  # (-x) * c == x * (-c)
            np.multiply(k.c_drift_scale, z, out=z)
            np.add(tmp, z, out=tmp)
            np.add(self._drift, tmp, out=self._drift)
            i += 1
        reading = np.add(self.offset_counts, self._drift, out=k.reading)
        np.add(response, self._creep, out=tmp)
        np.multiply(self.gain, tmp, out=tmp)
        np.add(reading, tmp, out=reading)
        if vibration:
            level = cfg.slip_vibration * min(slip_speed_mm_s / cfg.slip_vibration_ref_mm_s, 3.0)
            np.multiply(level, response, out=tmp)
            np.multiply(tmp, k.z[i], out=tmp)
            np.add(reading, tmp, out=reading)
            i += 1
        if k.noise_on:
            np.multiply(k.c_noise, k.z[i], out=tmp)
            np.add(reading, tmp, out=reading)
        # Stage 8: ADC.
        np.rint(reading, out=reading)
        np.maximum(reading, k.c_zero, out=reading)
        np.minimum(reading, k.c_adc_max, out=reading)
        out: npt.NDArray[np.uint16] = k.reading_flat.astype(np.uint16)
        return out

    def sample_reference(
        self,
        normal_n: F64,
        tangential_n: F64,
        slip_speed_mm_s: float,
        dt_s: float,
    ) -> npt.NDArray[np.uint16]:
        """:meth:`sample` written stage by stage with the public stage methods (slower).

        The specification of ``sample``: same state updates, same random draws, same counts.
        """
        cfg = self.config
        shift = np.stack([self.shear_shift_mm(tangential_n[p]) for p in range(self.pad.pads)])
        local = self.spread(normal_n, shift) @ self._crosstalk.T
        response = cfg.span_counts * (1.0 - np.exp(-np.clip(local, 0.0, None) / cfg.force_sat_n))
        # Creep: first-order rise towards creep_fraction of the present response.
        a = dt_s / (cfg.creep_tau_s + dt_s)
        self._creep += a * (cfg.creep_fraction * response - self._creep)
        # Drift: Ornstein-Uhlenbeck offset wander.
        if cfg.drift_counts_per_sqrt_s > 0.0:
            self._drift += -self._drift * (dt_s / cfg.drift_tau_s) + (
                cfg.drift_counts_per_sqrt_s * np.sqrt(dt_s) * self._rng.standard_normal(local.shape)
            )
        reading = self.offset_counts + self._drift + self.gain * (response + self._creep)
        if cfg.slip_vibration > 0.0 and slip_speed_mm_s > 0.0:
            level = cfg.slip_vibration * min(slip_speed_mm_s / cfg.slip_vibration_ref_mm_s, 3.0)
            reading += level * response * self._rng.standard_normal(local.shape)
        if cfg.noise_counts > 0.0:
            reading += cfg.noise_counts * self._rng.standard_normal(local.shape)
        counts = np.clip(np.rint(reading), 0, self.pad.adc_max_counts)
        out: npt.NDArray[np.uint16] = counts.astype(np.uint16).reshape(self.pad.n_taxels)
        return out
