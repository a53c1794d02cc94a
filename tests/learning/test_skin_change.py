"""The skin's change in the stability vector (agpt.layout.SKIN_CHANGE): the runtime pipeline
and the offline features agree tick for tick, the feature reads a shaken skin and not a still
one, the layout follows the model's width, and the controller builds its pipeline from the
stability model it is given."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from agpt.core import ModelError
from agpt.features import SKIN_REL_NOISE, SKIN_VAR0, FeaturePipeline, features_from_log
from agpt.hardware.tactile import Calibration
from agpt.layout import LAYOUT, LAYOUT_SKIN, SKIN_CHANGE, SKIN_WINDOW, stability_layout
from agpt.learning.fit import pressure_columns


def _episode(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    counts = rng.integers(0, 4000, size=(n, 32))
    counts[n // 2 :] = counts[n // 2]  # a still second half
    opening = rng.uniform(300, 700, size=n).round()
    pose = rng.normal(size=(n, 7))
    return counts, opening, pose


def test_the_pipeline_and_the_offline_features_agree_tick_for_tick() -> None:
    rng = np.random.default_rng(0)
    cal = Calibration(np.full(32, 50.0), np.full(32, 0.5), np.full(32, 3.0))
    pipe = FeaturePipeline(cal, layout=LAYOUT_SKIN)
    assert pipe.stability_x.shape == (42,)
    for n in (9, 13):  # two episodes: reset() starts the window and the deltas again
        counts, opening, pose = _episode(rng, n)
        stab, pol, grasp = features_from_log(counts, opening, pose, cal, layout=LAYOUT_SKIN)
        plain, _, _ = features_from_log(counts, opening, pose, cal)
        assert stab.shape == (n, 42) and np.array_equal(stab[:, :40], plain)
        pipe.reset()
        for k in range(n):
            pipe.update(counts[k], float(opening[k]), pose[k])
            np.testing.assert_allclose(pipe.stability_x, stab[k], rtol=1e-12, atol=1e-12)
            np.testing.assert_array_equal(pipe.policy_x, pol[k])
            np.testing.assert_array_equal(pipe.grasp_x, grasp[k])


def test_the_skin_change_reads_a_shaken_skin_and_not_a_still_one() -> None:
    rng = np.random.default_rng(1)
    counts, opening, pose = _episode(rng, 12)
    cal = Calibration.identity(32)
    stab, _, _ = features_from_log(counts, opening, pose, cal, layout=LAYOUT_SKIN)
    change, most = stab[:, 40], stab[:, 41]
    assert change[0] == 0.0  # no previous frame
    s, ds = counts[3].astype(float), (counts[3] - counts[2]).astype(float)
    expected = math.log1p(float(np.mean(ds**2 / (SKIN_VAR0 + (SKIN_REL_NOISE * s) ** 2))))
    assert change[3] == pytest.approx(expected, rel=1e-12)
    assert change[1:6].min() > 5.0  # random counts: a violently shaken skin
    assert np.all(change[7:] == 0.0)  # the still half (its first tick still changes)
    # The running maximum holds a shake for SKIN_WINDOW ticks, this one included.
    k = 6
    assert most[k + SKIN_WINDOW - 1] == pytest.approx(change[k:].max())
    assert most[k + SKIN_WINDOW] == 0.0


def test_the_layout_follows_the_models_width() -> None:
    assert stability_layout(40) == LAYOUT and not LAYOUT.skin_change
    assert stability_layout(42) == LAYOUT_SKIN and LAYOUT_SKIN.skin_change
    assert LAYOUT_SKIN.stability_features[-2:] == SKIN_CHANGE
    assert LAYOUT_SKIN.stability_features[:40] == LAYOUT.stability_features
    with pytest.raises(ValueError, match="41 inputs fits no layout"):
        stability_layout(41)
    assert pressure_columns(42) == pressure_columns(40) == tuple(range(32))
    with pytest.raises(ValueError, match="compress_columns"):
        pressure_columns(72)


def _models_with(tmp: Path, stability_file: Path) -> Path:
    from agpt.core import MODELS_DIR

    d = tmp / "models"
    d.mkdir()
    for name in ("adaptation.safetensors", "initial_grasp.safetensors"):
        shutil.copy(MODELS_DIR / name, d / name)
    shutil.copy(stability_file, d / "stability.safetensors")
    return d


def _fitted_on(d: int, features: list[str] | None, path: Path) -> Path:
    from agpt.learning.stability import StabilityEstimator

    rng = np.random.default_rng(2)
    x = rng.normal(size=(200, d))
    y = (x[:, 0] + 0.3 * rng.normal(size=200) > 0).astype(int)
    est = StabilityEstimator(mode="ratio").fit(x, y)
    est.save(path, features=features)
    return path


def test_the_controller_reads_the_skin_change_when_its_model_asks(tmp_path: Path) -> None:
    from agpt.control.episode import SimEpisode, load_engine, make_sim
    from agpt.control.loop import Controller

    skin = _fitted_on(42, list(LAYOUT_SKIN.stability_features), tmp_path / "skin.safetensors")
    engine = load_engine(_models_with(tmp_path, skin))
    assert engine.stability.dim == 42
    _, backend = make_sim(SimEpisode(object_name="perfume"))
    ctrl = Controller(backend, engine)
    assert ctrl.features.layout == LAYOUT_SKIN and ctrl.features.stability_x.shape == (42,)

    # 42 inputs under other names: a model of another layout, refused with the file named.
    other = _fitted_on(42, None, tmp_path / "other.safetensors")
    (tmp_path / "models" / "stability.safetensors").unlink()
    shutil.copy(other, tmp_path / "models" / "stability.safetensors")
    with pytest.raises(ModelError, match=r"stability\.safetensors: its features"):
        load_engine(tmp_path / "models")


def test_the_pipeline_with_the_skin_change_retains_no_memory() -> None:
    import tracemalloc

    rng = np.random.default_rng(3)
    counts, opening, pose = _episode(rng, 64)
    pipe = FeaturePipeline(Calibration.identity(32), layout=LAYOUT_SKIN)
    for k in range(64):  # warm up: every buffer made
        pipe.update(counts[k], float(opening[k]), pose[k])
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(20):
            for k in range(64):
                pipe.update(counts[k], float(opening[k]), pose[k])
        now = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    # What is kept, as the controller's own tick-memory test measures it. (A bound on the peak
    # cannot tell an array made per tick from numpy's reductions, whose iterator buffers come
    # and go inside mean() and max(): about 0.9 kB each, measured.)
    assert now - before < 1024, f"{now - before} bytes retained over 1280 updates"
