"""agpt-train end to end on a tiny dataset: report written, exports load into the core and
reproduce the training-side predictions (1e-9 mixtures, 1e-5 networks), bad data refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
torch = pytest.importorskip("torch")

from agpt.cli.train import main  # noqa: E402
from agpt.core import load_adaptation, load_initial_grasp, load_stability  # noqa: E402
from agpt.demo.datasets import DatasetConfig, build_datasets  # noqa: E402
from agpt.learning.train import (  # noqa: E402
    TrainConfig,
    TrainingDataError,
    load_episode_features,
    load_sets,
    load_train_config,
    train_all,
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds")
    build_datasets(out, DatasetConfig(n_trials=12, seed=3), workers=2)
    return out


def _tiny_cfg() -> TrainConfig:
    cfg = load_train_config(
        None,
        ["grasp.epochs=3", "adaptation.epochs=1", "val_objects=2", "stability.mode=auto"],
    )
    return cfg


def test_train_all_exports_and_core_reproduces(tiny: Path, tmp_path: Path) -> None:
    out, rep = tmp_path / "models", tmp_path / "report"
    report = train_all(_tiny_cfg(), tiny, out, rep)
    for name in ("report.md", "report.json", "training.png", "per_object.png"):
        assert (rep / name).is_file(), name
    js = json.loads((rep / "report.json").read_text())
    assert set(js["stability"]["modes"]) == {"density", "ratio"}
    assert "random_forest" in js["stability"]
    assert report["train_seconds_total"] > 0

    # The exported files, scored by the C++ core, give what the training side computes.
    feats = load_episode_features(tiny)
    sets = load_sets(tiny, feats, 32)
    stab = load_stability(out / "stability.safetensors")
    grasp = load_initial_grasp(out / "initial_grasp.safetensors")
    policy = load_adaptation(out / "adaptation.safetensors")
    assert not stab.is_placeholder and stab.metadata["agpt.data_hash"].startswith("sha256:")

    # Rebuild the training-side scorer from the same file through scikit-learn arithmetic.
    from safetensors.numpy import load_file
    from sklearn.mixture import GaussianMixture

    t = load_file(str(out / "stability.safetensors"))

    def gmm(prefix: str) -> GaussianMixture:
        g = GaussianMixture(n_components=len(t[f"{prefix}.weights"]), covariance_type="full")
        g.weights_, g.means_ = t[f"{prefix}.weights"], t[f"{prefix}.means"]
        g.precisions_cholesky_ = t[f"{prefix}.precisions_cholesky"]
        return g

    # The file compresses the taxels (input.log1p_scale) before it standardises.
    c = t["input.log1p_scale"]
    assert (c[:32] > 0).all() and not c[32:].any()
    x = sets.stab_x.copy()
    x[:, :32] = np.log1p(np.maximum(x[:, :32], 0.0) / c[:32])
    z = (x - t["input.mean"]) / t["input.scale"]
    ref = gmm("stable").score_samples(z)
    if stab.mode == "ratio":
        ref = ref - gmm("unstable").score_samples(z)
    got = stab.score_batch(np.ascontiguousarray(sets.stab_x))
    assert np.max(np.abs(got - ref) / np.maximum(1.0, np.abs(ref))) <= 1e-9

    # Networks: the C++ core against the torch modules rebuilt from the same files.
    from agpt.learning.nets import AttentionConfig, AttentionPolicyNet, InitialGraspMlp, MlpConfig

    g_t = load_file(str(out / "initial_grasp.safetensors"))
    assert "output.skip" in g_t  # the default: the squeeze past the contact opening
    net = InitialGraspMlp(MlpConfig(d_in=33, hidden=(64, 64), skip_input=32)).eval()
    names = {
        "input.mean": "in_mean",
        "input.scale": "in_scale",
        "output.mean": "out_mean",
        "output.scale": "out_scale",
        "output.skip": "out_skip",
    }
    net.load_state_dict({names.get(k, k): torch.from_numpy(v) for k, v in g_t.items()})
    with torch.no_grad():
        ref_g = net(torch.from_numpy(sets.grasp_x)).numpy()[:, 0]
    got_g = np.array([grasp.predict(x)[0] for x in sets.grasp_x])
    assert np.max(np.abs(got_g - ref_g) / np.maximum(1.0, np.abs(ref_g))) <= 1e-5

    a_t = load_file(str(out / "adaptation.safetensors"))
    pnet = AttentionPolicyNet(AttentionConfig()).eval()
    pnet.load_state_dict({names.get(k, k): torch.from_numpy(v) for k, v in a_t.items()})
    w = sets.adapt_w[:20]
    with torch.no_grad():
        ref_a = pnet.forward_last(torch.from_numpy(w)).numpy()
    got_a = np.array([policy.forward(np.ascontiguousarray(x)) for x in w])
    assert np.max(np.abs(got_a - ref_a) / np.maximum(1.0, np.abs(ref_a))) <= 1e-5


def test_missing_or_wrong_dataset_is_refused_and_nothing_written(
    tmp_path: Path, tiny: Path
) -> None:
    out = tmp_path / "models"
    with pytest.raises(TrainingDataError, match="episodes"):
        train_all(_tiny_cfg(), tmp_path / "nope", out, tmp_path / "r")
    assert not out.exists()
    broken = tmp_path / "broken"
    shutil.copytree(tiny, broken)
    meta = broken / "stability" / "meta.json"
    m = json.loads(meta.read_text())
    m["schema_version"] = 99
    meta.write_text(json.dumps(m))
    with pytest.raises(TrainingDataError, match="stability"):
        train_all(_tiny_cfg(), broken, out, tmp_path / "r")
    assert not out.exists()


def test_cli_errors_are_clear(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--data", str(tmp_path), "--out", str(tmp_path / "m")]) == 2
    assert "agpt-train: error:" in capsys.readouterr().err
    assert main(["--data", str(tmp_path), "--set", "grasp.nope=1"]) == 2
    assert "unknown field 'grasp.nope'" in capsys.readouterr().err


def test_single_class_and_nan_are_refused() -> None:
    from agpt.learning.fit import GraspTrainConfig, fit_initial_grasp
    from agpt.learning.stability import StabilityEstimator

    with pytest.raises(ValueError, match="unstable samples"):
        StabilityEstimator().fit(np.ones((20, 3)) + np.arange(20)[:, None], np.ones(20))
    x = np.ones((10, 33), np.float32)
    x[4, 2] = np.nan
    with pytest.raises(ValueError, match="row 4"):
        fit_initial_grasp(x, np.ones(10), np.arange(10), GraspTrainConfig(epochs=1))


def test_slipping_negatives_option(tiny: Path, tmp_path: Path) -> None:
    feats = load_episode_features(tiny)
    paper = load_sets(tiny, feats, 32)
    slipping = load_sets(tiny, feats, 32, negatives="slipping", slip_mm_s=1.0)
    assert (slipping.stab_y == 1).sum() == (paper.stab_y == 1).sum()
    assert 0 < (slipping.stab_y == 0).sum() < (paper.stab_y == 0).sum()
    with pytest.raises(TrainingDataError, match="expected paper or slipping"):
        load_sets(tiny, feats, 32, negatives="maybe")


def test_contact_tick_is_the_controllers_contact_rule() -> None:
    from agpt.learning.train import contact_tick

    g = np.zeros((12, 33), np.float32)
    g[3:, :16] = 20.0  # pad 0 over 150 counts (16 x 20) from tick 3 ...
    g[5, 16:32] = 20.0  # ... pad 1 for one tick only (a run of 1 resets) ...
    g[7:, 16:32] = 20.0  # ... then from tick 7: both pads from 7, the second tick is 8
    assert contact_tick(g, 0, 150.0, 2) == 8
    assert contact_tick(g, 0, 150.0, 1) == 5
    assert contact_tick(g, 9, 150.0, 2) == 10
    assert contact_tick(g, 0, 1000.0, 2) is None


def test_training_contact_rule_matches_the_controllers_defaults() -> None:
    from agpt.control.config import ControllerConfig
    from agpt.learning.fit import GraspTrainConfig

    g, c = GraspTrainConfig(), ControllerConfig()
    assert (g.contact_counts, g.contact_ticks) == (c.contact_counts, c.contact_ticks)


def test_skin_change_trains_a_model_the_controller_reads(tiny: Path, tmp_path: Path) -> None:
    """stability.skin_change: the stability vector gains the skin's change (42 features), the
    exported file names them, and the controller's engine loads it with that layout."""
    from agpt.control.episode import load_engine
    from agpt.layout import LAYOUT_SKIN

    plain = load_episode_features(tiny)
    skin = load_episode_features(tiny, layout=LAYOUT_SKIN)
    for e, x in plain.stability.items():
        assert skin.stability[e].shape == (len(x), 42)
        assert np.array_equal(skin.stability[e][:, :40], x)
    cfg = load_train_config(
        None,
        ["grasp.epochs=1", "adaptation.epochs=1", "val_objects=2", "stability.skin_change=true"],
    )
    out = tmp_path / "models"
    train_all(cfg, tiny, out, tmp_path / "report")
    stab = load_stability(out / "stability.safetensors")
    assert stab.dim == 42 and list(stab.features or []) == list(LAYOUT_SKIN.stability_features)
    assert "skin's change" in (tmp_path / "report" / "report.md").read_text()
    assert load_engine(out).stability.dim == 42
