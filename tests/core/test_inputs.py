"""Bad inputs to the per-call methods raise a Python exception; nothing is converted silently."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agpt.core import TickEngine, load_adaptation, load_initial_grasp, load_stability


@pytest.fixture(scope="module")
def engine(models_dir: Path) -> TickEngine:
    return TickEngine(
        load_stability(models_dir / "stability.safetensors"),
        load_adaptation(models_dir / "adaptation.safetensors"),
        load_initial_grasp(models_dir / "initial_grasp.safetensors"),
    )


def test_wrong_dtype_is_refused_not_converted(engine: TickEngine) -> None:
    d = engine.stability.dim  # 40, or 42 with the skin's change (agpt.layout)
    with pytest.raises(
        TypeError, match="expected a numpy array of dtype float64, got dtype float32"
    ):
        engine.stability.score(np.zeros(d, np.float32))
    with pytest.raises(TypeError, match="dtype float32, got dtype float64"):
        engine.policy.step(np.zeros(66))
    with pytest.raises(TypeError):
        engine.stability.score([0.0] * d)  # a list is not an array


def test_wrong_length(engine: TickEngine) -> None:
    d = engine.stability.dim
    with pytest.raises(ValueError, match=rf"expected shape \({d},\), got \({d - 1},\)"):
        engine.stability.score(np.zeros(d - 1))
    with pytest.raises(ValueError, match=r"expected shape \(66,\), got \(2, 33\)"):
        engine.policy.step(np.zeros((2, 33), np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(rows, 66\)"):
        engine.policy.forward(np.zeros((4, 65), np.float32))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite(engine: TickEngine, bad: float) -> None:
    x = np.zeros(engine.stability.dim)
    x[7] = bad
    with pytest.raises(ValueError, match="element 7 is NaN or infinite"):
        engine.stability.score(x)
    s, p, g, out = engine.buffers()
    p[65] = bad
    steps = engine.policy.native.steps
    with pytest.raises(ValueError, match="policy_x: element 65"):
        engine.tick(s, p, g, out)
    assert engine.policy.native.steps == steps  # a refused tick changes no state


def test_non_contiguous_is_refused(engine: TickEngine) -> None:
    x = np.zeros(80)[::2]
    with pytest.raises(ValueError, match="C-contiguous"):
        engine.stability.score(x)


def test_out_buffer_checks(engine: TickEngine) -> None:
    s, p, g, _ = engine.buffers()
    with pytest.raises(ValueError, match="at least 4"):
        engine.tick(s, p, g, np.zeros(3))
    ro = np.zeros(4)
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        engine.tick(s, p, g, ro)
    with pytest.raises(TypeError, match="float64"):
        engine.tick(s, p, g, np.zeros(4, np.float32))
    with pytest.raises(ValueError, match=r"grasp_x: expected shape \(33,\)"):
        engine.tick(s, p, np.zeros(32, np.float32), np.zeros(4))


def test_initial_grasp_inputs(models_dir: Path) -> None:
    g = load_initial_grasp(models_dir / "initial_grasp.safetensors")
    with pytest.raises(ValueError, match=r"\(33,\)"):
        g.predict(np.zeros(32, np.float32))
    with pytest.raises(ValueError, match="at least 1"):
        g.predict_into(np.zeros(33, np.float32), np.zeros(0, np.float32))


def test_tick_equals_separate_calls(models_dir: Path) -> None:
    stab = load_stability(models_dir / "stability.safetensors")
    pol = load_adaptation(models_dir / "adaptation.safetensors")
    ref = load_adaptation(models_dir / "adaptation.safetensors")
    grasp = load_initial_grasp(models_dir / "initial_grasp.safetensors")
    engine = TickEngine(stab, pol, grasp)
    s, p, g, out = engine.buffers()
    rng = np.random.default_rng(0)
    for _ in range(50):
        s[:] = rng.normal(size=stab.dim)
        p[:] = rng.normal(size=66) * 100
        g[:] = rng.uniform(0, 500, size=33)
        engine.tick(s, p, g, out)
        assert out[0] == stab.score(s)
        assert out[1] == out[0] - stab.threshold
        assert out[2] == float(np.float32(ref.step(p)))
        assert out[3] == float(grasp.predict(g)[0])
    engine.reset()
    assert pol.native.steps == 0
