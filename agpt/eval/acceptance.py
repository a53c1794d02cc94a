"""The report's acceptance lines ("what must be shown"), each computed from the aggregates and
the runs, with the truth bound's figure beside each load-tracking target."""

from __future__ import annotations

from typing import Any

import numpy as np

from agpt.eval.aggregate import (
    WITHIN_LIMIT,
    economy,
    fmt,
    initial_grasp_summary,
    mean_of,
    ok_runs,
)
from agpt.eval.controllers import LABELS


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
            fa = mean_of(r["controllers"]["he_agpt"]["mean_force_ratio"] for r in rows)
            fb = mean_of(r["controllers"]["slip_servo"]["mean_force_ratio"] for r in rows)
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
    return f" (truth bound: {fmt(min(vals))}-{fmt(max(vals))}x)" if vals else ""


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
        f" (truth bound: mean {fmt(e['mean_force_ratio'])}x, worst {e['worst_object']} "
        f"{fmt(e['worst_force_ratio'])}x, excess {fmt(e['excess_force_n'])} N)"
    )


def _bound_suite(suite: dict[str, Any]) -> str:
    b = suite["per_controller"].get(_BOUND)
    if not b:
        return ""
    return (
        f" (truth bound: {b['drops_below_limit']} drops, median reaction "
        f"{fmt(b['reaction_s_median'], 3)} s)"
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
            + ", ".join(f"{o} {fmt(v)}" for o, v in g["per_object"].items())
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
            f"mean {fmt(e['mean_force_ratio'])}x, worst {e['worst_object']} "
            f"{fmt(e['worst_force_ratio'])}x, excess {fmt(e['excess_force_n'])} N"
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
                f"{fmt(react, 3)} s from the onset, "
                f"{fmt(s.get('slip_reaction_s_median'), 3)} s from the first slip"
                + _bound_suite(suite),
            )
    # Side by side: he-AGPT ahead of the others on drops and grip force, 90 % of the expert.
    others = [c for c in ("he_agpt_paper", "slip_servo", "no_adapt") if c in ctrls]
    if rows and others:

        def drops(c: str) -> int:
            n = sum(
                1
                for r in ok_runs(runs)
                if r["controller"] == c and r["protocol"] == "table1" and r["dropped"]
            )
            n += sum(
                1
                for r in ok_runs(runs)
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
            parts.append(f"{LABELS[c]}: {d} drops, {fmt(f)}x")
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
            f"he-AGPT: {he_d} drops, {fmt(he_f)}x; "
            + "; ".join(parts)
            + (f"; held weight {100 * share:.0f} % of the expert's" if share is not None else ""),
        )
    return out
