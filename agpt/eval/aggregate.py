"""Aggregates of the evaluation's run results: Table I rows, the suite per controller, grip
economy and the initial grasp per controller; the number formatting the report shares."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from agpt.eval.controllers import SHIPPED
from agpt.eval.paper import TABLE_I

#: "within 10 % of each object's physical limit"
WITHIN_LIMIT = 0.10


# -- aggregation -------------------------------------------------------------------------------
def mean_of(xs: Iterable[float | None]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return float(np.mean(v)) if v else None


def sd_of(xs: Iterable[float | None]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return float(np.std(v, ddof=1)) if len(v) > 1 else (0.0 if v else None)


def median_of(xs: Iterable[float | None]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return float(np.median(v)) if v else None


def rnd(x: float | None, nd: int = 3) -> float | None:
    return None if x is None else round(x, nd)


def ok_runs(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in runs if "error" not in r]


def aggregate_table1(
    runs: list[dict[str, Any]], controllers: Iterable[str]
) -> list[dict[str, Any]]:
    """One row per object (catalog order of first appearance)."""
    objects: list[str] = []
    for r in runs:
        if r["object"] not in objects:
            objects.append(r["object"])
    rows = []
    for name in objects:
        mine = [r for r in runs if r["object"] == name]
        limit = next((r["limit_g"] for r in mine if "limit_g" in r), None)
        paper = TABLE_I.get(name)
        row: dict[str, Any] = {
            "object": name,
            "limit_g": limit,
            "full_g": next((r["full_g"] for r in mine if "full_g" in r), None),
            "paper_without_g": paper[0] if paper else None,
            "paper_with_g": paper[1] if paper else None,
            "paper_gain": round(paper[1] / paper[0], 3) if paper else None,
            "controllers": {},
        }
        for c in controllers:
            cr = [r for r in mine if r["controller"] == c]
            ok = ok_runs(cr)
            held = [r["held_g"] for r in ok]
            row["controllers"][c] = {
                "n": len(ok),
                "errors": len(cr) - len(ok),
                "held_mean_g": rnd(mean_of(held), 2),
                "held_sd_g": rnd(sd_of(held), 2),
                "held_min_g": rnd(min(held), 2) if held else None,
                "held_max_g": rnd(max(held), 2) if held else None,
                "held_any_mean_g": rnd(mean_of(r["held_any_g"] for r in ok), 2),
                "fraction_of_limit": rnd(mean_of(held) / limit, 4) if held and limit else None,
                "drops": sum(1 for r in ok if r["dropped"]),
                "crushes": sum(1 for r in ok if r["crushed"]),
                # crushed before the first hold: at contact or while loading, not by the pour
                "crushes_at_grasp": sum(
                    1
                    for r in ok
                    if r["crushed"]
                    and r.get("crush_t_s") is not None
                    and (r.get("t_hold_s") is None or r["crush_t_s"] < r["t_hold_s"])
                ),
                "not_grasped": sum(1 for r in ok if not r["grasped"]),
                "full": sum(1 for r in ok if r.get("full")),
                "mean_force_ratio": rnd(mean_of(r.get("mean_force_ratio") for r in ok)),
                "mean_force_n": rnd(mean_of(r.get("mean_force_n") for r in ok)),
            }
        no = row["controllers"].get("no_adapt", {}).get("held_mean_g")
        he = row["controllers"].get(SHIPPED, {}).get("held_mean_g")
        # gain_unbounded: no adaptation held nothing and the shipped controller held something.
        row["gain"] = round(he / no, 3) if no and he is not None else None
        row["gain_unbounded"] = bool(no == 0.0 and he)
        rows.append(row)
    return rows


def aggregate_suite(runs: list[dict[str, Any]], controllers: Iterable[str]) -> dict[str, Any]:
    per_controller: dict[str, Any] = {}
    cases: list[str] = []
    for r in runs:
        if r["case"] not in cases:
            cases.append(r["case"])
    per_case: dict[str, dict[str, Any]] = {case: {} for case in cases}
    for c in controllers:
        cr = [r for r in runs if r["controller"] == c]
        ok = ok_runs(cr)
        below = [r for r in ok if r.get("below_limit")]
        above = [r for r in ok if not r.get("below_limit")]
        reactions = [r.get("reaction_s") for r in below]
        within = [r for r in ok if _load_class(r) == "within"]
        edge = [r for r in ok if _load_class(r) == "knife_edge"]
        per_controller[c] = {
            # The classes of run by load over the physical limit (agpt.eval.metrics.load_class).
            "within_runs": len(within),
            "drops_within": sum(1 for r in within if not r["success"]),
            "crushes_within": sum(1 for r in within if r["crushed"]),
            "near_drops_within": sum(1 for r in within if r.get("near_drop")),
            "knife_edge_runs": len(edge),
            "drops_knife_edge": sum(1 for r in edge if not r["success"]),
            "crushes_knife_edge": sum(1 for r in edge if r["crushed"]),
            "near_drops_knife_edge": sum(1 for r in edge if r.get("near_drop")),
            "runs": len(cr),
            "errors": len(cr) - len(ok),
            "below_limit_runs": len(below),
            "drops_below_limit": sum(1 for r in below if not r["success"]),
            "drops_before_onset_below_limit": sum(
                1 for r in below if not r["success"] and r.get("dropped_before_onset")
            ),
            "drops_above_limit": sum(1 for r in above if not r["success"]),
            "above_limit_runs": len(above),
            "success_rate_below_limit": rnd(
                sum(1 for r in below if r["success"]) / len(below) if below else None, 4
            ),
            "crushes": sum(1 for r in ok if r["crushed"]),
            "crushes_below_limit": sum(1 for r in below if r["crushed"]),
            "slip_mm_median": rnd(median_of(r.get("slip_mm") for r in below)),
            "slip_mm_mean": rnd(mean_of(r.get("slip_mm") for r in below)),
            "mean_force_ratio": rnd(mean_of(r.get("mean_force_ratio") for r in below)),
            "need_force_ratio": rnd(mean_of(r.get("need_force_ratio") for r in below)),
            "peak_force_ratio": rnd(mean_of(r.get("peak_force_ratio") for r in below)),
            "after_force_ratio": rnd(mean_of(r.get("after_force_ratio") for r in below)),
            "reaction_s_median": rnd(median_of(reactions), 4),
            "no_reaction_runs": sum(1 for x in reactions if x is None),
            "slip_reaction_s_median": rnd(median_of(r.get("slip_reaction_s") for r in below), 4),
            "slipped_runs": sum(1 for r in below if r.get("slip_reaction_s") is not None),
        }
        for case in cases:
            cc = [r for r in ok if r["case"] == case]
            cb = [r for r in cc if r.get("below_limit")]
            per_case[case][c] = {
                "runs": len(cc),
                "below_limit_runs": len(cb),
                "success": sum(1 for r in cc if r["success"]),
                "success_below_limit": sum(1 for r in cb if r["success"]),
                "mean_force_ratio": rnd(mean_of(r.get("mean_force_ratio") for r in cc)),
                "cycle_peak_force_ratio": rnd(mean_of(r.get("cycle_peak_force_ratio") for r in cc)),
                "near_drops": sum(1 for r in cc if r.get("near_drop")),
                "slip_mm_median": rnd(median_of(r.get("slip_mm") for r in cc)),
                "reaction_s_median": rnd(median_of(r.get("reaction_s") for r in cc), 4),
            }
    return {"per_controller": per_controller, "per_case": per_case}


def _load_class(r: dict[str, Any]) -> str:
    """A suite run's load class; results written before the classes existed count by
    ``below_limit`` alone (within or above)."""
    c = r.get("load_class")
    if c is not None:
        return str(c)
    return "within" if r.get("below_limit") else "above"


def knife_edge(runs: list[dict[str, Any]], controllers: Iterable[str]) -> list[dict[str, Any]]:
    """The knife-edge suite runs (0.9-1.0 of the limit), one row per object, case and seed, with
    what each controller did there: ``outcome`` and slip (mm)."""
    rows: dict[tuple[str, str, int], dict[str, Any]] = {}
    wanted = set(controllers)
    for r in ok_runs(runs):
        if r["protocol"] != "suite" or _load_class(r) != "knife_edge":
            continue
        if r["controller"] not in wanted:
            continue
        key = (r["object"], r["case"], int(r["seed"]))
        row = rows.setdefault(
            key,
            {
                "object": key[0],
                "case": key[1],
                "seed": key[2],
                "load_fraction": r.get("load_fraction"),
                "controllers": {},
            },
        )
        outcome = r["outcome"] + (" (near-drop)" if r.get("near_drop") else "")
        row["controllers"][r["controller"]] = {"outcome": outcome, "slip_mm": r.get("slip_mm")}
    return [rows[k] for k in sorted(rows)]


def _pair_key(r: dict[str, Any]) -> tuple[str, str, str, int]:
    return (r["protocol"], r["case"], r["object"], int(r["seed"]))


def economy_vs_bound(
    runs: list[dict[str, Any]], controller: str, bound: str = "truth_bound"
) -> dict[str, Any]:
    """Grip against the truth bound on the same run: per run the controller's mean grip over the
    bound's mean grip on the same object, case and seed (the pour and the suite within the
    limit); runs where either dropped are left out and counted. The headline is the mean over
    objects of the per-object mean, with the worst object."""
    ok = ok_runs(runs)
    ref = {
        _pair_key(r): r
        for r in ok
        if r["controller"] == bound and (r["protocol"] == "table1" or r.get("below_limit"))
    }
    per_obj: dict[str, list[float]] = {}
    left_out = unpaired = 0
    for r in ok:
        if r["controller"] != controller or not (r["protocol"] == "table1" or r.get("below_limit")):
            continue
        b = ref.get(_pair_key(r))
        if b is None:
            unpaired += 1
            continue
        if r["dropped"] or b["dropped"] or not r.get("mean_force_n") or not b.get("mean_force_n"):
            left_out += 1
            continue
        per_obj.setdefault(r["object"], []).append(r["mean_force_n"] / b["mean_force_n"])
    obj_means = {o: float(np.mean(v)) for o, v in per_obj.items()}
    return {
        "runs": sum(len(v) for v in per_obj.values()),
        "left_out_dropped": left_out,
        "unpaired": unpaired,
        "per_object": {o: rnd(v) for o, v in sorted(obj_means.items())},
        "mean": rnd(mean_of(obj_means.values())),
        "worst_object": max(obj_means, key=lambda o: obj_means[o]) if obj_means else None,
        "worst": rnd(max(obj_means.values())) if obj_means else None,
    }


def fmt(x: Any, nd: int = 2, unit: str = "") -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{nd}f}{unit}"
    return f"{x}{unit}"


def within_limit(r: dict[str, Any]) -> bool:
    """The run's load stayed within what two pads hold at the object's force cap."""
    if r["protocol"] == "table1":
        return float(r["full_g"]) <= float(r["limit_g"]) + 1e-6
    return bool(r.get("below_limit"))


def economy(runs: list[dict[str, Any]], controller: str) -> dict[str, Any]:
    """Grip economy and recovery of one controller over the pour and the suite runs (below the
    limit): mean and worst per-object grip / minimum, mean excess force (N), and how many of
    the runs that entered ADAPT came back to HOLD."""
    rs = [
        r
        for r in ok_runs(runs)
        if r["controller"] == controller and (r["protocol"] == "table1" or r.get("below_limit"))
    ]
    per_obj: dict[str, list[float]] = {}
    per_need: dict[str, list[float]] = {}
    for r in rs:
        if r.get("mean_force_ratio") is not None:
            per_obj.setdefault(r["object"], []).append(float(r["mean_force_ratio"]))
        need = r.get("need_force_ratio", r.get("mean_force_ratio"))
        if need is not None:
            per_need.setdefault(r["object"], []).append(float(need))
    obj_means = {o: float(np.mean(v)) for o, v in per_obj.items()}
    need_means = {o: float(np.mean(v)) for o, v in per_need.items()}
    # Recovery counts the runs whose load stayed within the physical limit: a pour past what the
    # pads hold at the object's force cap (full > limit) ends in a drop whatever the controller
    # does, so it has no "after the pour" to recover in.
    entered = [r for r in rs if r.get("entered_adapt") and within_limit(r)]
    return {
        "runs": len(rs),
        "mean_force_ratio": rnd(mean_of(obj_means.values())),
        "worst_object": max(obj_means, key=lambda o: obj_means[o]) if obj_means else None,
        "worst_force_ratio": rnd(max(obj_means.values())) if obj_means else None,
        # The same with the periodic cases' need at its per-cycle peak (need_force_ratio).
        "need_force_ratio": rnd(mean_of(need_means.values())),
        "worst_need_object": max(need_means, key=lambda o: need_means[o]) if need_means else None,
        "worst_need_force_ratio": rnd(max(need_means.values())) if need_means else None,
        "excess_force_n": rnd(mean_of(r.get("excess_force_n") for r in rs)),
        "adapt_entered": len(entered),
        "adapt_recovered": sum(1 for r in entered if r.get("recovered")),
    }


def initial_grasp_summary(runs: list[dict[str, Any]], controller: str) -> dict[str, Any]:
    """Over the pour runs: per object the mean grip at the first hold over the empty object's
    minimum, and the share of runs that slipped or fell at the lift."""
    rs = [r for r in ok_runs(runs) if r["controller"] == controller and r["protocol"] == "table1"]
    per: dict[str, list[float]] = {}
    for r in rs:
        if r.get("initial_force_ratio") is not None:
            per.setdefault(r["object"], []).append(float(r["initial_force_ratio"]))
    slipped = sum(1 for r in rs if r.get("lift_slipped"))
    return {
        "runs": len(rs),
        "per_object": {o: rnd(float(np.mean(v))) for o, v in sorted(per.items())},
        "lift_slipped": slipped,
    }
