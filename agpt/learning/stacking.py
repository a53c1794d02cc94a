"""Stacking of the model selection: candidates' out-of-fold scores -> one weighted sum.

A non-negative L2-penalised logistic regression of the label on the standardised scores picks at
most ``max_members`` candidates and their weights (``how="best"`` keeps the single best,
``how="average"`` the equal-weight mean of the best of the ``max_members`` best transforms),
and a logistic fit (Platt) maps the sum to a log-odds of stable (see
:class:`agpt.learning.selection.SelectGrid`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

C = TypeVar("C")


def combine(
    cands: Sequence[C],
    scores: list[np.ndarray],
    y: np.ndarray,
    *,
    how: str,
    max_members: int,
    penalty: float,
    calibrate: bool,
    keys: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Combine candidates' out-of-fold scores: weights and bias of score = bias + sum w_i
    s_i, the chosen candidates, the combined out-of-fold scores and their ROC AUC.

    ``keys`` (one per candidate, e.g. its input transform) group candidates for ``average``,
    which takes the best of each of the ``max_members`` best groups: the mixtures of one
    transform differ little, so averaging several of them adds no diversity."""
    from sklearn.metrics import roc_auc_score

    S = np.column_stack(scores)
    sd = S.std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    single = np.array([roc_auc_score(y, S[:, i]) for i in range(S.shape[1])])
    if how == "best":
        keep = [int(np.argmax(single))]
        w_std = np.ones(1)
        b = 0.0
    elif how == "average":
        keep, seen = [], set()
        for i in np.argsort(-single, kind="stable"):
            k = i if keys is None else keys[i]
            if k not in seen:
                seen.add(k)
                keep.append(int(i))
            if len(keep) == max_members:
                break
        w_std = np.full(len(keep), 1.0 / len(keep))
        b = 0.0
    else:
        Zs = S / sd
        w_all, _ = nonneg_logistic(Zs, y, penalty)
        order = np.argsort(-w_all, kind="stable")
        keep = [int(i) for i in order[:max_members] if w_all[i] > 1e-6 * w_all.max()]
        if not keep:  # every weight zero: the best single candidate
            keep = [int(np.argmax(single))]
        w_std, b = nonneg_logistic(Zs[:, keep], y, penalty)
        if not (w_std > 0).any():
            keep, w_std, b = [int(np.argmax(single))], np.ones(1), 0.0
    weights = w_std / sd[keep] if how in ("stack", "average") else w_std
    comb = S[:, keep] @ weights + b
    if calibrate:
        a, c = platt(comb, y)
        weights, b, comb = a * weights, a * b + c, a * comb + c
    nz = weights > 0
    chosen = [cands[i] for i, z in zip(keep, nz, strict=True) if z]
    return {
        "settings": chosen,
        "weights": [float(w) for w in weights[nz]],
        "bias": float(b),
        "oof": comb,
        "cv_auc": float(roc_auc_score(y, comb)),
        "best_single": float(single.max()),
    }


def nonneg_logistic(Z: np.ndarray, y: np.ndarray, penalty: float) -> tuple[np.ndarray, float]:
    """Weights w >= 0 and a free intercept b minimising the mean log-loss of P(stable) =
    sigmoid(b + Z w) plus ``penalty`` x |w|^2 (L-BFGS-B; deterministic)."""
    from scipy.optimize import minimize

    n, m = Z.shape
    t = 2.0 * y - 1.0  # +1 stable, -1 unstable

    def f(theta: np.ndarray) -> tuple[float, np.ndarray]:
        w, b = theta[:m], theta[m]
        margin = t * (Z @ w + b)
        loss = np.logaddexp(0.0, -margin)
        r = -t * sigmoid(-margin) / n  # d loss / d (Z w + b), per row
        grad = np.concatenate([Z.T @ r + 2.0 * penalty * w, [r.sum()]])
        return float(loss.mean() + penalty * w @ w), grad

    x0 = np.zeros(m + 1)
    res = minimize(
        f,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, None)] * m + [(None, None)],
        options={"maxiter": 500},
    )
    return np.asarray(res.x[:m]), float(res.x[m])


def platt(s: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(a, c) of P(stable) = sigmoid(a s + c) by maximum likelihood, a kept > 0 (a ranking is
    never reversed: a flat or inverted score keeps its scale, a = 1)."""
    sd = float(s.std()) or 1.0
    z = s / sd
    w, c = nonneg_logistic(z[:, None], y, 1e-6)
    a = float(w[0]) / sd
    return (a, c) if a > 0 else (1.0, 0.0)


def sigmoid(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.exp(-np.logaddexp(0.0, -x))
    return out
