"""C++ MLP and attention policy against the PyTorch reference modules (f32, 1e-5; the MLP also
against its float64 twin), and the streaming step against the whole-window forward."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from safetensors.numpy import load_file  # noqa: E402

from agpt.core import load_adaptation, load_initial_grasp  # noqa: E402
from agpt.learning.export import export_adaptation, export_initial_grasp  # noqa: E402
from agpt.learning.nets import (  # noqa: E402
    AttentionConfig,
    AttentionPolicyNet,
    InitialGraspMlp,
    MlpConfig,
)
from tests.core.helpers import randomise_weights  # noqa: E402

TOL = 1e-5


def _close(a: float | np.ndarray, b: float | np.ndarray, tol: float = TOL) -> None:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
    assert err.max() <= tol, f"max relative error {err.max():.2e}"


@pytest.mark.parametrize(
    ("activation", "skip"),
    [("relu", -1), ("tanh", -1), ("gelu", -1), ("silu", -1), ("sigmoid", -1), ("relu", 32)],
)
def test_mlp_matches_torch(tmp_path: Path, activation: str, skip: int) -> None:
    torch.manual_seed(0)
    net = InitialGraspMlp(
        MlpConfig(d_in=33, hidden=(64, 32), d_out=2, activation=activation, skip_input=skip)
    ).eval()
    randomise_weights(net, 1)
    net.set_normalisation(torch.rand(33) * 100, torch.rand(33) * 50 + 1, [400.0, -3.0], [50.0, 2.0])
    path = export_initial_grasp(
        net, tmp_path / "g.safetensors", features=[f"f{i}" for i in range(33)]
    )
    assert ("output.skip" in load_file(str(path))) == (skip >= 0)  # no skip: no tensor
    core = load_initial_grasp(path)
    x = np.random.default_rng(0).uniform(0, 300, size=(64, 33)).astype(np.float32)
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()
        exact = copy.deepcopy(net).double()(torch.from_numpy(x).double()).numpy()
    got = np.stack([core.predict(row) for row in x])
    # Both are float32 with their own summation order (SIMD blocking, FMA): each is held to the
    # float64 reference within TOL, so the two may differ by up to twice that (on an AMD EPYC
    # they differed by more than TOL, each within it).
    _close(got, exact)
    _close(expected, exact)
    _close(got, expected, 2 * TOL)
    out = np.zeros(2, np.float32)
    core.predict_into(x[0], out)
    _close(out, exact[0])


CONFIGS = [
    AttentionConfig(),  # the shipped shape: d_in 66, d_model 64, 4 heads, 2 blocks, window 16
    # The learned grip's (agpt.eval.dagger.DaggerConfig): the grip inputs, one small block.
    AttentionConfig(d_in=4, d_model=32, n_blocks=1, d_ff=64, window=16),
    AttentionConfig(d_in=10, d_model=16, n_heads=2, n_blocks=1, d_ff=32, window=4, head_hidden=()),
    AttentionConfig(
        d_in=7,
        d_model=24,
        n_heads=3,
        n_blocks=3,
        d_ff=40,
        window=5,
        alibi=False,
        ff_activation="relu",
        head_hidden=(16, 8),
        head_activation="tanh",
    ),
]


def _policy(cfg: AttentionConfig, seed: int) -> AttentionPolicyNet:
    net = AttentionPolicyNet(cfg).eval()
    randomise_weights(net, seed)
    net.set_normalisation(torch.randn(cfg.d_in) * 10, torch.rand(cfg.d_in) * 5 + 0.5, [1.5], [3.0])
    return net


@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "learned-grip", "small", "deep-noalibi"])
def test_attention_forward_and_stream_match_torch(tmp_path: Path, cfg: AttentionConfig) -> None:
    net = _policy(cfg, seed=3)
    core = load_adaptation(
        export_adaptation(
            net, tmp_path / "a.safetensors", features=[f"f{i}" for i in range(cfg.d_in)]
        )
    )
    assert core.receptive_field == cfg.receptive_field
    rng = np.random.default_rng(1)
    length = cfg.receptive_field * 3 + 7
    seq = (rng.normal(size=(length, cfg.d_in)) * 10).astype(np.float32)
    with torch.no_grad():
        # The reference: the whole sequence through PyTorch at once, per-step outputs.
        torch_all = net(torch.from_numpy(seq)[None])[0].numpy()
    t_window = cfg.receptive_field + 1  # any T >= the receptive field gives the same last output
    core.reset()
    for t in range(length):
        streamed = core.step(seq[t])
        window = np.ascontiguousarray(seq[max(0, t - t_window + 1) : t + 1])
        with torch.no_grad():
            torch_window = float(net.forward_last(torch.from_numpy(window)[None])[0])
        _close(streamed, torch_all[t])
        _close(core.forward(window), torch_window)
        _close(streamed, torch_window)


def test_forward_uses_only_the_receptive_field(tmp_path: Path) -> None:
    cfg = AttentionConfig(
        d_in=6, d_model=8, n_heads=2, n_blocks=2, d_ff=16, window=3, head_hidden=()
    )
    net = _policy(cfg, seed=4)
    core = load_adaptation(
        export_adaptation(net, tmp_path / "a.safetensors", features=list("abcdef"))
    )
    rng = np.random.default_rng(2)
    long = rng.normal(size=(40, 6)).astype(np.float32)
    tail = np.ascontiguousarray(long[-cfg.receptive_field :])
    assert core.forward(long) == pytest.approx(core.forward(tail), abs=0, rel=0)
    with torch.no_grad():
        _close(core.forward(long), float(net.forward_last(torch.from_numpy(long)[None])[0]))


@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "learned-grip", "small", "deep-noalibi"])
@pytest.mark.parametrize("steps", [3, 32, 50])
def test_forward_last_equals_the_full_forward(cfg: AttentionConfig, steps: int) -> None:
    """Training's receptive-field-only forward_last is the full forward's last step."""
    net = _policy(cfg, seed=6)
    x = torch.from_numpy(np.random.default_rng(3).normal(size=(5, steps, cfg.d_in)) * 3).float()
    with torch.no_grad():
        _close(net.forward_last(x).numpy(), net(x)[:, -1].numpy(), 1e-6)


def test_reset_restarts_the_stream(tmp_path: Path) -> None:
    net = _policy(CONFIGS[2], seed=5)
    core = load_adaptation(
        export_adaptation(net, tmp_path / "a.safetensors", features=[f"f{i}" for i in range(10)])
    )
    x = np.random.default_rng(3).normal(size=(20, 10)).astype(np.float32)
    first = [core.step(r) for r in x]
    core.reset()
    assert core.native.steps == 0
    again = [core.step(r) for r in x]
    assert first == again


@pytest.mark.parametrize(
    ("bad", "pattern"),
    [
        (np.ones((1, 5), np.float32), "output.skip"),  # wrong shape
        (np.ones((1, 33), np.float64), "output.skip"),  # wrong dtype
        (np.full((1, 33), np.nan, np.float32), "output.skip"),
    ],
)
def test_a_bad_skip_tensor_is_refused(tmp_path: Path, bad: np.ndarray, pattern: str) -> None:
    from safetensors.numpy import save_file

    from agpt.core import ModelError
    from agpt.core.models import read_metadata

    net = InitialGraspMlp(MlpConfig(d_in=33, hidden=(8,), skip_input=32)).eval()
    path = export_initial_grasp(net, tmp_path / "g.safetensors")
    tensors, meta = load_file(str(path)), read_metadata(path)
    tensors["output.skip"] = bad
    save_file(tensors, str(path), metadata=meta)
    with pytest.raises(ModelError, match=pattern):
        load_initial_grasp(path)
