"""Fair tuning of the slip servo: a small grid search on the TRAINING objects only.

Grid: ``slip_threshold`` x ``hold_gain_units`` (the two parameters that decide what the servo
does; the filter corners, +8 % and the refractory time are Romano et al.'s / pr2's and stay).
Each grid point runs, on every training object, the Table I pour protocol and the suite's
``pull_ramp_2w`` case. Score = mean over those runs of

* pour: heaviest intact mass held / the object's physical limit (capped at 1);
* pull: 1 if held without a drop or a crush, else 0.

The best score wins; grid points within ``TIE`` of it are tied and the one with the lowest mean
grip-force ratio (gentlest) is chosen. Test objects are refused.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agpt.eval.protocol import MAX_FORCE_N, pour_spec
from agpt.eval.runner import Progress, run_all
from agpt.eval.slip_servo import SlipServoParams
from agpt.eval.spec import RunSpec
from agpt.eval.suite import cases_by_name, suite_spec
from agpt.executors import Executor
from agpt.sim.catalog import ObjectSpec, load_builtin_objects

THRESHOLDS = (0.005, 0.01, 0.02, 0.04)
HOLD_GAINS = (8.0, 16.0, 32.0, 64.0)
TUNE_CASE = "pull_ramp_2w"
TIE = 0.01
#: The tuned parameters shipped with the evaluation (read by ``agpt-eval run``; regenerate in a
#: checkout with ``agpt-eval tune --servo agpt/eval/slip_servo_tuned.json``).
TUNED_FILE = Path(__file__).with_name("slip_servo_tuned.json")


@dataclass(frozen=True, slots=True)
class TuneResult:
    params: SlipServoParams
    grid: list[dict[str, Any]]
    objects: list[str]
    pour_rate_g_s: float
    seed: int

    def as_json(self) -> dict[str, Any]:
        return {
            "chosen": {
                "slip_threshold": self.params.slip_threshold,
                "hold_gain_units": self.params.hold_gain_units,
            },
            "params": self.params.as_dict(),
            "objects": self.objects,
            "pour_rate_g_s": self.pour_rate_g_s,
            "seed": self.seed,
            "protocol": f"Table I pour + suite case {TUNE_CASE}, training catalog only",
            "grid": self.grid,
        }


def check_training_only(objects: dict[str, ObjectSpec]) -> None:
    test = load_builtin_objects("test")
    clash = sorted(set(objects) & set(test))
    if clash:
        raise ValueError(
            f"the slip servo is tuned on training objects only; got test objects {clash}"
        )


def grid_specs(
    objects: dict[str, ObjectSpec], *, pour_rate_g_s: float, seed: int = 0, models_dir: str = ""
) -> list[tuple[SlipServoParams, RunSpec]]:
    case = cases_by_name([TUNE_CASE])[0]
    out: list[tuple[SlipServoParams, RunSpec]] = []
    for thr, gain in itertools.product(THRESHOLDS, HOLD_GAINS):
        params = SlipServoParams(slip_threshold=thr, hold_gain_units=gain)
        for obj in objects.values():
            out.append(
                (
                    params,
                    pour_spec(
                        obj,
                        "slip_servo",
                        seed,
                        rate_g_s=pour_rate_g_s,
                        protocol="tune",
                        servo=params,
                        models_dir=models_dir,
                    ),
                )
            )
            out.append(
                (
                    params,
                    suite_spec(
                        case,
                        obj,
                        "slip_servo",
                        seed,
                        servo=params,
                        protocol="tune",
                        models_dir=models_dir,
                    ),
                )
            )
    return out


def tune_size(objects: dict[str, ObjectSpec]) -> int:
    """How many runs :func:`tune` makes on ``objects`` (a pour and a pull per grid point)."""
    return len(THRESHOLDS) * len(HOLD_GAINS) * len(objects) * 2


def score_runs(runs: list[dict[str, Any]], limits: dict[str, float]) -> dict[str, Any]:
    vals: list[float] = []
    ratios: list[float] = []
    errors = 0
    for r in runs:
        if "error" in r:
            errors += 1
            vals.append(0.0)
            continue
        if r["case"] == "pour":
            vals.append(min(1.0, r["held_g"] / max(limits[r["object"]], 1e-9)))
        else:
            vals.append(1.0 if r["success"] and not r["crushed"] else 0.0)
        if r.get("mean_force_ratio") is not None:
            ratios.append(float(r["mean_force_ratio"]))
    return {
        "score": round(float(np.mean(vals)) if vals else 0.0, 4),
        "mean_force_ratio": round(float(np.mean(ratios)), 3) if ratios else None,
        "runs": len(runs),
        "errors": errors,
    }


def tune(
    objects: dict[str, ObjectSpec],
    *,
    pour_rate_g_s: float,
    jobs: int = 1,
    seed: int = 0,
    progress: Progress | None = None,
    executor: Executor | None = None,
) -> TuneResult:
    """``executor`` (default: a pool of ``jobs`` processes) runs the grid."""
    check_training_only(objects)
    pairs = grid_specs(objects, pour_rate_g_s=pour_rate_g_s, seed=seed)
    results = run_all([s for _, s in pairs], jobs=jobs, progress=progress, executor=executor)
    limits = {n: o.holding_limit_g(MAX_FORCE_N) for n, o in objects.items()}
    by_params: dict[tuple[float, float], list[dict[str, Any]]] = {}
    for (params, _), r in zip(pairs, results, strict=True):
        by_params.setdefault((params.slip_threshold, params.hold_gain_units), []).append(r)
    grid = []
    for (thr, gain), runs in by_params.items():
        grid.append({"slip_threshold": thr, "hold_gain_units": gain, **score_runs(runs, limits)})
    best = max(g["score"] for g in grid)
    tied = [g for g in grid if g["score"] >= best - TIE]
    chosen = min(tied, key=lambda g: (g["mean_force_ratio"] or float("inf"), -g["score"]))
    for g in grid:
        g["chosen"] = g is chosen
    params = SlipServoParams(
        slip_threshold=chosen["slip_threshold"], hold_gain_units=chosen["hold_gain_units"]
    )
    return TuneResult(params, grid, sorted(objects), pour_rate_g_s, seed)


def save_tuned(result: TuneResult, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result.as_json(), indent=1) + "\n", encoding="utf-8")
    return path


def load_tuned(path: Path = TUNED_FILE) -> tuple[SlipServoParams, dict[str, Any] | None]:
    """The tuned parameters (defaults and None when the file does not exist yet)."""
    if not path.exists():
        return SlipServoParams(), None
    data = json.loads(path.read_text(encoding="utf-8"))
    known = SlipServoParams().as_dict()
    unknown = sorted(set(data.get("params", {})) - set(known))
    if unknown:
        raise ValueError(f"{path}: unknown slip servo parameter(s) {unknown}")
    return SlipServoParams(**data.get("params", {})), data
