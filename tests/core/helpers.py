"""Builders of reference models for the parity tests (scikit-learn and PyTorch sides)."""

from __future__ import annotations

from typing import Any

import numpy as np


def random_spd(rng: np.random.Generator, d: int, condition: float) -> np.ndarray:
    """A random symmetric positive definite matrix with the given condition number."""
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    eig = np.geomspace(1.0, condition, d) * rng.uniform(0.5, 2.0)
    return (q * eig) @ q.T


def synthetic_gmm(k: int, d: int, seed: int, condition: float = 1e3) -> Any:
    """A GaussianMixture with set parameters (no fitting): any K, d, conditioning."""
    from sklearn.mixture import GaussianMixture
    from sklearn.mixture._gaussian_mixture import _compute_precision_cholesky

    rng = np.random.default_rng(seed)
    gmm = GaussianMixture(n_components=k, covariance_type="full")
    w = rng.uniform(0.2, 1.0, size=k)
    gmm.weights_ = w / w.sum()
    gmm.means_ = rng.normal(scale=3.0, size=(k, d))
    gmm.covariances_ = np.stack([random_spd(rng, d, condition) for _ in range(k)])
    gmm.precisions_cholesky_ = _compute_precision_cholesky(gmm.covariances_, "full")
    gmm.precisions_ = np.stack([u @ u.T for u in gmm.precisions_cholesky_])
    gmm.converged_ = True
    gmm.n_iter_ = 0
    gmm.lower_bound_ = 0.0
    gmm.n_features_in_ = d
    return gmm


def samples_near(gmm: Any, n: int, seed: int) -> np.ndarray:
    """Points drawn from the mixture plus a few far away (tails matter for the log-sum-exp)."""
    rng = np.random.default_rng(seed)
    # Drawn with our own generator: GaussianMixture.sample uses the estimator's random_state
    # (None here), which made the golden vectors differ at every regeneration.
    comp = rng.choice(len(gmm.weights_), size=n, p=gmm.weights_)
    x = np.stack([rng.multivariate_normal(gmm.means_[c], gmm.covariances_[c]) for c in comp])
    far = rng.normal(scale=20.0, size=(max(2, n // 10), x.shape[1]))
    return np.ascontiguousarray(np.vstack([x, far]))


def assert_rel_close(actual: np.ndarray, expected: np.ndarray, rel: float) -> None:
    """|a - e| <= rel * max(1, |e|) elementwise."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    err = np.abs(actual - expected) / np.maximum(1.0, np.abs(expected))
    worst = int(np.argmax(err))
    assert err.max() <= rel, (
        f"relative error {err.max():.3e} at {worst}: {actual.flat[worst]} vs {expected.flat[worst]}"
    )


def randomise_weights(module: Any, seed: int) -> None:
    """Non-trivial weights everywhere (LayerNorm gains and biases included), seeded: the parity
    tests and tools/make_golden.py's golden networks."""
    import torch

    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(
                torch.randn(p.shape, generator=g)
                * (0.5 if p.ndim == 1 else 1.0 / p.shape[-1] ** 0.5)
            )
