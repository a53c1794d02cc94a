"""The export command: checkpoints and pickled mixtures to model files, atomically."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from agpt.cli.export import main as export_main  # noqa: E402
from agpt.core import load_adaptation, load_initial_grasp, load_stability  # noqa: E402
from agpt.learning.export import write_model_file  # noqa: E402
from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp, save_checkpoint  # noqa: E402
from tests.core.helpers import synthetic_gmm  # noqa: E402


def test_checkpoints_export_and_load(tmp_path: Path) -> None:
    save_checkpoint(InitialGraspMlp(), tmp_path / "g.pt")
    save_checkpoint(AttentionPolicyNet(), tmp_path / "a.pt")
    assert (
        export_main(
            ["initial-grasp", str(tmp_path / "g.pt"), "--out", str(tmp_path / "g.safetensors")]
        )
        == 0
    )
    assert (
        export_main(
            ["adaptation", str(tmp_path / "a.pt"), "--out", str(tmp_path / "a.safetensors")]
        )
        == 0
    )
    assert load_initial_grasp(tmp_path / "g.safetensors").in_dim == 33
    assert load_adaptation(tmp_path / "a.safetensors").d_in == 66


def test_wrong_checkpoint_kind_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    save_checkpoint(InitialGraspMlp(), tmp_path / "g.pt")
    assert (
        export_main(
            ["adaptation", str(tmp_path / "g.pt"), "--out", str(tmp_path / "a.safetensors")]
        )
        == 2
    )
    assert "not an adaptation policy" in capsys.readouterr().err
    assert not (tmp_path / "a.safetensors").exists()


def test_garbage_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    assert (
        export_main(
            ["initial-grasp", str(tmp_path / "bad.pt"), "--out", str(tmp_path / "g.safetensors")]
        )
        == 2
    )
    assert "bad.pt" in capsys.readouterr().err


def test_pickled_mixture_pair(tmp_path: Path) -> None:
    stable, unstable = synthetic_gmm(2, 40, seed=1), synthetic_gmm(2, 40, seed=2)
    for name, g in (("s.pkl", stable), ("u.pkl", unstable)):
        (tmp_path / name).write_bytes(pickle.dumps(g))
    out = tmp_path / "stab.safetensors"
    args = [
        "stability",
        str(tmp_path / "s.pkl"),
        "--unstable",
        str(tmp_path / "u.pkl"),
        "--threshold",
        "1.5",
    ]
    assert export_main([*args, "--out", str(out)]) == 0
    core = load_stability(out)
    assert core.mode == "ratio" and core.threshold == 1.5
    x = np.zeros(40)
    expected = (stable.score_samples(x[None]) - unstable.score_samples(x[None]))[0]
    assert core.score(x) == pytest.approx(float(expected), rel=1e-9)


def test_nan_weights_are_never_written(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="NaN"):
        write_model_file(tmp_path / "m.safetensors", {"w": np.array([1.0, np.nan])}, {})
    assert not list(tmp_path.iterdir())  # no file, no temporary left behind


def test_placeholders(tmp_path: Path) -> None:
    assert export_main(["placeholders", "--out-dir", str(tmp_path)]) == 0
    assert load_stability(tmp_path / "stability.safetensors").is_placeholder
