"""Bad model files: a clear error naming the file and the tensor or field, never a crash."""

from __future__ import annotations

import json
import re
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from agpt.core import (
    ModelError,
    load_adaptation,
    load_initial_grasp,
    load_stability,
    native,
    read_metadata,
)

LOADERS = {
    "stability": load_stability,
    "initial_grasp": load_initial_grasp,
    "adaptation": load_adaptation,
}


def _read(path: Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    return load_file(str(path)), read_metadata(path)


def _rewrite(src: Path, dst: Path, tensors=None, meta=None) -> Path:
    t, m = _read(src)
    save_file(
        tensors if tensors is not None else t, str(dst), metadata=meta if meta is not None else m
    )
    return dst


@pytest.mark.parametrize("kind", list(LOADERS))
def test_shipped_models_load(models_dir: Path, kind: str) -> None:
    model = LOADERS[kind](models_dir / f"{kind}.safetensors")
    assert model.metadata["agpt.kind"] == kind
    assert model.features is not None


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"nope\.safetensors"):
        load_stability(tmp_path / "nope.safetensors")


@pytest.mark.parametrize("kind", list(LOADERS))
@pytest.mark.parametrize("keep", [0, 5, 8, 100, -1])
def test_truncated_file(models_dir: Path, tmp_path: Path, kind: str, keep: int) -> None:
    data = (models_dir / f"{kind}.safetensors").read_bytes()
    bad = tmp_path / f"{kind}.safetensors"
    bad.write_bytes(data[:keep] if keep >= 0 else data[: len(data) // 2])
    with pytest.raises(ModelError, match=rf"{kind}\.safetensors.*(truncated|header)"):
        LOADERS[kind](bad)


def test_garbage_header(tmp_path: Path) -> None:
    bad = tmp_path / "g.safetensors"
    header = b'{"a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]'  # unterminated
    bad.write_bytes(struct.pack("<Q", len(header)) + header + b"\0" * 8)
    with pytest.raises(ModelError, match="malformed safetensors header"):
        native.read_safetensors(str(bad))


def test_wrong_shape_names_the_tensor(models_dir: Path, tmp_path: Path) -> None:
    t, m = _read(models_dir / "adaptation.safetensors")
    t["blocks.1.ff1.weight"] = t["blocks.1.ff1.weight"][:, :-1].copy()
    path = _rewrite(models_dir / "adaptation.safetensors", tmp_path / "a.safetensors", t, m)
    with pytest.raises(ModelError, match=r"a\.safetensors.*blocks\.1\.ff1\.weight.*expected shape"):
        load_adaptation(path)


def test_wrong_dtype_names_the_tensor(models_dir: Path, tmp_path: Path) -> None:
    t, m = _read(models_dir / "stability.safetensors")
    # A single mixture's means, or an ensemble's first member's (format 4, docs/model_files.md).
    name = "stable.means" if "stable.means" in t else "member0.stable.means"
    t[name] = t[name].astype(np.float32)
    path = _rewrite(models_dir / "stability.safetensors", tmp_path / "s.safetensors", t, m)
    with pytest.raises(ModelError, match=rf"{re.escape(name)}.*expected dtype F64, got F32"):
        load_stability(path)


def test_nan_weights_name_the_tensor(models_dir: Path, tmp_path: Path) -> None:
    t, m = _read(models_dir / "initial_grasp.safetensors")
    t["layers.1.weight"][3, 4] = np.nan
    path = _rewrite(models_dir / "initial_grasp.safetensors", tmp_path / "g.safetensors", t, m)
    with pytest.raises(ModelError, match=r"layers\.1\.weight.*not finite"):
        load_initial_grasp(path)


def test_missing_tensor(models_dir: Path, tmp_path: Path) -> None:
    t, m = _read(models_dir / "adaptation.safetensors")
    del t["ln_f.bias"]
    path = _rewrite(models_dir / "adaptation.safetensors", tmp_path / "a.safetensors", t, m)
    with pytest.raises(ModelError, match=r"missing tensor 'ln_f\.bias'"):
        load_adaptation(path)


@pytest.mark.parametrize(
    ("field", "value", "pattern"),
    [
        ("agpt.kind", None, "missing metadata field 'agpt.kind'"),
        ("agpt.kind", "adaptation", "'agpt.kind' is 'adaptation', expected 'stability'"),
        ("agpt.format_version", "99", "'agpt.format_version' is '99'"),
        ("agpt.format_version", None, "missing metadata field 'agpt.format_version'"),
        ("agpt.threshold", None, "missing metadata field 'agpt.threshold'"),
        ("agpt.threshold", "nan", "'agpt.threshold': expected a finite number"),
        ("agpt.stability.mode", "magic", "expected 'density' or 'ratio'"),
    ],
)
def test_bad_stability_metadata(
    models_dir: Path, tmp_path: Path, field: str, value: str | None, pattern: str
) -> None:
    t, m = _read(models_dir / "stability.safetensors")
    if value is None:
        del m[field]
    else:
        m[field] = value
    path = _rewrite(models_dir / "stability.safetensors", tmp_path / "s.safetensors", t, m)
    with pytest.raises(ModelError, match=pattern):
        load_stability(path)


@pytest.mark.parametrize(
    ("field", "value", "pattern"),
    [
        ("agpt.attn.n_heads", "5", "multiple of n_heads"),
        ("agpt.attn.n_heads", "four", "expected an integer"),
        ("agpt.attn.n_blocks", "3", "'agpt.attn.n_blocks' says 3 blocks"),
        ("agpt.attn.ff_activation", "swish2", "unknown activation 'swish2'"),
        ("agpt.attn.head_activations", "relu", "activations list names 1 layers"),
        ("agpt.attn.window", None, "missing metadata field 'agpt.attn.window'"),
    ],
)
def test_bad_adaptation_metadata(
    models_dir: Path, tmp_path: Path, field: str, value: str | None, pattern: str
) -> None:
    t, m = _read(models_dir / "adaptation.safetensors")
    if value is None:
        del m[field]
    else:
        m[field] = value
    path = _rewrite(models_dir / "adaptation.safetensors", tmp_path / "a.safetensors", t, m)
    with pytest.raises(ModelError, match=pattern):
        load_adaptation(path)


def test_stray_bytes_after_data(models_dir: Path, tmp_path: Path) -> None:
    bad = tmp_path / "s.safetensors"
    shutil.copy(models_dir / "stability.safetensors", bad)
    with bad.open("ab") as fh:
        fh.write(b"\0" * 16)
    with pytest.raises(ModelError, match="stray bytes"):
        load_stability(bad)


def test_size_mismatch_in_header(tmp_path: Path) -> None:
    header = json.dumps({"x": {"dtype": "F64", "shape": [3], "data_offsets": [0, 16]}}).encode()
    bad = tmp_path / "m.safetensors"
    bad.write_bytes(struct.pack("<Q", len(header)) + header + b"\0" * 16)
    with pytest.raises(ModelError, match=r"tensor 'x' has 16 bytes, shape \[3\] of F64 needs 24"):
        native.read_safetensors(str(bad))


def test_core_reader_agrees_with_safetensors(models_dir: Path) -> None:
    for kind in LOADERS:
        path = models_dir / f"{kind}.safetensors"
        tensors, meta = native.read_safetensors(str(path))
        ref_t, ref_m = _read(path)
        assert meta == ref_m
        assert tensors.keys() == ref_t.keys()
        for name in ref_t:
            np.testing.assert_array_equal(tensors[name], ref_t[name])
            assert tensors[name].dtype == ref_t[name].dtype
