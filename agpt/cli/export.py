"""``agpt-export-weights``: trained models to the flat files the C++ core loads
(:mod:`agpt.learning.export`)::

    agpt-export-weights initial-grasp CKPT.pt --out models/initial_grasp.safetensors
    agpt-export-weights adaptation CKPT.pt --out models/adaptation.safetensors
    agpt-export-weights stability ESTIMATOR_OR_GMM.pkl [--unstable GMM.pkl --threshold T] --out ...
    agpt-export-weights placeholders --out-dir models
"""

from __future__ import annotations

import argparse
import pickle
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agpt.command_line import HelpFormatter, make_parser
from agpt.learning.export import (
    export_adaptation,
    export_initial_grasp,
    export_stability,
    write_placeholders,
)


def _load_pickle(path: Path) -> Any:
    try:
        with path.open("rb") as fh:
            return pickle.load(fh)  # trusted, locally produced files only
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise ValueError(f"{path}: cannot unpickle ({exc})") from exc


def _parser() -> argparse.ArgumentParser:
    parser = make_parser("agpt-export-weights", "Export trained models to models/*.safetensors")
    sub = parser.add_subparsers(dest="what", required=True, metavar="WHAT")
    for name in ("initial-grasp", "adaptation"):
        p = sub.add_parser(
            name,
            help=f"a torch checkpoint (agpt.learning.nets.save_checkpoint) -> {name}",
            formatter_class=HelpFormatter,
        )
        p.add_argument("checkpoint", type=Path, help="the checkpoint file (.pt)")
        p.add_argument("--out", type=Path, required=True, help="the model file to write")
    p = sub.add_parser(
        "stability",
        help="a pickled StabilityEstimator or GaussianMixture -> stability",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "model", type=Path, help="pickled agpt StabilityEstimator or sklearn GaussianMixture"
    )
    p.add_argument(
        "--unstable", type=Path, help="pickled GaussianMixture of unstable grasps (ratio mode)"
    )
    p.add_argument(
        "--threshold", type=float, help="threshold (required for a bare GaussianMixture)"
    )
    p.add_argument("--out", type=Path, required=True, help="the model file to write")
    p = sub.add_parser(
        "placeholders", help="untrained models of the right shapes", formatter_class=HelpFormatter
    )
    p.add_argument("--out-dir", type=Path, default=Path("models"), help="where the files go")
    p.add_argument("--seed", type=int, default=0, help="seed of the random weights")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    try:
        written: list[Path]
        if args.what == "placeholders":
            written = write_placeholders(args.out_dir, args.seed)
        elif args.what in ("initial-grasp", "adaptation"):
            from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp, load_checkpoint

            module = load_checkpoint(args.checkpoint)
            if args.what == "initial-grasp":
                if not isinstance(module, InitialGraspMlp):
                    raise ValueError(
                        f"{args.checkpoint}: holds an adaptation policy, not an initial grasp net"
                    )
                written = [export_initial_grasp(module, args.out)]
            else:
                if not isinstance(module, AttentionPolicyNet):
                    raise ValueError(
                        f"{args.checkpoint}: holds an initial grasp net, not an adaptation policy"
                    )
                written = [export_adaptation(module, args.out)]
        else:
            obj = _load_pickle(args.model)
            if hasattr(obj, "save") and hasattr(obj, "threshold_"):
                written = [obj.save(args.out)]
            else:
                if args.threshold is None:
                    raise ValueError(
                        "--threshold is required when exporting a bare GaussianMixture"
                    )
                unstable = _load_pickle(args.unstable) if args.unstable else None
                written = [
                    export_stability(obj, args.out, threshold=args.threshold, unstable_gmm=unstable)
                ]
    except ValueError as exc:
        print(f"agpt-export-weights: error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
