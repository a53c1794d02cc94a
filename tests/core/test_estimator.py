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


# -- quantile map, projection, model selection (format version 3) ------------------------------
@pytest.mark.parametrize(
    ("projection", "quantiles", "mode"),
    [
        ("pca", 0, "ratio"),
        ("pls", 12, "ratio"),
        ("discriminant", 12, "density"),
        ("none", 12, "ratio"),
    ],
)
def test_projection_and_quantiles_score_the_same_in_core(
    tmp_path: Path, projection: str, quantiles: int, mode: str
) -> None:
    X, y, groups = _data(12)
    X[:40, 3] = 250.0  # a value many rows hold: tied quantile knots
    est = StabilityEstimator(
        mode=mode,  # type: ignore[arg-type]
        projection=projection,
        n_projection=4,
        quantiles=quantiles,
        compress_columns=(0, 1),
    ).fit(X, y, groups=groups)
    path = est.save(tmp_path / "s.safetensors")
    core = load_stability(path)
    assert core.metadata["agpt.format_version"] == "3"
    assert core.native.has_projection == (projection != "none")
    assert core.native.has_quantiles == (quantiles > 0)
    assert core.native.mixture_dim == (4 if projection != "none" else 12)
    assert core.dim == 12
    far = np.vstack([X, X[:5] * 100.0, X[:5] * -3.0])  # beyond the knots at both ends
    assert_rel_close(core.score_batch(np.ascontiguousarray(far)), est.score(far), 1e-9)


def test_files_without_the_new_stages_stay_version_2(tmp_path: Path) -> None:
    X, y, groups = _data(6)
    est = StabilityEstimator(mode="ratio", compress_columns=(0,)).fit(X, y, groups=groups)
    assert (
        load_stability(est.save(tmp_path / "s.safetensors")).metadata["agpt.format_version"] == "2"
    )


def test_a_projected_file_claiming_version_2_is_refused(tmp_path: Path) -> None:
    """A version-2 core would ignore input.projection; the file must say 3, or be refused."""
    from safetensors.numpy import load_file, save_file

    from agpt.core import ModelError, native
    from agpt.core.models import read_metadata

    X, y, _ = _data(8)
    path = (
        StabilityEstimator(mode="ratio", projection="pls", n_projection=3)
        .fit(X, y)
        .save(tmp_path / "s.safetensors")
    )
    tensors, meta = load_file(str(path)), read_metadata(path)
    assert meta["agpt.format_version"] == "3" and native.MODEL_FORMAT_VERSION == 4
    meta["agpt.format_version"] = "2"
    save_file(tensors, str(path), metadata=meta)
    with pytest.raises(ModelError, match=r"input\.projection.*needs agpt\.format_version 3"):
        load_stability(path)


def _small_grid(**kw: object) -> object:
    from agpt.learning.stability import SelectGrid

    base = {
        "compressions": ("none", "quantile"),
        "projections": (("none", 0), ("pls", 3)),
        "screen": ((1, 0.1, "full"),),
        "top_transforms": 2,
        "n_components": (1, 2),
        "reg_covar": (0.1, 1.0),
        "covariance_types": ("full",),
    }
    base.update(kw)
    return SelectGrid(**base)  # type: ignore[arg-type]


def test_selection_stacks_grouped_cv_candidates_and_core_agrees(tmp_path: Path) -> None:
    X, y, groups = _data(10, n=400)
    grid = _small_grid(combine="stack")
    est = StabilityEstimator(
        mode="auto", select=True, select_folds=3, select_grid=grid, select_seconds=1e9
    ).fit(X, y, groups=groups)  # type: ignore[arg-type]
    sel = est.selection_
    assert sel["grouped"] and sel["folds"] == 3
    # Screen: 2 x 2 transforms; then the 2 x 2 mixture grid on the 2 best.
    assert len(sel["tried"]) == 4 + 2 * 4 - 2
    assert est.mode_ == sel["mode"] and set(sel["cv_auc_by_mode"]) == {"density", "ratio"}
    assert 1 <= len(est.members_) <= grid.max_members  # type: ignore[attr-defined]
    assert all(m.weight > 0 for m in est.members_)
    assert len(sel["members"]) == len(est.members_)
    # The combination is fitted on the out-of-fold scores: it is at least as good there as the
    # best single candidate, up to the penalty.
    assert sel["cv_auc"] >= sel["best_single_cv_auc"] - 0.01
    # Deterministic: the same data give the same model.
    again = StabilityEstimator(
        mode="auto", select=True, select_folds=3, select_grid=grid, select_seconds=1e9
    ).fit(X, y, groups=groups)  # type: ignore[arg-type]
    assert again.selection_["label"] == sel["label"]
    np.testing.assert_array_equal(again.score(X), est.score(X))
    core = load_stability(est.save(tmp_path / "s.safetensors"))
    assert core.metadata["agpt.format_version"] == "4"
    assert core.native.n_members == len(est.members_)
    assert core.native.n_stages == len(est.stages_)
    assert core.native.bias == est.bias_
    assert core.threshold == est.threshold
    far = np.vstack([X, X[:5] * 50.0, X[:5] * -2.0])
    assert_rel_close(core.score_batch(np.ascontiguousarray(far)), est.score(far), 1e-9)
    assert core.metrics["selection"]["label"] == sel["label"]


HOWS = ("stack", "best", "average")


def test_auto_combine_picks_the_cross_validated_best_way_and_mode() -> None:
    """combine="auto" (the default) cross-validates the combining itself: for each mode, the
    stack, the single best candidate and the average are chosen on the other folds' out-of-fold
    scores and scored on the fold's; the pair with the higher AUC is the one fitted."""
    X, y, groups = _data(10, n=400)
    est = StabilityEstimator(
        mode="auto", select=True, select_folds=3, select_grid=_small_grid(), select_seconds=1e9
    ).fit(X, y, groups=groups)
    sel = est.selection_
    honest = sel["combine_cv_auc"]
    assert set(honest) == {f"{m} {h}" for m in ("density", "ratio") for h in HOWS}
    assert all(0.5 < v <= 1.0 for v in honest.values())
    assert f"{sel['mode']} {sel['combine']}" == max(honest, key=honest.get)
    # The model fitted is the one that way gives when it is asked for, and the figures of a
    # way do not depend on which other ways are tried.
    forced = {}
    for how in HOWS:
        forced[how] = StabilityEstimator(
            mode="auto",
            select=True,
            select_folds=3,
            select_grid=_small_grid(combine=how),
            select_seconds=1e9,
        ).fit(X, y, groups=groups)
        fsel = forced[how].selection_
        assert set(fsel["combine_cv_auc"]) == {f"density {how}", f"ratio {how}"}
        assert fsel["combine"] == how
        for key, v in fsel["combine_cv_auc"].items():
            assert v == pytest.approx(honest[key], abs=1e-12)
    assert len(forced["best"].members_) == 1
    # The average: the best candidate of each transform (here the 2 x 2 transforms, fewer
    # than max_members), equal weights on the standardised scores.
    avg = forced["average"]
    labels = [m["label"].split(" K=")[0] for m in avg.selection_["members"]]
    assert len(labels) == len(set(labels)) == 4
    assert len(avg.stages_) == 4
    chosen = forced[sel["combine"]]
    assert chosen.selection_["label"] == sel["label"] and chosen.mode_ == est.mode_
    np.testing.assert_array_equal(chosen.score(X), est.score(X))
    with pytest.raises(ValueError, match=r"select_grid\.combine='mean'"):
        StabilityEstimator(select=True, select_grid=_small_grid(combine="mean")).fit(
            X, y, groups=groups
        )


def test_average_without_platt_keeps_the_mixtures_zero_and_the_ranking() -> None:
    """A table's way (agpt.learning.table.TABLE_GRID): the average, not Platt-scaled. The
    members and their ranking are those of the Platt-scaled average; the score is their equal
    weight sum of standardised scores, with no intercept."""
    from agpt.learning.table import shipped_settings

    grid = shipped_settings(6)["select_grid"]
    assert grid.combine == "average" and not grid.calibrate_average and grid.calibrate
    X, y, groups = _data(6, n=400)
    fits = {
        cal: StabilityEstimator(
            mode="ratio",
            select=True,
            select_folds=3,
            select_grid=_small_grid(combine="average", calibrate_average=cal),
            select_seconds=1e9,
        ).fit(X, y, groups=groups)
        for cal in (True, False)
    }
    raw, platt = fits[False], fits[True]
    assert raw.selection_["calibrated"] is False and platt.selection_["calibrated"] is True
    labels = [[m["label"] for m in f.selection_["members"]] for f in (raw, platt)]
    assert labels[0] == labels[1] and len(labels[0]) > 1
    assert raw.bias_ == 0.0 and platt.bias_ != 0.0
    assert all(m.weight > 0 for m in raw.members_)
    # Platt is a positive affine map of the same sum: the same order of the grasps.
    a, b = np.polyfit(raw.score(X), platt.score(X), 1)
    assert a > 0
    np.testing.assert_allclose(platt.score(X), a * raw.score(X) + b, rtol=1e-9, atol=1e-9)
    # Each threshold is the Youden point of its own out-of-fold scores: the same cut.
    assert platt.threshold == pytest.approx(a * raw.threshold + b, abs=1e-9)
    with pytest.raises(ValueError, match=r"calibrate_average=False needs combine='average'"):
        StabilityEstimator(
            select=True, select_grid=_small_grid(combine="auto", calibrate_average=False)
        ).fit(X, y, groups=groups)


def test_calibrated_selection_scores_are_log_odds() -> None:
    """The combined score is mapped to a log-odds of stable on the out-of-fold scores: about as
    many grasps above 0 as are stable, and a threshold near 0."""
    X, y, groups = _data(6, n=500)
    est = StabilityEstimator(
        mode="ratio", select=True, select_folds=3, select_grid=_small_grid(), select_seconds=1e9
    ).fit(X, y, groups=groups)
    p = 1.0 / (1.0 + np.exp(-est.score(X)))
    assert abs(p.mean() - y.mean()) < 0.1


def test_single_best_selection_without_calibration_is_one_member() -> None:
    X, y, groups = _data(6, n=300)
    grid = _small_grid(combine="best", calibrate=False)
    est = StabilityEstimator(
        mode="ratio", select=True, select_folds=3, select_grid=grid, select_seconds=1e9
    ).fit(X, y, groups=groups)
    assert len(est.members_) == 1 and est.members_[0].weight == 1.0 and est.bias_ == 0.0
    best = max(t["auc_ratio"] for t in est.selection_["tried"])
    assert est.selection_["cv_auc"] == pytest.approx(best)
    assert not est.is_ensemble  # written in the single-mixture layout (format 2 or 3)


def test_ensemble_file_is_version_4_and_refused_when_stamped_older(tmp_path: Path) -> None:
    """A core before the ensemble layout (version 3) would not know stage*/member*/ensemble.*:
    the file says 4, which such a core refuses (cpp/tests/test_models.cpp), and stamped 3 this
    core refuses it too; a version this core does not know is refused as well."""
    from safetensors.numpy import load_file, save_file

    from agpt.core import ModelError, native
    from agpt.core.models import read_metadata

    X, y, groups = _data(8, n=300)
    path = (
        StabilityEstimator(mode="ratio", select=True, select_folds=3, select_grid=_small_grid())
        .fit(X, y, groups=groups)
        .save(tmp_path / "s.safetensors")
    )
    tensors, meta = load_file(str(path)), read_metadata(path)
    assert meta["agpt.format_version"] == "4" and native.MODEL_FORMAT_VERSION == 4
    assert "ensemble.weights" in tensors and "stage0.input.mean" in tensors
    meta["agpt.format_version"] = "3"
    save_file(tensors, str(path), metadata=meta)
    with pytest.raises(ModelError, match=r"needs agpt\.format_version 4, the file says 3"):
        load_stability(path)
    meta["agpt.format_version"] = "5"
    save_file(tensors, str(path), metadata=meta)
    with pytest.raises(ModelError, match="reads versions 1 to 4"):
        load_stability(path)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda t: t.pop("ensemble.bias"), "ensemble.bias"),
        (lambda t: t.update({"ensemble.stage": t["ensemble.stage"] + 7}), "not a stage index"),
        (lambda t: t.update({"ensemble.weights": -t["ensemble.weights"]}), "positive"),
        (lambda t: t.pop("member0.unstable.weights"), "member0.unstable.weights"),
        (lambda t: t.pop("stage0.input.scale"), "stage0.input.scale"),
    ],
)
def test_bad_ensemble_files_name_the_tensor(tmp_path: Path, edit, pattern: str) -> None:
    from safetensors.numpy import load_file, save_file

    from agpt.core import ModelError
    from agpt.core.models import read_metadata

    X, y, groups = _data(8, n=300)
    path = (
        StabilityEstimator(mode="ratio", select=True, select_folds=3, select_grid=_small_grid())
        .fit(X, y, groups=groups)
        .save(tmp_path / "s.safetensors")
    )
    tensors, meta = load_file(str(path)), read_metadata(path)
    edit(tensors)
    save_file(tensors, str(path), metadata=meta)
    with pytest.raises(ModelError, match=pattern):
        load_stability(path)


def test_bad_projection_setting_is_refused() -> None:
    X, y, groups = _data(5)
    with pytest.raises(ValueError, match="projection='lda2'"):
        StabilityEstimator(projection="lda2").fit(X, y, groups=groups)


def test_the_shipped_stability_model_scores_as_its_tensors_say(models_dir: Path) -> None:
    """The shipped file is scored as its tensors say, whichever layout and stages it carries
    (log1p, knot map, projection; one mixture or an ensemble): computed here with numpy and
    scikit-learn arithmetic."""
    from safetensors.numpy import load_file

    path = models_dir / "stability.safetensors"
    t = load_file(str(path))
    core = load_stability(path)
    rng = np.random.default_rng(0)
    x = np.abs(rng.normal(size=(50, core.dim))) * 30.0
    ref = reference_stability_score(t, core.mode, x)
    version = core.metadata["agpt.format_version"]
    if "ensemble.weights" in t:
        assert version == "4"
    else:
        staged = any(k in t for k in ("input.projection", "input.quantile_x"))
        assert version == ("3" if staged else "2")
    assert_rel_close(core.score_batch(x), ref, 1e-9)


def reference_stability_score(t: dict[str, np.ndarray], mode: str, x: np.ndarray) -> np.ndarray:
    """A stability file's score from its tensors alone (numpy + scikit-learn)."""
    from sklearn.mixture import GaussianMixture

    from agpt.learning.stability import apply_quantiles

    def gmm(prefix: str) -> GaussianMixture:
        g = GaussianMixture(n_components=len(t[f"{prefix}.weights"]), covariance_type="full")
        g.weights_, g.means_ = t[f"{prefix}.weights"], t[f"{prefix}.means"]
        g.precisions_cholesky_ = t[f"{prefix}.precisions_cholesky"]
        return g

    def stage(pre: str) -> np.ndarray:
        c = t.get(f"{pre}input.log1p_scale", np.zeros(x.shape[1]))
        xc = x.copy()
        xc[:, c > 0] = np.log1p(np.maximum(x[:, c > 0], 0.0) / c[c > 0])
        if f"{pre}input.quantile_x" in t:
            xc = apply_quantiles(xc, t[f"{pre}input.quantile_x"], t[f"{pre}input.quantile_z"])
        z = (xc - t[f"{pre}input.mean"]) / t[f"{pre}input.scale"]
        if f"{pre}input.projection" in t:
            z = z @ t[f"{pre}input.projection"].T
        return z

    def member(pre: str, z: np.ndarray) -> np.ndarray:
        s: np.ndarray = gmm(f"{pre}stable").score_samples(z)
        if mode == "ratio":
            s = s - gmm(f"{pre}unstable").score_samples(z)
        return s

    if "ensemble.weights" not in t:
        return member("", stage(""))
    out = np.full(len(x), float(t["ensemble.bias"][0]))
    for i, (w, j) in enumerate(zip(t["ensemble.weights"], t["ensemble.stage"], strict=True)):
        out = out + w * member(f"member{i}.", stage(f"stage{int(j)}."))
    return out


def test_log_odds_compression_scores_the_same_in_core(tmp_path: Path) -> None:
    """compress=woe: per-feature binned log-odds (knot values not monotone), through the
    core's quantile map."""
    X, y, groups = _data(9)
    X[:60, 2] = 300.0  # tied knots pool their rows
    one = _small_grid(
        compressions=("woe",),
        projections=(("pls", 3),),
        screen=((2, 0.1, "diag"),),
        n_components=(2,),
        reg_covar=(0.1,),
        covariance_types=("diag",),
    )
    est = StabilityEstimator(mode="ratio", select=True, select_folds=3, select_grid=one).fit(
        X, y, groups=groups
    )
    assert est.settings_ is not None and est.settings_.compress == "woe"
    assert est.quantile_z_ is not None and (np.diff(est.quantile_z_, axis=1) < 0).any()
    core = load_stability(est.save(tmp_path / "s.safetensors"))
    far = np.vstack([X, X[:5] * 50.0, X[:5] * -2.0])
    assert_rel_close(core.score_batch(np.ascontiguousarray(far)), est.score(far), 1e-9)


def test_a_projected_model_runs_in_the_tick_engine(tmp_path: Path, models_dir: Path) -> None:
    """The controller's one call per tick is the same with a format-3 stability model."""
    from agpt.core import TickEngine, load_adaptation, load_initial_grasp

    X, y, groups = _data(40)
    est = StabilityEstimator(mode="ratio", projection="pls", n_projection=6, quantiles=16).fit(
        X, y, groups=groups
    )
    engine = TickEngine(
        load_stability(est.save(tmp_path / "s.safetensors")),
        load_adaptation(models_dir / "adaptation.safetensors"),
        load_initial_grasp(models_dir / "initial_grasp.safetensors"),
    )
    s, p, g, out = engine.buffers()
    for row, ref in zip(X[:10], est.score(X[:10]), strict=True):
        s[:] = row
        engine.tick(s, p, g, out)
        assert_rel_close(out[:2], np.array([ref, ref - est.threshold]), 1e-9)


def test_stability_combine_reaches_the_selection() -> None:
    """agpt-train's stability.combine (with stability.select) is the selection's way."""
    from agpt.learning.fit import StabilityTrainConfig, fit_stability

    X, y, groups = _data(8, n=200)
    for combine in ("best", "stack"):
        cfg = StabilityTrainConfig(select=True, combine=combine, compress="none")
        assert fit_stability(X, y, groups, cfg).selection_["combine"] == combine
    with pytest.raises(ValueError, match=r"select_grid\.combine='mean'"):
        fit_stability(
            X, y, groups, StabilityTrainConfig(select=True, combine="mean", compress="none")
        )
