"""The default build vectorises with AVX2 + FMA; the compat build runs without them and agrees."""

from __future__ import annotations

import importlib
import platform
from pathlib import Path

import numpy as np
import pytest

from agpt.core import build_info, native

IS_X86 = platform.machine().lower() in ("x86_64", "amd64")


@pytest.mark.skipif(not IS_X86, reason="x86-64 ISA levels")
def test_fast_variant_is_vectorised_with_avx2_fma() -> None:
    fast = importlib.import_module("agpt._core").build_info()
    assert fast["variant"] == "fast"
    assert fast["avx2"] == "1" and fast["fma"] == "1", fast
    assert "AVX" in fast["simd"]
    assert fast["eigen_version"].startswith("3.4")


@pytest.mark.skipif(not IS_X86, reason="x86-64 ISA levels")
def test_compat_variant_has_no_avx2() -> None:
    compat = importlib.import_module("agpt._core_compat").build_info()
    assert compat["variant"] == "compat"
    assert compat["avx2"] == "0" and compat["fma"] == "0"


def test_loader_picks_the_fast_variant_when_the_cpu_can() -> None:
    if IS_X86:
        compat = importlib.import_module("agpt._core_compat")
        expected = "fast" if compat.cpu_supports_fast() else "compat"
        assert build_info()["variant"] == expected
    assert native.build_info()["eigen_runtime_no_malloc"] == "0"  # release build, no guard cost


@pytest.mark.skipif(not IS_X86, reason="x86-64 ISA levels")
def test_compat_and_fast_agree(models_dir: Path) -> None:
    fast = importlib.import_module("agpt._core")
    compat = importlib.import_module("agpt._core_compat")
    path = str(models_dir / "adaptation.safetensors")
    pf, pc = fast.load_adaptation(path), compat.load_adaptation(path)
    sf = fast.load_stability(str(models_dir / "stability.safetensors"))
    sc = compat.load_stability(str(models_dir / "stability.safetensors"))
    rng = np.random.default_rng(0)
    for _ in range(40):
        x = (rng.normal(size=66) * 100).astype(np.float32)
        assert pf.step(x) == pytest.approx(pc.step(x), rel=1e-5, abs=1e-5)
        s = rng.normal(size=sf.dim)
        assert sf.score(s) == pytest.approx(sc.score(s), rel=1e-12)
