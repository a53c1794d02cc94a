"""The input stages of the stability estimator: raw features -> what a mixture sees.

log1p of the pressure columns, a knot map (quantiles that Gaussianise each feature, or the binned
log-odds of stable), standardisation and a learned linear projection -- the same arithmetic the
C++ core applies to the ``input.*`` tensors of a model file (docs/model_files.md) -- and the
Gaussian-mixture fit every member uses. :mod:`agpt.learning.stability` explains why each is there.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

PROJECTIONS = ("none", "pca", "pls", "discriminant")
COMPRESSIONS = ("none", "log1p", "quantile", "woe")


@dataclass(frozen=True)
class Settings:
    """One candidate of the model selection: an input transform and a mixture."""

    #: none | log1p (the compress_columns) | quantile (every feature Gaussianised) | woe (every
    #: feature mapped to its binned log-odds of stable on the training rows)
    compress: str = "none"
    projection: str = "none"
    n_projection: int = 0
    n_components: int = 2
    reg_covar: float = 1e-3
    covariance_type: str = "full"

    def label(self) -> str:
        proj = "none" if self.projection == "none" else f"{self.projection}{self.n_projection}"
        return (
            f"compress={self.compress} projection={proj} K={self.n_components} "
            f"reg={self.reg_covar:g} cov={self.covariance_type}"
        )

    def transform(self) -> tuple[str, str, int]:
        return (self.compress, self.projection, self.n_projection)


@dataclass
class InputStage:
    """Raw features -> what a mixture sees: log1p of the pressure columns (c > 0), the knot map
    (quantile or woe), standardisation, the projection. The core computes the same
    (``input.*`` tensors, or ``stage{j}.input.*`` in an ensemble file)."""

    log1p_scale: np.ndarray  # [d], 0 = not compressed
    quantile_x: np.ndarray | None  # [d, q]
    quantile_z: np.ndarray | None
    mean: np.ndarray  # [d]
    scale: np.ndarray  # [d]
    projection: np.ndarray | None  # [p, d]

    def compress(self, X: np.ndarray) -> np.ndarray:
        c = self.log1p_scale
        if c.any():
            on = c > 0
            X = X.copy()
            X[:, on] = np.log1p(np.maximum(X[:, on], 0.0) / c[on])
        if self.quantile_x is not None and self.quantile_z is not None:
            X = apply_quantiles(X, self.quantile_x, self.quantile_z)
        return X

    def apply(self, X: np.ndarray) -> np.ndarray:
        out: np.ndarray = (self.compress(X) - self.mean) / self.scale
        if self.projection is not None:
            out = out @ self.projection.T
        return out

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])


@dataclass
class Member:
    """One mixture (density) or pair (ratio) on an input stage, with its weight in the sum."""

    stage: int
    stable: Any
    unstable: Any | None
    weight: float
    settings: Settings

    def score(self, Z: np.ndarray) -> np.ndarray:
        s: np.ndarray = self.stable.score_samples(Z)
        if self.unstable is not None:
            s = s - self.unstable.score_samples(Z)
        return s


def fit_gmm(
    data: np.ndarray,
    n_components: int,
    covariance_type: str,
    reg_covar: float,
    max_iter: int = 100,
    init_params: str = "kmeans",
    random_state: int = 0,
) -> Any:
    """A scikit-learn GaussianMixture fitted on data (ConvergenceWarning silenced)."""
    from sklearn.mixture import GaussianMixture

    m = GaussianMixture(
        n_components=min(n_components, data.shape[0]),
        covariance_type=covariance_type,
        max_iter=max_iter,
        init_params=init_params,
        reg_covar=reg_covar,
        random_state=random_state,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning is reported through metrics
        return m.fit(data)


def fit_quantiles(X: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Knots (qx, qz) [d, q] that Gaussianise each column of X: qx = the empirical quantiles at
    p_j = (j + 1/2) / q, qz = the standard-normal quantiles there. Tied knots (a value held by
    many samples) share the mean of their qz, so the map is continuous and a tied value lands in
    the middle of its probability mass."""
    from scipy.stats import norm

    if q < 2:
        raise ValueError(f"quantiles={q}: need at least 2 knots")
    probs = (np.arange(q) + 0.5) / q
    qx = np.quantile(X, probs, axis=0).T.copy()  # [d, q]
    z = norm.ppf(probs)
    qz = np.tile(z, (X.shape[1], 1))
    for i in range(X.shape[1]):
        row = qx[i]
        start = 0
        for j in range(1, q + 1):
            if j == q or row[j] != row[start]:
                if j - start > 1:
                    qz[i, start:j] = z[start:j].mean()
                start = j
    return np.ascontiguousarray(qx), np.ascontiguousarray(qz)


def fit_log_odds(
    X: np.ndarray, y: np.ndarray, bins: int, prior: float
) -> tuple[np.ndarray, np.ndarray]:
    """Knots (qx, qz) [d, bins] that map each feature to its log-odds of stable: qx = the
    quantile knots of :func:`fit_quantiles`, qz[i, j] = log((stable + prior) / (unstable +
    prior)) over the training rows nearest to knot j (tied knots pool their rows). The weight
    of evidence of credit scoring: a supervised, per-feature, piecewise-linear map (the core's
    quantile map with other knot values)."""
    if prior <= 0:
        raise ValueError(f"woe_prior={prior}: must be positive")
    qx, _ = fit_quantiles(X, bins)
    qz = np.zeros_like(qx)
    stable = y == 1
    for i in range(X.shape[1]):
        kx = qx[i]
        seg = np.searchsorted((kx[1:] + kx[:-1]) / 2, X[:, i])  # the nearest knot
        a = np.bincount(seg[stable], minlength=bins).astype(np.float64)
        b = np.bincount(seg[~stable], minlength=bins).astype(np.float64)
        start = 0
        for j in range(1, bins + 1):  # tied knots: every member gets the pooled counts
            if j == bins or kx[j] != kx[start]:
                a[start:j], b[start:j] = a[start:j].sum(), b[start:j].sum()
                start = j
        qz[i] = np.log((a + prior) / (b + prior))
    return np.ascontiguousarray(qx), np.ascontiguousarray(qz)


def apply_quantiles(X: np.ndarray, qx: np.ndarray, qz: np.ndarray) -> np.ndarray:
    """The core's quantile map, column by column: qz[i, 0] up to qx[i, 0], qz[i, -1] from
    qx[i, -1] on, linear inside the segment that starts at the last knot <= x (the same
    arithmetic as cpp/src/gmm.cpp, so the two agree to rounding)."""
    out = np.empty_like(X, dtype=np.float64)
    q = qx.shape[1]
    for i in range(X.shape[1]):
        kx, kz, v = qx[i], qz[i], X[:, i]
        j = np.clip(np.searchsorted(kx, v, side="right") - 1, 0, q - 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            inner = kz[j] + (v - kx[j]) * (kz[j + 1] - kz[j]) / (kx[j + 1] - kx[j])
        out[:, i] = np.where(v <= kx[0], kz[0], np.where(v >= kx[-1], kz[-1], inner))
    return out


def fit_projection(Z: np.ndarray, y: np.ndarray, kind: str, p: int) -> np.ndarray:
    """A learned linear map P [p, d] of standardised features Z [n, d]; each row scaled so the
    projected training data has unit variance.

    ``pca``: the p leading principal directions (whitened PCA). ``pls``: p partial least squares
    directions on the labels. ``discriminant``: the LDA direction and the p - 1 directions along
    which the stable and unstable covariances differ most (generalised eigenvectors of the two,
    by |log eigenvalue|: where a ratio of Gaussians separates the classes by spread)."""
    import scipy.linalg as sl

    n, d = Z.shape
    p = max(1, min(p, d))
    if kind == "pca":
        _, V = np.linalg.eigh(np.cov(Z, rowvar=False))
        W = V[:, ::-1][:, :p]
    elif kind == "pls":
        from sklearn.cross_decomposition import PLSRegression

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            W = PLSRegression(n_components=min(p, n - 1), scale=False).fit(Z, y).x_rotations_
    elif kind == "discriminant":
        shrink = 0.1 * np.eye(d)
        s1 = np.cov(Z[y == 1], rowvar=False) + shrink
        s0 = np.cov(Z[y == 0], rowvar=False) + shrink
        lda = np.linalg.solve((s1 + s0) / 2, Z[y == 1].mean(axis=0) - Z[y == 0].mean(axis=0))
        ev, V = sl.eigh(s1, s0)
        order = np.argsort(-np.abs(np.log(ev)))[: p - 1]
        W = np.column_stack([lda, V[:, order]])
    else:
        raise ValueError(f"projection={kind!r}: expected one of {PROJECTIONS[1:]}")
    sd = (Z @ W).std(axis=0)
    W = W / np.where(sd > 1e-12, sd, 1.0)
    return np.ascontiguousarray(W.T)
