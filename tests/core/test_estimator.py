"""StabilityEstimator: fit/score/predict/save, the C++ core reproduces it, bad data is refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sklearn")

from agpt.core import load_stability
from agpt.learning.stability import StabilityEstimator
from tests.core.helpers import assert_rel_close


def _data(d: int, n: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two classes that differ in mean and spread; 6 'objects' as groups."""
    rng = np.random.default_rng(seed)
    y = (rng.uniform(size=n) < 0.5).astype(int)
    X = rng.normal(size=(n, d)) * np.where(y[:, None] == 1, 1.0, 2.0)
    X[y == 1, : d // 2] += 1.5
    X = X * np.geomspace(1.0, 500.0, d) + 100.0  # raw-count-like scales
    groups = rng.integers(0, 6, size=n)
    return X, y, groups


@pytest.mark.parametrize("mode", ["density", "ratio", "auto"])
@pytest.mark.parametrize("d", [5, 40])
def test_fit_save_and_core_agree(tmp_path: Path, mode: str, d: int) -> None:
    X, y, groups = _data(d)
    est = StabilityEstimator(mode=mode).fit(X, y, groups=groups)  # type: ignore[arg-type]
    assert est.mode_ in ("density", "ratio")
    if mode != "auto":
        assert est.mode_ == mode
    else:
        assert set(est.validation_auc_) == {"density", "ratio"}
    scores = est.score(X)
    auc_like = (scores[y == 1][:, None] > scores[y == 0][None, :]).mean()
    assert auc_like > 0.8  # separable data is separated
    core = load_stability(est.save(tmp_path / "s.safetensors"))
    assert core.mode == est.mode_
    assert core.threshold == est.threshold
    assert_rel_close(core.score_batch(X), scores, 1e-9)
    assert all(
        core.is_stable(x) == bool(p) for x, p in zip(X[:50], est.predict(X[:50]), strict=True)
    )


def test_density_mode_reports_the_paper_range() -> None:
    X, y, _ = _data(40)
    est = StabilityEstimator(mode="density").fit(X, y)
    choice = est.threshold_choice_
    assert choice is not None and choice.search_range is not None
    lo, hi = choice.search_range
    assert lo <= hi
    if choice.degenerate:
        assert "paper's range" in choice.note
    else:
        assert lo <= est.threshold <= hi


@pytest.mark.parametrize(
    ("X", "y", "pattern"),
    [
        (np.zeros((0, 4)), np.zeros(0), "non-empty"),
        (np.ones((10, 4)), np.ones(10), "unstable samples"),
        (np.ones((10, 4)), np.zeros(10), "stable samples"),
        (np.ones((10, 4)), np.arange(10) % 3, "labels 1"),
        (np.ones((10, 4)), np.ones(9), "shape"),
    ],
)
def test_bad_training_data(X: np.ndarray, y: np.ndarray, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        StabilityEstimator().fit(X, y)


def test_nan_rows_are_refused_and_nothing_is_written(tmp_path: Path) -> None:
    X, y, _ = _data(4, n=40)
    X[7, 2] = np.nan
    with pytest.raises(ValueError, match="row 7"):
        StabilityEstimator().fit(X, y)
    est = StabilityEstimator()
    with pytest.raises(RuntimeError, match="not fitted"):
        est.save(tmp_path / "x.safetensors")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("mode", ["density", "ratio"])
def test_compressed_columns_score_the_same_in_core(tmp_path: Path, mode: str) -> None:
    """log1p compression of chosen columns: stored as input.log1p_scale, applied by the core."""
    X, y, groups = _data(12)
    rng = np.random.default_rng(4)
    X[:, :6] = rng.lognormal(3.0, 1.2, size=(len(y), 6)) * np.where(y[:, None] == 1, 1.0, 3.0)
    X[:3, :6] = -5.0  # calibrated pressure can dip below zero: clamped to 0 before the log
    est = StabilityEstimator(mode=mode, compress_columns=tuple(range(6))).fit(X, y, groups=groups)  # type: ignore[arg-type]
    assert est.log1p_scale_ is not None
    assert (est.log1p_scale_[:6] > 0).all() and not est.log1p_scale_[6:].any()
    positive = X[:, :6][X[:, :6] > 0]
    assert est.log1p_scale_[0] == pytest.approx(0.5 * np.median(positive))
    core = load_stability(est.save(tmp_path / "s.safetensors"))
    assert_rel_close(core.score_batch(np.ascontiguousarray(X)), est.score(X), 1e-9)


def test_compression_helps_on_heavy_tailed_features() -> None:
    """The reason for the option: on log-normal 'pressures' the one-class density ranks better."""
    rng = np.random.default_rng(5)
    n = 1200
    y = (rng.uniform(size=n) < 0.7).astype(int)
    X = rng.lognormal(np.where(y[:, None] == 1, 3.0, 2.2), 1.0, size=(n, 8))
    groups = rng.integers(0, 6, size=n)
    auc = {}
    for cols in ((), tuple(range(8))):
        est = StabilityEstimator(mode="density", compress_columns=cols).fit(X, y, groups=groups)
        s = est.score(X)
        auc[cols] = (s[y == 1][:, None] > s[y == 0][None, :]).mean()
    assert auc[tuple(range(8))] > auc[()] + 0.02, auc


def test_bad_compression_settings_are_refused() -> None:
    X, y, groups = _data(5)
    with pytest.raises(ValueError, match="compress_columns"):
        StabilityEstimator(compress_columns=(7,)).fit(X, y, groups=groups)
    with pytest.raises(ValueError, match="compress_factor"):
        StabilityEstimator(compress_columns=(0,), compress_factor=0.0).fit(X, y, groups=groups)


def test_a_file_with_a_bad_compression_tensor_is_refused(tmp_path: Path) -> None:
    from safetensors.numpy import load_file, save_file

    from agpt.core import ModelError
    from agpt.core.models import read_metadata

    X, y, _ = _data(5)
    path = (
        StabilityEstimator(mode="density", compress_columns=(0, 1))
        .fit(X, y)
        .save(tmp_path / "s.safetensors")
    )
    tensors, meta = load_file(str(path)), read_metadata(path)
    for bad, pattern in (
        (np.array([1.0, -1.0, 0, 0, 0]), "must be finite and >= 0"),
        (np.ones(4), "input.log1p_scale"),
    ):
        tensors["input.log1p_scale"] = bad
        save_file(tensors, str(path), metadata=meta)
        with pytest.raises(ModelError, match=pattern):
            load_stability(path)
