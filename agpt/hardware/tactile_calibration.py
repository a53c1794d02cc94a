"""Calibration of the tactile pads: raw ADC counts to the values the features use."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.hardware.base import ADC_MAX_COUNTS, N_TAXELS, TactileFrame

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
