"""From run results to the report: aggregates, acceptance lines, Markdown, JSON and PNG.

Everything written here is computed from the results passed in; no sentence of the report is
fixed in advance except the description of the method. :func:`write_report` takes the result
dict that :func:`agpt.eval.cli.evaluate` builds (or one read back from ``results.json``), so a
report can be re-rendered without re-running the simulations.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from agpt.eval.paper import TABLE_I
from agpt.eval.protocol import CONTROLLERS, LABELS

REPORT_MD = "report.md"
RESULTS_JSON = "results.json"
BARS_PNG = "table1_bars.png"
TYPICAL_PNG = "typical_run.png"
SUITE_PNG = "suite.png"
WITHIN_LIMIT = 0.10  # "within 10 % of each object's physical limit"

_COLOURS = {
    "no_adapt": "#9e9e9e",
    "he_agpt": "#1f77b4",
    "he_agpt_paper": "#9467bd",
    "slip_servo": "#ff7f0e",
    "expert": "#2ca02c",
    "truth_bound": "#8c564b",
}


# -- aggregation -------------------------------------------------------------------------------
def _mean(xs: Iterable[float | None]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return float(np.mean(v)) if v else None


def _sd(xs: Iterable[float | None]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return float(np.std(v, ddof=1)) if len(v) > 1 else (0.0 if v else None)


def _median(xs: Iterable[float | None]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return float(np.median(v)) if v else None


def _rnd(x: float | None, nd: int = 3) -> float | None:
    return None if x is None else round(x, nd)


def _ok(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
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
            ok = _ok(cr)
            held = [r["held_g"] for r in ok]
            row["controllers"][c] = {
                "n": len(ok),
                "errors": len(cr) - len(ok),
                "held_mean_g": _rnd(_mean(held), 2),
                "held_sd_g": _rnd(_sd(held), 2),
                "held_min_g": _rnd(min(held), 2) if held else None,
                "held_max_g": _rnd(max(held), 2) if held else None,
                "held_any_mean_g": _rnd(_mean(r["held_any_g"] for r in ok), 2),
                "fraction_of_limit": _rnd(_mean(held) / limit, 4) if held and limit else None,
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
                "mean_force_ratio": _rnd(_mean(r.get("mean_force_ratio") for r in ok)),
                "mean_force_n": _rnd(_mean(r.get("mean_force_n") for r in ok)),
            }
        no = row["controllers"].get("no_adapt", {}).get("held_mean_g")
        he = row["controllers"].get("he_agpt", {}).get("held_mean_g")
        # gain_unbounded: no adaptation held nothing and he-AGPT held something.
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
        ok = _ok(cr)
        below = [r for r in ok if r.get("below_limit")]
        above = [r for r in ok if not r.get("below_limit")]
        reactions = [r.get("reaction_s") for r in below]
        per_controller[c] = {
            "runs": len(cr),
            "errors": len(cr) - len(ok),
            "below_limit_runs": len(below),
            "drops_below_limit": sum(1 for r in below if not r["success"]),
            "drops_before_onset_below_limit": sum(
                1 for r in below if not r["success"] and r.get("dropped_before_onset")
            ),
            "drops_above_limit": sum(1 for r in above if not r["success"]),
            "above_limit_runs": len(above),
            "success_rate_below_limit": _rnd(
                sum(1 for r in below if r["success"]) / len(below) if below else None, 4
            ),
            "crushes": sum(1 for r in ok if r["crushed"]),
            "crushes_below_limit": sum(1 for r in below if r["crushed"]),
            "slip_mm_median": _rnd(_median(r.get("slip_mm") for r in below)),
            "slip_mm_mean": _rnd(_mean(r.get("slip_mm") for r in below)),
            "mean_force_ratio": _rnd(_mean(r.get("mean_force_ratio") for r in below)),
            "peak_force_ratio": _rnd(_mean(r.get("peak_force_ratio") for r in below)),
            "reaction_s_median": _rnd(_median(reactions), 4),
            "no_reaction_runs": sum(1 for x in reactions if x is None),
            "slip_reaction_s_median": _rnd(_median(r.get("slip_reaction_s") for r in below), 4),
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
                "mean_force_ratio": _rnd(_mean(r.get("mean_force_ratio") for r in cc)),
                "slip_mm_median": _rnd(_median(r.get("slip_mm") for r in cc)),
                "reaction_s_median": _rnd(_median(r.get("reaction_s") for r in cc), 4),
            }
    return {"per_controller": per_controller, "per_case": per_case}


# -- acceptance ("what must be shown") -------------------------------------------------------------
def acceptance(table1: list[dict[str, Any]], suite: dict[str, Any] | None) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []

    def line(ident: str, text: str, met: bool | None, detail: str) -> None:
        out.append({"id": ident, "criterion": text, "met": met, "detail": detail})

    def held(row: dict[str, Any], c: str) -> float | None:
        v = row["controllers"].get(c, {}).get("held_mean_g")
        return None if v is None else float(v)

    # 1. every object gains at least the paper's relative gain.
    parts, met1 = [], True
    rows = [r for r in table1 if held(r, "no_adapt") is not None and held(r, "he_agpt") is not None]
    for r in rows:
        g, pg = r["gain"], r["paper_gain"]
        need = max(pg, 1.0) if pg is not None else 1.0
        ok = bool(r.get("gain_unbounded")) or (g is not None and g > 1.0 and g >= need)
        met1 = met1 and ok
        gs = "unbounded" if r.get("gain_unbounded") else ("n/a" if g is None else f"{g:.2f}")
        want = ">1" if pg is None else f"{pg:.2f}"
        parts.append(f"{r['object']} {gs} (need {want}{'' if ok else ', NOT MET'})")
    line(
        "gain",
        "With adaptation every test object holds more than without, by at least the paper's "
        "relative gain",
        met1 if rows else None,
        "he-AGPT / no adaptation, mean held: " + "; ".join(parts) if parts else "no runs",
    )
    # 2. adaptive within 10 % of the physical limit.
    parts, met2 = [], True
    rows = [r for r in table1 if held(r, "he_agpt") is not None and r["limit_g"]]
    worst: tuple[float, str] | None = None
    for r in rows:
        frac = (held(r, "he_agpt") or 0.0) / r["limit_g"]
        ok = frac >= 1.0 - WITHIN_LIMIT
        met2 = met2 and ok
        if worst is None or frac < worst[0]:
            worst = (frac, r["object"])
        parts.append(f"{r['object']} {100 * frac:.0f} %{'' if ok else ' NOT MET'}")
    detail = "he-AGPT mean held / physical limit: " + "; ".join(parts)
    if worst is not None and not met2:
        detail += (
            f". Worst: {worst[1]}, {100 * (1 - WITHIN_LIMIT - worst[0]):.0f} points short of 90 %"
        )
    line(
        "limit",
        "The adaptive grasp comes within 10 % of each object's physical limit",
        met2 if rows else None,
        detail if rows else "no runs",
    )
    # 3. no drops in the suite below the limit.
    if suite and "he_agpt" in suite["per_controller"]:
        s = suite["per_controller"]["he_agpt"]
        crushed_below = s.get("crushes_below_limit", 0)
        failing = [
            f"{case} ({v['he_agpt']['below_limit_runs'] - v['he_agpt']['success_below_limit']})"
            for case, v in suite["per_case"].items()
            if "he_agpt" in v
            and v["he_agpt"]["success_below_limit"] < v["he_agpt"]["below_limit_runs"]
        ]
        line(
            "suite_drops",
            "No drops in the disturbance suite below the physical limit (he-AGPT)",
            s["drops_below_limit"] == 0 if s["below_limit_runs"] else None,
            f"{s['drops_below_limit']} drops in {s['below_limit_runs']} below-limit runs"
            + (
                f" ({s.get('drops_before_onset_below_limit', 0)} of them before the disturbance "
                "started: the grasp or the lift failed)"
                if s.get("drops_before_onset_below_limit")
                else ""
            )
            + (f"; by case: {', '.join(failing)}" if failing else "")
            + f"; {crushed_below} of the below-limit runs crushed the object (not a drop)"
            + f" ({s['above_limit_runs']} runs above the limit not counted, "
            f"{s['drops_above_limit']} of them dropped)",
        )
    else:
        line(
            "suite_drops",
            "No drops in the disturbance suite below the physical limit",
            None,
            "suite not run",
        )
    # 4. he-AGPT vs the slip servo.
    rows = [
        r for r in table1 if held(r, "he_agpt") is not None and held(r, "slip_servo") is not None
    ]
    if rows:
        he = float(np.mean([(held(r, "he_agpt") or 0.0) / r["limit_g"] for r in rows]))
        sv = float(np.mean([(held(r, "slip_servo") or 0.0) / r["limit_g"] for r in rows]))
        match = he >= sv
        detail = (
            f"weight held (mean fraction of the limit over {len(rows)} objects): he-AGPT "
            f"{100 * he:.1f} %, slip servo {100 * sv:.1f} % ({100 * (he - sv):+.1f} points, "
            f"{'matches' if match else 'does NOT match'})"
        )
        beats_force = beats_drops = False
        if suite and {"he_agpt", "slip_servo"} <= set(suite["per_controller"]):
            a, b = suite["per_controller"]["he_agpt"], suite["per_controller"]["slip_servo"]
            fa, fb = a["mean_force_ratio"], b["mean_force_ratio"]
            beats_force = fa is not None and fb is not None and fa < fb
            da = a["drops_below_limit"] + sum(r["controllers"]["he_agpt"]["drops"] for r in rows)
            db = b["drops_below_limit"] + sum(r["controllers"]["slip_servo"]["drops"] for r in rows)
            beats_drops = da < db
            detail += (
                f"; grip force / minimum in the suite: he-AGPT {fa}, slip servo {fb} "
                f"({'lower' if beats_force else 'NOT lower'}); drops (Table I + suite below "
                f"the limit): he-AGPT {da}, slip servo {db} "
                f"({'fewer' if beats_drops else 'NOT fewer'})"
            )
        else:
            detail += "; suite not run, grip force and drops from Table I only"
            fa = _mean(r["controllers"]["he_agpt"]["mean_force_ratio"] for r in rows)
            fb = _mean(r["controllers"]["slip_servo"]["mean_force_ratio"] for r in rows)
            beats_force = fa is not None and fb is not None and fa < fb
        line(
            "vs_slip_servo",
            "he-AGPT at least matches the slip servo on weight held and beats it on grip force "
            "or drops",
            match and (beats_force or beats_drops),
            detail,
        )
    else:
        line("vs_slip_servo", "he-AGPT vs the slip servo", None, "not both run")
    return out


_BOUND = "truth_bound"


def _bound_initial(runs: list[dict[str, Any]]) -> str:
    """What the truth bound reaches on the initial grasp ('' when it was not run)."""
    g = initial_grasp_summary(runs, _BOUND)
    if not g["runs"]:
        return ""
    vals = [v for v in g["per_object"].values() if v is not None]
    return f" (truth bound: {_fmt(min(vals))}-{_fmt(max(vals))}x)" if vals else ""


def _bound_pour(table1: list[dict[str, Any]]) -> str:
    fr = [
        r["controllers"][_BOUND]["held_mean_g"] / r["limit_g"]
        for r in table1
        if r["controllers"].get(_BOUND, {}).get("held_mean_g") is not None
    ]
    if not fr:
        return ""
    return f" (truth bound: mean {100 * float(np.mean(fr)):.0f} %, worst {100 * min(fr):.0f} %)"


def _bound_economy(runs: list[dict[str, Any]]) -> str:
    e = economy(runs, _BOUND)
    if not e["runs"]:
        return ""
    return (
        f" (truth bound: mean {_fmt(e['mean_force_ratio'])}x, worst {e['worst_object']} "
        f"{_fmt(e['worst_force_ratio'])}x, excess {_fmt(e['excess_force_n'])} N)"
    )


def _bound_suite(suite: dict[str, Any]) -> str:
    b = suite["per_controller"].get(_BOUND)
    if not b:
        return ""
    return (
        f" (truth bound: {b['drops_below_limit']} drops, median reaction "
        f"{_fmt(b['reaction_s_median'], 3)} s)"
    )


def acceptance_load_tracking(
    table1: list[dict[str, Any]], suite: dict[str, Any] | None, runs: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The load-tracking targets (docs/evaluation.md): initial grasp, pour, economy, suite,
    the side-by-side; each line MET / NOT MET with the numbers."""
    out: list[dict[str, Any]] = []

    def line(ident: str, text: str, met: bool | None, detail: str) -> None:
        out.append({"id": ident, "criterion": text, "met": met, "detail": detail})

    ctrls = {r["controller"] for r in runs}
    if "he_agpt" not in ctrls:
        return out
    g = initial_grasp_summary(runs, "he_agpt")
    if g["runs"]:
        over = {o: v for o, v in g["per_object"].items() if v is None or v > 1.3}
        share = 1.0 - g["lift_slipped"] / g["runs"]
        line(
            "initial_grasp",
            "Initial grasp at most 1.3x the empty object's minimum on every test object, no slip "
            "or drop at the lift in at least 99 % of runs",
            (not over and share >= 0.99) if g["per_object"] else None,
            "grip / minimum at the first hold: "
            + ", ".join(f"{o} {_fmt(v)}" for o, v in g["per_object"].items())
            + f"; lift without slip or drop {100 * share:.0f} % of {g['runs']} runs"
            + _bound_initial(runs),
        )
    rows = [r for r in table1 if r["controllers"].get("he_agpt", {}).get("held_mean_g") is not None]
    if rows:
        fr = {r["object"]: r["controllers"]["he_agpt"]["held_mean_g"] / r["limit_g"] for r in rows}
        crushed = sum(r["controllers"]["he_agpt"].get("crushes", 0) for r in rows)
        mean_fr = float(np.mean(list(fr.values())))
        line(
            "pour_limit",
            "Pour: mean held at least 95 % of the physical limit, every object at least 90 %, "
            "no crushed run",
            mean_fr >= 0.95 and min(fr.values()) >= 0.90 and crushed == 0,
            f"mean {100 * mean_fr:.0f} %; "
            + ", ".join(f"{o} {100 * v:.0f} %" for o, v in fr.items())
            + f"; crushed runs {crushed}"
            + _bound_pour(table1),
        )
    e = economy(runs, "he_agpt")
    if e["runs"]:
        ok = (
            e["mean_force_ratio"] is not None
            and e["mean_force_ratio"] <= 1.3
            and (e["worst_force_ratio"] or 0.0) <= 1.6
            and e["excess_force_n"] is not None
            and e["excess_force_n"] <= 0.6
        )
        line(
            "economy",
            "Grip economy over the pour and the suite: mean grip at most 1.3x the minimum, no "
            "object above 1.6x, mean excess at most 0.6 N",
            ok,
            f"mean {_fmt(e['mean_force_ratio'])}x, worst {e['worst_object']} "
            f"{_fmt(e['worst_force_ratio'])}x, excess {_fmt(e['excess_force_n'])} N"
            + _bound_economy(runs),
        )
        rec = e["adapt_recovered"] / e["adapt_entered"] if e["adapt_entered"] else None
        if suite and "he_agpt" in suite["per_controller"]:
            s = suite["per_controller"]["he_agpt"]
            react = s.get("reaction_s_median")
            ok = (
                s["drops_below_limit"] == 0
                and s.get("crushes_below_limit", 0) == 0
                and (rec is None or rec >= 0.95)
                and react is not None
                and react <= 0.075
            )
            line(
                "suite_tracking",
                "Suite: no drop and no crush below the limit, ADAPT back to HOLD in at least 95 % "
                "of the runs that entered it, median reaction at most 75 ms",
                ok,
                f"drops {s['drops_below_limit']}, crushes {s.get('crushes_below_limit', 0)} in "
                f"{s['below_limit_runs']} below-limit runs; ADAPT -> HOLD "
                f"{e['adapt_recovered']}/{e['adapt_entered']}; median reaction "
                f"{_fmt(react, 3)} s from the onset, "
                f"{_fmt(s.get('slip_reaction_s_median'), 3)} s from the first slip"
                + _bound_suite(suite),
            )
    # Side by side: he-AGPT ahead of the others on drops and grip force, 90 % of the expert.
    others = [c for c in ("he_agpt_paper", "slip_servo", "no_adapt") if c in ctrls]
    if rows and others:

        def drops(c: str) -> int:
            n = sum(
                1
                for r in _ok(runs)
                if r["controller"] == c and r["protocol"] == "table1" and r["dropped"]
            )
            n += sum(
                1
                for r in _ok(runs)
                if r["controller"] == c
                and r["protocol"] == "suite"
                and r.get("below_limit")
                and r["dropped"]
            )
            return n

        he_d, he_f = drops("he_agpt"), economy(runs, "he_agpt")["mean_force_ratio"]
        parts, ok = [], True
        for c in others:
            d, f = drops(c), economy(runs, c)["mean_force_ratio"]
            ahead = he_d <= d and he_f is not None and f is not None and he_f <= f
            ok = ok and ahead
            parts.append(f"{LABELS[c]}: {d} drops, {_fmt(f)}x")
        ex = [r for r in rows if r["controllers"].get("expert", {}).get("held_mean_g") is not None]
        share = None
        if ex:
            share = sum(r["controllers"]["he_agpt"]["held_mean_g"] for r in ex) / max(
                sum(r["controllers"]["expert"]["held_mean_g"] for r in ex), 1e-9
            )
            ok = ok and share >= 0.9
        line(
            "side_by_side",
            "he-AGPT ahead of the paper's law, the slip servo and no adaptation on drops and grip "
            "force, and at least 90 % of the scripted expert's held weight",
            ok,
            f"he-AGPT: {he_d} drops, {_fmt(he_f)}x; "
            + "; ".join(parts)
            + (f"; held weight {100 * share:.0f} % of the expert's" if share is not None else ""),
        )
    return out


# -- Markdown ----------------------------------------------------------------------------------
def _cell(stats: dict[str, Any] | None) -> str:
    if not stats or stats.get("held_mean_g") is None:
        return "–"
    s = f"{stats['held_mean_g']:.0f}"
    if stats["n"] > 1 and stats.get("held_sd_g") is not None:
        s += f" ± {stats['held_sd_g']:.0f}"
    notes = []
    if stats["drops"]:
        notes.append(f"{stats['drops']}↓")
    if stats["crushes"]:
        n, at = stats["crushes"], stats.get("crushes_at_grasp", 0)
        if at == n:
            notes.append(f"{n}✕ at grasp")
        else:
            notes.append(f"{n}✕" + (f", {at} of them at grasp" if at else ""))
    if stats["errors"]:
        notes.append(f"{stats['errors']} err")
    return s + (f" ({', '.join(notes)})" if notes else "")


def _fmt(x: Any, nd: int = 2, unit: str = "") -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{nd}f}{unit}"
    return f"{x}{unit}"


def _within_limit(r: dict[str, Any]) -> bool:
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
        for r in _ok(runs)
        if r["controller"] == controller and (r["protocol"] == "table1" or r.get("below_limit"))
    ]
    per_obj: dict[str, list[float]] = {}
    for r in rs:
        if r.get("mean_force_ratio") is not None:
            per_obj.setdefault(r["object"], []).append(float(r["mean_force_ratio"]))
    obj_means = {o: float(np.mean(v)) for o, v in per_obj.items()}
    # Recovery counts the runs whose load stayed within the physical limit: a pour past what the
    # pads hold at the object's force cap (full > limit) ends in a drop whatever the controller
    # does, so it has no "after the pour" to recover in.
    entered = [r for r in rs if r.get("entered_adapt") and _within_limit(r)]
    return {
        "runs": len(rs),
        "mean_force_ratio": _rnd(_mean(obj_means.values())),
        "worst_object": max(obj_means, key=lambda o: obj_means[o]) if obj_means else None,
        "worst_force_ratio": _rnd(max(obj_means.values())) if obj_means else None,
        "excess_force_n": _rnd(_mean(r.get("excess_force_n") for r in rs)),
        "adapt_entered": len(entered),
        "adapt_recovered": sum(1 for r in entered if r.get("recovered")),
    }


def initial_grasp_summary(runs: list[dict[str, Any]], controller: str) -> dict[str, Any]:
    """Over the pour runs: per object the mean grip at the first hold over the empty object's
    minimum, and the share of runs that slipped or fell at the lift."""
    rs = [r for r in _ok(runs) if r["controller"] == controller and r["protocol"] == "table1"]
    per: dict[str, list[float]] = {}
    for r in rs:
        if r.get("initial_force_ratio") is not None:
            per.setdefault(r["object"], []).append(float(r["initial_force_ratio"]))
    slipped = sum(1 for r in rs if r.get("lift_slipped"))
    return {
        "runs": len(rs),
        "per_object": {o: _rnd(float(np.mean(v))) for o, v in sorted(per.items())},
        "lift_slipped": slipped,
    }


def _economy_lines(runs: list[dict[str, Any]], ctrls: list[str]) -> list[str]:
    lines = ["", "## Initial grasp", ""]
    lines.append(
        "Grip force over the first 0.5 s of the first hold (before the pour) over the minimum "
        "that holds the empty object (load / 2μ), mean over seeds; slipped = runs where the "
        "object moved more than 1 mm in the fingers, or fell, by the first hold."
    )
    lines.append("")
    objs = sorted({r["object"] for r in runs if r["protocol"] == "table1"})
    head = ["controller", *objs, "slipped at the lift"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for c in ctrls:
        g = initial_grasp_summary(runs, c)
        if not g["runs"]:
            continue
        cells = [_fmt(g["per_object"].get(o)) for o in objs]
        lines.append(
            f"| {LABELS[c]} | " + " | ".join(cells) + f" | {g['lift_slipped']}/{g['runs']} |"
        )
    lines += ["", "## Grip economy and recovery", ""]
    lines.append(
        "Over the pour runs and the suite runs below the limit: grip / minimum = mean normal force "
        "over the minimum that holds (load / 2μ), averaged per object, then over objects; excess "
        "= mean (grip − minimum) in N over all runs; recovery = runs that came back from ADAPT to "
        "HOLD / runs that entered ADAPT, over the runs whose load stayed within the physical limit "
        "(a pour past it ends in a drop whatever the controller does)."
    )
    lines.append("")
    head = ["controller", "grip / minimum (mean)", "worst object", "excess N", "ADAPT → HOLD"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for c in ctrls:
        e = economy(runs, c)
        if not e["runs"]:
            continue
        worst = f"{e['worst_object']} {_fmt(e['worst_force_ratio'])}" if e["worst_object"] else "–"
        rec = (
            f"{e['adapt_recovered']}/{e['adapt_entered']}"
            f" ({100.0 * e['adapt_recovered'] / e['adapt_entered']:.0f} %)"
            if e["adapt_entered"]
            else "–"
        )
        lines.append(
            f"| {LABELS[c]} | {_fmt(e['mean_force_ratio'])} | {worst} | "
            f"{_fmt(e['excess_force_n'])} | {rec} |"
        )
    return lines


def render_markdown(data: dict[str, Any]) -> str:
    meta = data["meta"]
    ctrls = [c for c in CONTROLLERS if c in meta["controllers"]]
    lines: list[str] = ["# Evaluation report", ""]
    lines.append(
        "Generated by `agpt-eval` from the measured runs in `results.json`; method in "
        "[docs/evaluation.md](../evaluation.md). Re-run the command below to regenerate."
    )
    lines.append("")
    if meta.get("placeholder_models"):
        lines += [
            "> **PLACEHOLDER MODELS.** The model files in `models/` carry `agpt.placeholder=1` "
            "(untrained). The he-AGPT and no-adaptation numbers below only show that the pipeline "
            "runs; they say nothing about the method. Re-run with the trained models.",
            "",
        ]
    if meta.get("models_changed_during_run"):
        lines += [
            "> **THE MODEL FILES CHANGED DURING THIS RUN.** Some runs used the old models, some "
            "the new ones; re-run the command.",
            "",
        ]
    lines += [
        f"- command: `{meta['command']}`",
        f"- wall time: {meta['wall_s']:.0f} s for {meta['runs']} runs "
        f"({meta['sim_s']:.0f} s simulated) with {meta['jobs']} worker(s) on a "
        f"{meta['cpu_count']}-core machine (load average {meta['load_average']} at start)",
        f"- objects: {meta['objects']} ({len(data['table1'])}); seeds: {meta['seeds']}; "
        f"pour: {meta['pour_rate_g_s']:g} g/s from {meta['pour_start_s']:g} s after the first "
        f"hold; suite seeds: {meta.get('suite_seeds', '–')}",
        "- models: "
        + "; ".join(
            f"{k} {v['sha256'][:12]}{' (placeholder)' if v['placeholder'] else ''}, "
            f"data {v['data_hash']}"
            for k, v in meta["models"].items()
        ),
        f"- slip servo: slip_threshold {meta['servo']['slip_threshold']}, hold_gain_units "
        f"{meta['servo']['hold_gain_units']} ({meta['servo_source']})",
    ]
    if meta.get("he_agpt_config"):
        changed = ", ".join(f"{k} = {v}" for k, v in meta["he_agpt_config"].items())
        lines.append(f"- he-AGPT's controller config changed from the shipped defaults: {changed}")
    unstable = [r for r in data.get("runs", []) if r.get("sim_unstable_t_s") is not None]
    if unstable:
        after = sum(
            1
            for r in unstable
            if r.get("drop_t_s") is not None and r["sim_unstable_t_s"] >= r["drop_t_s"]
        )
        lines += [
            f"- simulator: MuJoCo reset an unstable state in {len(unstable)} run(s), {after} of "
            "them after the drop (the figures stop at the drop): "
            + ", ".join(f"{r['key']} at {r['sim_unstable_t_s']:.2f} s" for r in unstable[:6])
            + (" ..." if len(unstable) > 6 else ""),
        ]
    lines += [
        "",
        "## Acceptance (issue 8)",
        "",
    ]
    for a in data["acceptance"]:
        mark = {True: "MET", False: "NOT MET", None: "NOT EVALUATED"}[a["met"]]
        lines.append(f"- **{mark}** — {a['criterion']}. {a['detail']}.")
    if meta.get("placeholder_models"):
        lines.append("- (placeholder models: these lines test the pipeline, not the method)")
    tracking = data.get("acceptance_load_tracking") or []
    if tracking:
        lines += ["", "## Acceptance (load tracking with the least force)", ""]
        for a in tracking:
            mark = {True: "MET", False: "NOT MET", None: "NOT EVALUATED"}[a["met"]]
            lines.append(f"- **{mark}** — {a['criterion']}. {a['detail']}.")
    lines += ["", "## Table I: heaviest weight held while water is poured in (g)", ""]
    lines.append(
        "Mean ± sd over seeds of the heaviest true mass held intact (not dropped, not crushed); "
        "↓ = runs that dropped, ✕ = runs that crushed the object (“at grasp”: before the first "
        "hold, i.e. at contact or while loading; a pad's force above its "
        "`crush_force_n`; mass counted up to the crush; a flag within 0.25 s before a drop is the "
        "slip-out transient and not counted). Limit = `holding_limit_g(20 N)`: the "
        "most two pads hold at the object's force cap, or its full mass."
    )
    lines.append("")
    head = ["object", "paper w/o", "paper with", "paper gain"]
    head += [LABELS[c] for c in ctrls]
    head += ["our gain", "limit"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in data["table1"]:
        cells = [
            r["object"],
            _fmt(r["paper_without_g"], 0),
            _fmt(r["paper_with_g"], 0),
            _fmt(r["paper_gain"], 2),
        ]
        cells += [_cell(r["controllers"].get(c)) for c in ctrls]
        gain = "∞ (w/o held 0)" if r.get("gain_unbounded") else _fmt(r.get("gain"), 2)
        cells += [gain, _fmt(r["limit_g"], 0)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Mean grip force during the pour relative to the minimum needed (load / 2μ):", ""]
    head = ["object", *[LABELS[c] for c in ctrls]]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in data["table1"]:
        cells = [r["object"]]
        cells += [_fmt(r["controllers"].get(c, {}).get("mean_force_ratio"), 2) for c in ctrls]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Heaviest weight held counting crushed runs too (mean over seeds, g): what the grip "
        "carried, whether or not the wall survived:",
        "",
    ]
    head = ["object", *[LABELS[c] for c in ctrls], "limit", "full"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in data["table1"]:
        cells = [r["object"]]
        cells += [_fmt(r["controllers"].get(c, {}).get("held_any_mean_g"), 0) for c in ctrls]
        cells += [_fmt(r["limit_g"], 0), _fmt(r.get("full_g"), 0)]
        lines.append("| " + " | ".join(cells) + " |")
    suite = data.get("suite")
    if suite:
        lines += ["", "## Disturbance suite", ""]
        lines.append(
            "Over the runs below the physical limit: success = no drop (drops before onset: the "
            "object was lost at the grasp or the lift, before the disturbance); slip = object "
            "travel relative to the fingers from the onset (truth); force ratio = grip force / "
            "minimum needed over the disturbance window; reaction = onset to the first tightening "
            "command; slip reaction = the first slip (0.1 mm in the fingers, truth) to the first "
            "tightening after it (people: about 74 ms; Johansson & Westling 1987)."
        )
        lines.append("")
        head = [
            "controller",
            "success (below limit)",
            "drops before onset",
            "drops above limit",
            "crushes",
            "slip mm (median)",
            "force ratio mean",
            "force ratio peak",
            "reaction s (median)",
            "no reaction",
            "slip reaction s (median)",
        ]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for c in ctrls:
            s = suite["per_controller"].get(c)
            if not s:
                continue
            ok = s["below_limit_runs"] - s["drops_below_limit"]
            lines.append(
                "| "
                + " | ".join(
                    [
                        LABELS[c],
                        f"{ok}/{s['below_limit_runs']}",
                        str(s.get("drops_before_onset_below_limit", 0)),
                        f"{s['drops_above_limit']}/{s['above_limit_runs']}",
                        str(s["crushes"]),
                        _fmt(s["slip_mm_median"], 2),
                        _fmt(s["mean_force_ratio"], 2),
                        _fmt(s["peak_force_ratio"], 2),
                        _fmt(s["reaction_s_median"], 3),
                        f"{s['no_reaction_runs']}",
                        _fmt(s.get("slip_reaction_s_median"), 3),
                    ]
                )
                + " |"
            )
        lines += [
            "",
            "Per case: runs without a drop / runs (below-limit runs in brackets when fewer):",
            "",
        ]
        head = ["case", *[LABELS[c] for c in ctrls]]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for case, v in suite["per_case"].items():
            cells = [case]
            for c in ctrls:
                x = v.get(c)
                if not x:
                    cells.append("–")
                    continue
                cell = f"{x['success']}/{x['runs']}"
                if x["below_limit_runs"] < x["runs"]:
                    cell += f" ({x['success_below_limit']}/{x['below_limit_runs']})"
                cells.append(cell)
            lines.append("| " + " | ".join(cells) + " |")
    lines += _economy_lines(data["runs"], ctrls)
    tuning = meta.get("tuning")
    if tuning:
        lines += ["", "## Slip servo tuning (training objects only)", ""]
        lines.append(
            f"{tuning['protocol']}; objects: {', '.join(tuning['objects'])}. Score = mean of "
            "held/limit (pour) and no-drop-no-crush (pull); ties within 0.01 go to the lowest "
            "grip-force ratio."
        )
        lines.append("")
        lines.append("| slip_threshold | hold_gain_units | score | force ratio | chosen |")
        lines.append("|---|---|---|---|---|")
        for g in tuning["grid"]:
            lines.append(
                f"| {g['slip_threshold']} | {g['hold_gain_units']} | {g['score']:.3f} | "
                f"{_fmt(g['mean_force_ratio'], 2)} | {'yes' if g.get('chosen') else ''} |"
            )
    errors = [r for r in data["runs"] if "error" in r]
    if errors:
        lines += ["", f"## Errors ({len(errors)} runs)", ""]
        lines += [f"- `{r['key']}`: {r['error']}" for r in errors[:20]]
    lines += ["", "## Plots", ""]
    for name, title in (
        (BARS_PNG, "Table I per object"),
        (TYPICAL_PNG, "A typical pour run"),
        (SUITE_PNG, "Disturbance suite"),
    ):
        if name in data.get("plots", []):
            lines.append(f"![{title}]({name})")
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


# -- plots -------------------------------------------------------------------------------------
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_table1(data: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    rows = data["table1"]
    ctrls = [c for c in CONTROLLERS if c in data["meta"]["controllers"]]
    n = len(rows)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.5 * n + 2), 4.2), layout="constrained")
    width = 0.8 / (len(ctrls) + 1)
    x = np.arange(n)
    for i, c in enumerate(ctrls):
        means = [r["controllers"].get(c, {}).get("held_mean_g") or 0.0 for r in rows]
        sds = [r["controllers"].get(c, {}).get("held_sd_g") or 0.0 for r in rows]
        ax.bar(
            x + (i - len(ctrls) / 2) * width,
            means,
            width,
            yerr=sds,
            label=LABELS[c],
            color=_COLOURS[c],
            capsize=2,
        )
    paper_w = [r["paper_with_g"] for r in rows]
    paper_wo = [r["paper_without_g"] for r in rows]
    xs = x + (len(ctrls) / 2) * width
    if any(p is not None for p in paper_w):
        for values, marker, color, label in (
            (paper_w, "^", "k", "paper, with adaptation"),
            (paper_wo, "v", "0.5", "paper, without"),
        ):
            ys = [p if p is not None else np.nan for p in values]
            ax.scatter(xs, ys, marker=marker, color=color, zorder=3, label=label)
    for i, r in enumerate(rows):
        if r["limit_g"]:
            ax.hlines(
                r["limit_g"],
                i - 0.45,
                i + 0.45,
                colors="r",
                linestyles="--",
                lw=1,
                label="physical limit" if i == 0 else None,
            )
    ax.set_xticks(x, [r["object"] for r in rows], rotation=20)
    ax.set_ylabel("heaviest mass held (g)")
    title = "Table I protocol: pour until drop or full"
    if data["meta"].get("placeholder_models"):
        title += " — PLACEHOLDER MODELS"
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_typical(data: dict[str, Any], path: Path) -> Path | None:
    """Grip force, opening and mass over time for every controller on one object (time from
    the first hold, where the pour's clock starts)."""
    typ = data.get("typical")
    if not typ or not typ.get("series"):
        return None
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, layout="constrained")
    lo, hi = math.inf, -math.inf
    for c, s in typ["series"].items():
        if not s.get("t_s"):
            continue
        t0 = s.get("t_hold_s") or 0.0
        t = np.asarray(s["t_s"]) - t0
        show = t >= -1.5
        col = _COLOURS.get(c, "k")
        axes[0].plot(
            t[show], np.asarray(s["normal_n"])[show], color=col, lw=1.2, label=LABELS.get(c, c)
        )
        need = np.asarray(s["load_n"]) / (2.0 * typ["friction"])
        axes[0].plot(t[show], need[show], color=col, lw=0.7, ls=":")
        cmd = np.asarray(s["command"])
        axes[1].step(t[show], cmd[show], where="post", color=col, lw=1.0)
        axes[1].plot(t[show], np.asarray(s["opening"])[show], color=col, lw=0.6, alpha=0.6)
        after = t >= 0.0
        if after.any():
            lo = min(lo, float(cmd[after].min()), float(np.asarray(s["opening"])[after].min()))
            hi = max(hi, float(cmd[after].max()), float(np.asarray(s["opening"])[after].max()))
        axes[2].plot(t[show], np.asarray(s["mass_g"])[show], color=col, lw=1.2)
        if s.get("drop_t_s") is not None:
            axes[2].axvline(s["drop_t_s"] - t0, color=col, lw=0.8, ls="--")
    if math.isfinite(lo) and math.isfinite(hi):
        axes[1].set_ylim(lo - 20.0, hi + 20.0)
    for ax in axes:
        ax.axvline(0.0, color="0.6", lw=0.6)
    axes[0].set_ylabel("grip force (N)\n(dotted: minimum)")
    axes[1].set_ylabel("opening (units)\n(step: command)")
    axes[2].set_ylabel("true mass (g)\n(dashed: drop)")
    axes[2].set_xlabel(
        "time from the first hold (s); the pour starts "
        f"{data['meta'].get('pour_start_s', 1.0):g} s later"
    )
    axes[0].legend(fontsize=7)
    title = f"{typ['object']}, seed {typ['seed']}: pour at {data['meta']['pour_rate_g_s']:g} g/s"
    if data["meta"].get("placeholder_models"):
        title += " — PLACEHOLDER MODELS"
    axes[0].set_title(title)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_suite(data: dict[str, Any], path: Path) -> Path | None:
    suite = data.get("suite")
    if not suite:
        return None
    plt = _plt()
    ctrls = [c for c in CONTROLLERS if c in data["meta"]["controllers"]]
    cases = list(suite["per_case"])
    fig, axes = plt.subplots(
        2, 1, figsize=(max(7.0, 0.9 * len(cases) + 2), 6.5), layout="constrained", sharex=True
    )
    x = np.arange(len(cases))
    width = 0.8 / max(1, len(ctrls))
    for i, c in enumerate(ctrls):
        succ = []
        ratio = []
        for case in cases:
            v = suite["per_case"][case].get(c)
            succ.append(v["success"] / v["runs"] if v and v["runs"] else 0.0)
            ratio.append((v or {}).get("mean_force_ratio") or 0.0)
        off = (i - (len(ctrls) - 1) / 2) * width
        axes[0].bar(x + off, succ, width, color=_COLOURS[c], label=LABELS[c])
        axes[1].bar(x + off, ratio, width, color=_COLOURS[c])
    axes[0].set_ylabel("runs without a drop")
    axes[0].set_ylim(0, 1.05)
    axes[1].set_ylabel("grip force / minimum")
    axes[1].axhline(1.0, color="r", lw=0.8, ls="--")
    axes[1].set_yscale("log")
    axes[1].set_xticks(x, cases, rotation=30, ha="right")
    axes[0].legend(fontsize=7, ncol=2)
    title = "Disturbance suite"
    if data["meta"].get("placeholder_models"):
        title += " — PLACEHOLDER MODELS"
    axes[0].set_title(title)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# -- writing -----------------------------------------------------------------------------------
def build_report_data(
    runs: list[dict[str, Any]], meta: dict[str, Any], typical: dict[str, Any] | None = None
) -> dict[str, Any]:
    ctrls = [c for c in CONTROLLERS if c in meta["controllers"]]
    t1 = [r for r in runs if r["protocol"] == "table1"]
    su = [r for r in runs if r["protocol"] == "suite"]
    table1 = aggregate_table1(t1, ctrls)
    suite = aggregate_suite(su, ctrls) if su else None
    return {
        "meta": meta,
        "acceptance": acceptance(table1, suite),
        "acceptance_load_tracking": acceptance_load_tracking(table1, suite, runs),
        "table1": table1,
        "suite": suite,
        "typical": typical,
        "runs": runs,
    }


def write_report(data: dict[str, Any], out_dir: Path) -> list[Path]:
    """Markdown + JSON + PNGs into ``out_dir``; returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    plots: list[str] = []
    for fn, name in ((plot_table1, BARS_PNG), (plot_typical, TYPICAL_PNG), (plot_suite, SUITE_PNG)):
        p = fn(data, out_dir / name)
        if p is not None:
            paths.append(p)
            plots.append(name)
    data["plots"] = plots
    return [*write_text_outputs(data, out_dir), *paths]


def write_text_outputs(data: dict[str, Any], out_dir: Path) -> list[Path]:
    """The Markdown report and the JSON of every run (one run per line, for diffs)."""
    md = out_dir / REPORT_MD
    md.write_text(render_markdown(data), encoding="utf-8")
    js = out_dir / RESULTS_JSON
    head = {k: v for k, v in data.items() if k != "runs"}
    text = json.dumps(head, indent=1, default=_json_default)
    runs = ",\n".join(
        json.dumps(r, separators=(",", ":"), default=_json_default) for r in data.get("runs", [])
    )
    js.write_text(text[:-2] + ',\n "runs": [\n' + runs + "\n ]\n}\n", encoding="utf-8")
    return [md, js]


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def read_results(path: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return data
