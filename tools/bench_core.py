#!/usr/bin/env python3
"""Per-call latency of the C++ core against its peers, in one process, single-threaded.

Compares, on the same models and inputs: the core's GMM against scikit-learn ``score_samples``;
the core's MLP and attention policy against PyTorch eager and (when installed) ONNX Runtime; the
core's streaming step against PyTorch eager on the full window; and the whole one-call tick.
Reports median and p99 per call (measured through Python, as the controller calls it) and the
ratios, writes JSON and a Markdown table:

    python tools/bench_core.py --out build/bench/bench_core.json --markdown docs/benchmarks/core.md
"""

from __future__ import annotations

import os

# Single-threaded everywhere, set before numpy / torch load their thread pools.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from agpt.core import TickEngine, build_info, load_adaptation, load_initial_grasp, load_stability  # noqa: E402
from agpt.core.timing import measure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# Targets for the core's speed (medians through Python on a 2-core machine).
TARGETS = {
    "gmm_vs_sklearn": 100.0,
    "mlp_vs_torch": 15.0,
    "attention_window_vs_torch": 2.5,
    "stream_step_vs_torch_window": 25.0,
    "stream_step_max_us": 10.0,
    "tick_max_us": 120.0,
}


def _onnx_session(module: Any, example: Any, path: Path) -> Any | None:
    """An ONNX Runtime session for a torch module, or None when ONNX Runtime is unavailable."""
    try:
        import onnxruntime as ort
        import torch
    except ImportError:
        return None
    try:
        torch.onnx.export(module, (example,), str(path), dynamo=False, opset_version=17)
    except Exception as exc:  # exporter availability varies across torch releases
        print(f"  (ONNX export failed: {exc}; ONNX Runtime column left empty)")
        return None
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def run(models: Path, n_fast: int, n_slow: int) -> dict[str, Any]:
    import torch
    from sklearn.mixture import GaussianMixture

    from agpt.learning.export import export_stability
    from agpt.learning.nets import load_checkpoint  # noqa: F401  (torch side of the same modules)

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    results: dict[str, Any] = {"rows": {}}
    rows = results["rows"]
    tmp = Path(tempfile.mkdtemp(prefix="agpt-bench-"))

    # --- GMM K=2, d=40 -------------------------------------------------------------------------
    x40 = rng.normal(size=(2000, 40)) @ rng.normal(size=(40, 40))
    gmm = GaussianMixture(2, covariance_type="full", random_state=0).fit(x40)
    g_unstable = GaussianMixture(2, covariance_type="full", random_state=1).fit(x40 * 1.3)
    stab_path = export_stability(gmm, tmp / "stab.safetensors", threshold=0.0)
    ratio_path = export_stability(
        gmm, tmp / "ratio.safetensors", threshold=0.0, unstable_gmm=g_unstable
    )
    core_gmm = load_stability(stab_path)
    core_ratio = load_stability(ratio_path)
    x = np.ascontiguousarray(x40[0])
    x2d = x[None, :]
    print("GMM K=2 d=40 ...")
    rows["gmm_k2_d40"] = {
        "core": measure(lambda: core_gmm.score(x), n_fast),
        "sklearn": measure(lambda: gmm.score_samples(x2d), n_slow),
    }
    rows["gmm_ratio_k2_d40"] = {
        "core": measure(lambda: core_ratio.score(x), n_fast),
        "sklearn": measure(lambda: gmm.score_samples(x2d) - g_unstable.score_samples(x2d), n_slow),
    }

    # --- MLP 33 -> 64 -> 64 -> 1 ---------------------------------------------------------------
    from agpt.learning.export import export_adaptation, export_initial_grasp
    from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp

    mlp = InitialGraspMlp().eval()
    core_mlp = load_initial_grasp(export_initial_grasp(mlp, tmp / "mlp.safetensors"))
    xm = rng.normal(size=33).astype(np.float32)
    ym = np.zeros(1, np.float32)
    tm = torch.from_numpy(xm)[None]
    print("MLP 33-64-64-1 ...")
    with torch.inference_mode():
        row: dict[str, Any] = {
            "core": measure(lambda: core_mlp.predict_into(xm, ym), n_fast),
            "torch_eager": measure(lambda: mlp(tm), n_slow),
        }
        sess = _onnx_session(mlp, tm, tmp / "mlp.onnx")
        if sess is not None:
            name = sess.get_inputs()[0].name
            feed = {name: xm[None]}
            row["onnxruntime"] = measure(lambda: sess.run(None, feed), n_slow)
    rows["mlp_33_64_64_1"] = row

    # --- Attention: full window T=32 and the streaming step ----------------------------------
    policy = AttentionPolicyNet().eval()  # d_in 66, d_model 64, 4 heads, 2 blocks, window 16
    core_policy = load_adaptation(export_adaptation(policy, tmp / "attn.safetensors"))
    window = (rng.normal(size=(32, 66)) * 100).astype(np.float32)
    tw = torch.from_numpy(window)[None]
    step_x = window[-1].copy()
    print("attention T=32 d_model=64 4 heads 2 blocks ...")
    with torch.inference_mode():
        torch_window = measure(lambda: policy.forward_last(tw), n_slow)
        row = {
            "core": measure(lambda: core_policy.forward(window), n_fast),
            "torch_eager": torch_window,
        }
        sess = _onnx_session(policy, tw, tmp / "attn.onnx")
        if sess is not None:
            name = sess.get_inputs()[0].name
            feed = {name: window[None]}
            row["onnxruntime"] = measure(lambda: sess.run(None, feed), n_slow)
    rows["attention_window_t32"] = row
    core_policy.reset()
    rows["attention_stream_step"] = {
        "core": measure(lambda: core_policy.step(step_x), n_fast),
        "torch_eager": torch_window,  # what the step replaces: the full window per tick
    }

    # --- The whole tick: stability score + policy step + initial grasp in one call ----------
    engine = TickEngine(core_ratio, core_policy, core_mlp)
    s, p, g, out = engine.buffers()
    s[:] = x
    p[:] = step_x
    g[:] = xm
    rows["tick"] = {"core": measure(lambda: engine.tick(s, p, g, out), n_fast)}

    def ratio(name: str, peer: str) -> float:
        r = rows[name]
        return float(r[peer]["median_us"] / r["core"]["median_us"])

    results["ratios"] = {
        "gmm_vs_sklearn": ratio("gmm_k2_d40", "sklearn"),
        "gmm_ratio_vs_sklearn": ratio("gmm_ratio_k2_d40", "sklearn"),
        "mlp_vs_torch": ratio("mlp_33_64_64_1", "torch_eager"),
        "attention_window_vs_torch": ratio("attention_window_t32", "torch_eager"),
        "stream_step_vs_torch_window": ratio("attention_stream_step", "torch_eager"),
    }
    if "onnxruntime" in rows["mlp_33_64_64_1"]:
        results["ratios"]["mlp_vs_onnxruntime"] = ratio("mlp_33_64_64_1", "onnxruntime")
    if "onnxruntime" in rows["attention_window_t32"]:
        results["ratios"]["attention_window_vs_onnxruntime"] = ratio(
            "attention_window_t32", "onnxruntime"
        )
    ok = {
        "gmm_vs_sklearn": results["ratios"]["gmm_vs_sklearn"] >= TARGETS["gmm_vs_sklearn"],
        "mlp_vs_torch": results["ratios"]["mlp_vs_torch"] >= TARGETS["mlp_vs_torch"],
        "attention_window_vs_torch": results["ratios"]["attention_window_vs_torch"]
        >= TARGETS["attention_window_vs_torch"],
        "stream_step_vs_torch_window": results["ratios"]["stream_step_vs_torch_window"]
        >= TARGETS["stream_step_vs_torch_window"],
        "stream_step_max_us": rows["attention_stream_step"]["core"]["median_us"]
        <= TARGETS["stream_step_max_us"],
        "tick_max_us": rows["tick"]["core"]["median_us"] <= TARGETS["tick_max_us"],
    }
    results["targets"] = TARGETS
    results["targets_met"] = ok
    results["machine"] = {
        "cpu": _cpu_name(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "core_build": build_info(),
    }
    return results


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def markdown(results: dict[str, Any]) -> str:
    rows = results["rows"]
    peers = ["sklearn", "torch_eager", "onnxruntime"]
    lines = [
        "| call | core median / p99 (µs) | "
        + " | ".join(f"{p} median / p99 (µs)" for p in peers)
        + " | speed-up (median) |",
        "|---|---|" + "---|" * len(peers) + "---|",
    ]
    for name, row in rows.items():
        core = row["core"]
        cells = [f"{core['median_us']:.2f} / {core['p99_us']:.2f}"]
        best = ""
        for p in peers:
            if p in row:
                cells.append(f"{row[p]['median_us']:.1f} / {row[p]['p99_us']:.1f}")
                best += f"{row[p]['median_us'] / core['median_us']:.0f}x vs {p}; "
            else:
                cells.append("–")
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {best.rstrip('; ') or '–'} |")
    m = results["machine"]
    lines += [
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}, torch {m['torch']}, core "
        f"variant {m['core_build'].get('variant')} (AVX2 {m['core_build'].get('avx2')}, "
        f"FMA {m['core_build'].get('fma')}).",
        "",
        "Targets: "
        + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in results["targets_met"].items()),
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description="Benchmark the C++ core against its peers")
    parser.add_argument("--models", type=Path, default=ROOT / "models")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "bench" / "bench_core.json")
    parser.add_argument("--markdown", type=Path, help="also write the table to this Markdown file")
    parser.add_argument("--n", type=int, default=20000, help="timed calls per core measurement")
    parser.add_argument("--n-peer", type=int, default=2000, help="timed calls per peer measurement")
    args = parser.parse_args()
    results = run(args.models, args.n, args.n_peer)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    table = markdown(results)
    print(table)
    print(f"wrote {args.out}")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table)
        print(f"wrote {args.markdown}")


if __name__ == "__main__":
    main()
