"""Threshold of the stability estimator: the ROC point it flags a grasp unstable at.

Youden's J (the ROC point farthest above chance) in general; in the one-class density mode the
best point inside the paper's range [a, b] = min, max over the stable mixture's components of
log Lik_2sigma(i), unless that range holds only poor thresholds (:func:`choose_threshold`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class ThresholdChoice:
    """How the threshold was chosen, for the training report."""

    threshold: float
    tpr: float
    fpr: float
    search_range: tuple[float, float] | None = None  # the paper's [a, b] (log space), density mode
    degenerate: bool = False
    note: str = ""


def youden(scores: np.ndarray, y: np.ndarray) -> ThresholdChoice:
    """Youden-optimal threshold on the ROC curve of scores against y."""
    from sklearn.metrics import roc_curve

    fpr, tpr, thr = roc_curve(y, scores)
    finite = np.isfinite(thr)
    fpr, tpr, thr = fpr[finite], tpr[finite], thr[finite]
    best = int(np.argmax(tpr - fpr))  # Youden's J: the ROC point farthest above chance
    return ThresholdChoice(float(thr[best]), float(tpr[best]), float(fpr[best]))


def choose_threshold(
    scores: np.ndarray, y: np.ndarray, *, density: bool, stable_gmm: Any, range_min_j: float
) -> ThresholdChoice:
    """Youden-optimal threshold; density mode: inside the paper's range [a, b] of the stable
    mixture unless the best point there is poor (below ``range_min_j`` x the optimum's J)."""
    from sklearn.metrics import roc_curve

    fpr, tpr, thr = roc_curve(y, scores)
    finite = np.isfinite(thr)
    fpr, tpr, thr = fpr[finite], tpr[finite], thr[finite]
    j = tpr - fpr  # Youden's J: the ROC point farthest above chance
    best = int(np.argmax(j))
    if not density:
        return ThresholdChoice(float(thr[best]), float(tpr[best]), float(fpr[best]))
    lo, hi = paper_range(stable_gmm)
    inside = (thr >= lo) & (thr <= hi)
    if inside.any():
        idx = np.flatnonzero(inside)[int(np.argmax(j[inside]))]
        if j[idx] >= range_min_j * j[best]:
            return ThresholdChoice(float(thr[idx]), float(tpr[idx]), float(fpr[idx]), (lo, hi))
        # The range holds thresholds, but only poor ones (in high d it sits in the far tail
        # of the stable scores: a controller would flag most stable grasps).
        why = (
            f"the best ROC point inside the paper's range [a, b] = [{lo:.3g}, {hi:.3g}] "
            f"(TPR {tpr[idx]:.2f}, FPR {fpr[idx]:.2f}, Youden J {j[idx]:.2f}) is below "
            f"{range_min_j:g} x the unconstrained optimum (J {j[best]:.2f})"
        )
    else:
        why = (
            f"no ROC threshold lies inside the paper's range [a, b] = [{lo:.3g}, {hi:.3g}] "
            f"(log-likelihood; scores span [{scores.min():.3g}, {scores.max():.3g}])"
        )
    return ThresholdChoice(
        float(thr[best]),
        float(tpr[best]),
        float(fpr[best]),
        (lo, hi),
        degenerate=True,
        note=why + ": used the unconstrained Youden-optimal threshold instead",
    )


def paper_range(gmm: Any) -> tuple[float, float]:
    """The paper's [a, b] in log space: min and max over components of log Lik_2sigma(i)."""
    from agpt.learning.stability_file import gmm_full_parameters

    _, mu, pc = gmm_full_parameters(gmm)
    d = mu.shape[1]
    # log|Sigma_i|^(-1/2) = log|U_i| for the precision Cholesky factor U_i.
    vals = [
        -0.5 * d * math.log(2 * math.pi) + float(np.log(np.diag(pc[i])).sum()) - 2.0
        for i in range(pc.shape[0])
    ]
    return min(vals), max(vals)
