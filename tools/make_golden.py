#!/usr/bin/env python3
"""Write the golden vectors the C++ tests check (tests/golden/*.safetensors).

Each file is a valid agpt model file (small shapes) plus ``golden.*`` tensors: inputs and the
outputs scikit-learn or PyTorch computed for them. ctest (cpp/tests/test_golden.cpp) loads the
model with the core's own reader and must reproduce the outputs: 1e-9 relative for the mixtures,
1e-5 for the networks. Re-run after changing a reference module:

    python tools/make_golden.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file, save_file

from agpt.core.models import read_metadata
from agpt.learning.export import export_adaptation, export_initial_grasp, export_stability
from agpt.learning.nets import AttentionConfig, AttentionPolicyNet, InitialGraspMlp, MlpConfig

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the golden inputs come from the tests' helpers

from tests.core.helpers import randomise_weights, samples_near, synthetic_gmm  # noqa: E402


def _add_golden(path: Path, golden: dict[str, np.ndarray]) -> None:
    tensors = load_file(str(path))
    meta = read_metadata(path)
    meta["agpt.created"] = "golden"  # same tensors and metadata at every regeneration
    tensors.update({f"golden.{k}": np.ascontiguousarray(v) for k, v in golden.items()})
    save_file(tensors, str(path), metadata=meta)


def make_gmm(out: Path) -> None:
    d = 8
    stable = synthetic_gmm(2, d, seed=1, condition=1e6)
    unstable = synthetic_gmm(3, d, seed=2, condition=1e3)
    rng = np.random.default_rng(0)
    mean, scale = rng.normal(size=d), rng.uniform(0.5, 2.0, size=d)
    xc = samples_near(stable, 40, seed=3) * scale + mean  # in the compressed space
    # The first 3 features are "pressures", compressed by the core: log1p(max(x, 0) / c).
    c = np.array([20.0, 5.0, 0.5] + [0.0] * (d - 3))
    x = xc.copy()
    x[:, :3] = c[:3] * np.expm1(np.minimum(np.abs(xc[:, :3]), 30.0))
    x[:4, 0] = -3.0  # calibrated pressure below zero: clamped before the log
    x_in = x.copy()
    x_in[:, :3] = np.log1p(np.maximum(x[:, :3], 0.0) / c[:3])
    z = (x_in - mean) / scale
    path = export_stability(
        stable,
        out / "stability_ratio.safetensors",
        threshold=0.25,
        unstable_gmm=unstable,
        mean=mean,
        scale=scale,
        features=[f"x{i}" for i in range(d)],
        log1p_scale=c,
    )
    _add_golden(
        path,
        {
            "x": x,
            "score": stable.score_samples(z) - unstable.score_samples(z),
            "stable_ll": stable.score_samples(z),
        },
    )


def make_gmm_projected(out: Path) -> None:
    """Ratio mode through every input stage: log1p on 2 features, quantile knots on all (ties
    included), standardisation, a projection 10 -> 4 (format version 3)."""
    from agpt.learning.stability import apply_quantiles, fit_quantiles

    d, p = 10, 4
    stable = synthetic_gmm(2, p, seed=4, condition=1e4)
    unstable = synthetic_gmm(3, p, seed=5, condition=1e2)
    rng = np.random.default_rng(6)
    train = rng.lognormal(3.0, 1.0, size=(400, d))
    train[:120, 5] = 7.0  # a value many samples hold: tied knots
    c = np.array([15.0, 3.0] + [0.0] * (d - 2))
    comp = train.copy()
    comp[:, :2] = np.log1p(comp[:, :2] / c[:2])
    qx, qz = fit_quantiles(comp, 16)
    mean, scale = rng.normal(size=d) * 0.1, rng.uniform(0.5, 2.0, size=d)
    proj = rng.normal(size=(p, d)) / np.sqrt(d)
    # Inputs: training-like rows, values on knots and beyond both ends, a negative pressure.
    x = np.vstack([train[:30], rng.lognormal(3.0, 2.5, size=(10, d))])
    x[30, :] = qx[:, 0] - 1.0
    x[31, 2:] = qx[2:, -1] + 1.0
    x[32, 5] = 7.0
    x[33, 2:] = qx[2:, 3]
    x[34, 0] = -4.0
    xin = x.copy()
    xin[:, :2] = np.log1p(np.maximum(xin[:, :2], 0.0) / c[:2])
    u = ((apply_quantiles(xin, qx, qz) - mean) / scale) @ proj.T
    path = export_stability(
        stable,
        out / "stability_projected.safetensors",
        threshold=-0.5,
        unstable_gmm=unstable,
        mean=mean,
        scale=scale,
        features=[f"x{i}" for i in range(d)],
        log1p_scale=c,
        quantile_x=qx,
        quantile_z=qz,
        projection=proj,
    )
    _add_golden(
        path, {"x": x, "score": stable.score_samples(u) - unstable.score_samples(u), "u": u}
    )


def make_gmm_ensemble(out: Path) -> None:
    """Format version 4: three ratio members on two input stages (stage 0: log1p, knots,
    projection 9 -> 3; stage 1: standardisation only, 9 -> 9), weights and a bias."""
    from types import SimpleNamespace

    from agpt.learning.export import export_stability_ensemble
    from agpt.learning.stability import apply_quantiles, fit_quantiles

    d, p = 9, 3
    rng = np.random.default_rng(7)
    train = rng.lognormal(3.0, 1.0, size=(300, d))
    train[:90, 4] = 5.0  # tied knots
    c = np.array([10.0] + [0.0] * (d - 1))
    comp = train.copy()
    comp[:, 0] = np.log1p(comp[:, 0] / c[0])
    qx, qz = fit_quantiles(comp, 12)
    s0 = SimpleNamespace(
        log1p_scale=c,
        quantile_x=qx,
        quantile_z=qz,
        mean=rng.normal(size=d) * 0.1,
        scale=rng.uniform(0.5, 2.0, size=d),
        projection=rng.normal(size=(p, d)) / np.sqrt(d),
    )
    s1 = SimpleNamespace(
        log1p_scale=np.zeros(d),
        quantile_x=None,
        quantile_z=None,
        mean=train.mean(axis=0),
        scale=train.std(axis=0),
        projection=None,
    )
    members = [
        (0, synthetic_gmm(2, p, seed=8), synthetic_gmm(1, p, seed=9), 0.7),
        (1, synthetic_gmm(2, d, seed=10, condition=1e2), synthetic_gmm(2, d, seed=11), 0.2),
        (0, synthetic_gmm(3, p, seed=12), synthetic_gmm(2, p, seed=13), 1.3),
    ]
    bias = -0.4
    x = np.vstack([train[:25], rng.lognormal(3.0, 2.5, size=(8, d))])
    x[25, :] = qx[:, 0] - 1.0
    x[26, 1:] = qx[1:, -1] + 1.0
    x[27, 0] = -3.0
    xin = x.copy()
    xin[:, 0] = np.log1p(np.maximum(xin[:, 0], 0.0) / c[0])
    u0 = ((apply_quantiles(xin, qx, qz) - s0.mean) / s0.scale) @ s0.projection.T
    u1 = (x - s1.mean) / s1.scale
    score = np.full(len(x), bias)
    for j, st, un, w in members:
        u = u0 if j == 0 else u1
        score = score + w * (st.score_samples(u) - un.score_samples(u))
    path = export_stability_ensemble(
        [s0, s1],
        members,
        out / "stability_ensemble.safetensors",
        bias=bias,
        threshold=0.1,
        features=[f"x{i}" for i in range(d)],
    )
    _add_golden(path, {"x": x, "score": score})


def make_mlp(out: Path) -> None:
    torch.manual_seed(0)
    # With the skip on the last input (the opening), as the shipped initial grasp.
    net = InitialGraspMlp(
        MlpConfig(d_in=33, hidden=(16, 16), activation="gelu", skip_input=32)
    ).eval()
    randomise_weights(net, 1)
    net.set_normalisation(torch.rand(33) * 100, torch.rand(33) * 50 + 1, [400.0], [50.0])
    x = np.random.default_rng(1).uniform(0, 300, size=(16, 33)).astype(np.float32)
    with torch.no_grad():
        y = net(torch.from_numpy(x)).numpy()
    path = export_initial_grasp(net, out / "initial_grasp.safetensors")
    _add_golden(path, {"x": x, "y": y})


def make_attention(out: Path) -> None:
    cfg = AttentionConfig(
        d_in=10, d_model=16, n_heads=2, n_blocks=2, d_ff=32, window=4, head_hidden=(8,)
    )
    net = AttentionPolicyNet(cfg).eval()
    randomise_weights(net, 2)
    net.set_normalisation(torch.randn(10), torch.rand(10) + 0.5, [0.5], [2.0])
    seq = (np.random.default_rng(2).normal(size=(30, 10)) * 3).astype(np.float32)
    with torch.no_grad():
        stream = net(torch.from_numpy(seq)[None])[0].numpy()
    path = export_adaptation(
        net, out / "adaptation.safetensors", features=[f"f{i}" for i in range(10)]
    )
    _add_golden(path, {"seq": seq, "stream": stream})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "tests" / "golden")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    make_gmm(args.out)
    make_gmm_projected(args.out)
    make_gmm_ensemble(args.out)
    make_mlp(args.out)
    make_attention(args.out)
    for p in sorted(args.out.glob("*.safetensors")):
        print(f"wrote {p} ({p.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
