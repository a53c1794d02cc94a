"""The report's acceptance lines ("what must be shown"), each computed from the aggregates and
the runs, with the truth bound's figure beside each load-tracking target."""

from __future__ import annotations

from typing import Any

import numpy as np

from agpt.eval.aggregate import (
    WITHIN_LIMIT,
    economy,
    economy_vs_bound,
    fmt,
    initial_grasp_summary,
    mean_of,
    ok_runs,
)
from agpt.eval.controllers import LABELS, SHIPPED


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
    rows = [r for r in table1 if held(r, "no_adapt") is not None and held(r, SHIPPED) is not None]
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
        (f"{LABELS[SHIPPED]} / no adaptation, mean held: " + "; ".join(parts))
        if parts
        else "no runs",
    )
    # 2. adaptive within 10 % of the physical limit.
    parts, met2 = [], True
    rows = [r for r in table1 if held(r, SHIPPED) is not None and r["limit_g"]]
    worst: tuple[float, str] | None = None
    for r in rows:
        frac = (held(r, SHIPPED) or 0.0) / r["limit_g"]
        ok = frac >= 1.0 - WITHIN_LIMIT
        met2 = met2 and ok
        if worst is None or frac < worst[0]:
            worst = (frac, r["object"])
        parts.append(f"{r['object']} {100 * frac:.0f} %{'' if ok else ' NOT MET'}")
    detail = f"{LABELS[SHIPPED]} mean held / physical limit: " + "; ".join(parts)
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
    if suite and SHIPPED in suite["per_controller"]:
        s = suite["per_controller"][SHIPPED]
        crushed_below = s.get("crushes_below_limit", 0)
        failing = [
            f"{case} ({v[SHIPPED]['below_limit_runs'] - v[SHIPPED]['success_below_limit']})"
            for case, v in suite["per_case"].items()
            if SHIPPED in v and v[SHIPPED]["success_below_limit"] < v[SHIPPED]["below_limit_runs"]
        ]
        line(
            "suite_drops",
            f"No drops in the disturbance suite below the physical limit ({LABELS[SHIPPED]})",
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
    # 4. the shipped controller vs the slip servo.
    rows = [r for r in table1 if held(r, SHIPPED) is not None and held(r, "slip_servo") is not None]
    if rows:
        he = float(np.mean([(held(r, SHIPPED) or 0.0) / r["limit_g"] for r in rows]))
        sv = float(np.mean([(held(r, "slip_servo") or 0.0) / r["limit_g"] for r in rows]))
        match = he >= sv
        detail = (
            f"weight held (mean fraction of the limit over {len(rows)} objects): {LABELS[SHIPPED]} "
            f"{100 * he:.1f} %, slip servo {100 * sv:.1f} % ({100 * (he - sv):+.1f} points, "
            f"{'matches' if match else 'does NOT match'})"
        )
        beats_force = beats_drops = False
        if suite and {SHIPPED, "slip_servo"} <= set(suite["per_controller"]):
            a, b = suite["per_controller"][SHIPPED], suite["per_controller"]["slip_servo"]
            fa, fb = a["mean_force_ratio"], b["mean_force_ratio"]
            beats_force = fa is not None and fb is not None and fa < fb
            da = a["drops_below_limit"] + sum(r["controllers"][SHIPPED]["drops"] for r in rows)
            db = b["drops_below_limit"] + sum(r["controllers"]["slip_servo"]["drops"] for r in rows)
            beats_drops = da < db
            detail += (
                f"; grip force / minimum in the suite: {LABELS[SHIPPED]} {fa}, slip servo {fb} "
                f"({'lower' if beats_force else 'NOT lower'}); drops (Table I + suite below "
                f"the limit): {LABELS[SHIPPED]} {da}, slip servo {db} "
                f"({'fewer' if beats_drops else 'NOT fewer'})"
            )
        else:
            detail += "; suite not run, grip force and drops from Table I only"
            fa = mean_of(r["controllers"][SHIPPED]["mean_force_ratio"] for r in rows)
            fb = mean_of(r["controllers"]["slip_servo"]["mean_force_ratio"] for r in rows)
            beats_force = fa is not None and fb is not None and fa < fb
        line(
            "vs_slip_servo",
            f"{LABELS[SHIPPED]} at least matches the slip servo on weight held and beats it on "
            "grip force or drops",
            match and (beats_force or beats_drops),
            detail,
        )
    else:
        line("vs_slip_servo", f"{LABELS[SHIPPED]} vs the slip servo", None, "not both run")
    return out


_BOUND = "truth_bound"

#: The load-tracking targets (docs/evaluation.md, "Acceptance lines").
ECONOMY_VS_BOUND_MEAN = 1.2
ECONOMY_VS_BOUND_WORST = 1.5
INITIAL_MEAN = 1.5
INITIAL_WORST = 1.8
RECOVERY_SHARE = 0.95
SLIP_REACTION_S = 0.075
POUR_MEAN = 0.95
POUR_WORST = 0.90


def near_drops(runs: list[dict[str, Any]], controller: str) -> int:
    """Held runs that slid more than NEAR_DROP_MM: the pour and the suite within the limit."""
    return sum(
        1
        for r in ok_runs(runs)
        if r["controller"] == controller
        and r.get("near_drop")
        and (r["protocol"] == "table1" or r.get("load_class") == "within")
    )


def _pour_fractions(table1: list[dict[str, Any]], c: str) -> dict[str, float]:
    return {
        r["object"]: r["controllers"][c]["held_mean_g"] / r["limit_g"]
        for r in table1
        if r["controllers"].get(c, {}).get("held_mean_g") is not None and r["limit_g"]
    }


def acceptance_load_tracking(
    table1: list[dict[str, Any]],
    suite: dict[str, Any] | None,
    runs: list[dict[str, Any]],
    controller: str = SHIPPED,
) -> list[dict[str, Any]]:
    """The load-tracking targets of ``controller`` (docs/evaluation.md): the suite within the
    limit, economy against the truth bound on the same runs, the initial grasp, recovery, slip
    reaction and the pour; each line MET / NOT MET with the numbers, the truth bound's beside."""
    out: list[dict[str, Any]] = []
    c = controller
    label = LABELS.get(c, c)

    def line(ident: str, text: str, met: bool | None, detail: str) -> None:
        out.append({"id": ident, "criterion": text, "met": met, "detail": detail, "controller": c})

    ctrls = {r["controller"] for r in runs}
    if c not in ctrls:
        return out
    bound_ran = _BOUND in ctrls
    # 1. The suite within 0.9 of the limit: no drop, no crush, near-drops no more than the bound's.
    if suite and c in suite["per_controller"]:
        s = suite["per_controller"][c]
        nd, nd_b = near_drops(runs, c), near_drops(runs, _BOUND) if bound_ran else None
        b = suite["per_controller"].get(_BOUND)
        ok = (
            s["drops_within"] == 0
            and s["crushes_within"] == 0
            and (nd_b is None or nd <= nd_b)
            and s["within_runs"] > 0
        )
        detail = (
            f"{label}: {s['drops_within']} drops, {s['crushes_within']} crushes in "
            f"{s['within_runs']} suite runs below 0.9 of the limit; near-drops (> 5 mm slid, "
            f"held) {nd} over the pour and those runs"
        )
        if b:
            detail += (
                f" (truth bound: {b['drops_within']} drops, {b['crushes_within']} crushes, "
                f"{nd_b} near-drops)"
            )
        held_edge = s["knife_edge_runs"] - s["drops_knife_edge"]
        detail += (
            f"; knife-edge runs (0.9-1.0 of the limit) apart: {held_edge}"
            f"/{s['knife_edge_runs']} held"
        )
        line(
            "suite_within",
            f"{label}: no drop and no crush in the suite below 0.9 of the physical limit, "
            "near-drops no more than the truth bound's",
            ok if bound_ran else None,
            detail,
        )
    # 2. Economy against the truth bound on the same runs.
    if bound_ran:
        e = economy_vs_bound(runs, c)
        if e["runs"] and c != _BOUND:
            ok = (e["mean"] or 0.0) <= ECONOMY_VS_BOUND_MEAN and (
                e["worst"] or 0.0
            ) <= ECONOMY_VS_BOUND_WORST
            line(
                "economy_vs_bound",
                f"{label}: grip against the truth bound on the same runs at most "
                f"{ECONOMY_VS_BOUND_MEAN:g}x on average over objects, no object above "
                f"{ECONOMY_VS_BOUND_WORST:g}x",
                ok,
                f"mean {fmt(e['mean'])}x, worst {e['worst_object']} {fmt(e['worst'])}x over "
                f"{e['runs']} paired runs ({e['left_out_dropped']} left out: one of the two "
                "dropped); per object "
                + ", ".join(f"{o} {fmt(v)}" for o, v in e["per_object"].items()),
            )
    # 3. The initial grasp over the empty object's minimum.
    g = initial_grasp_summary(runs, c)
    vals = {o: v for o, v in g["per_object"].items() if v is not None}
    if vals:
        mean_g = float(np.mean(list(vals.values())))
        worst_o = max(vals, key=lambda o: vals[o])
        line(
            "initial_grasp",
            f"{label}: initial grasp at most {INITIAL_MEAN:g}x the empty object's minimum on "
            f"average, every object at most {INITIAL_WORST:g}x",
            mean_g <= INITIAL_MEAN and vals[worst_o] <= INITIAL_WORST,
            f"mean {mean_g:.2f}x, worst {worst_o} {vals[worst_o]:.2f}x; "
            + ", ".join(f"{o} {fmt(v)}" for o, v in vals.items())
            + f"; slipped or fell at the lift {g['lift_slipped']}/{g['runs']}"
            + _bound_initial(runs),
        )
    # 4. Back from ADAPT to HOLD.
    e = economy(runs, c)
    if e["adapt_entered"]:
        share = e["adapt_recovered"] / e["adapt_entered"]
        line(
            "adapt_recovery",
            f"{label}: ADAPT back to HOLD in at least {100 * RECOVERY_SHARE:.0f} % of the runs "
            "within the limit that entered it",
            share >= RECOVERY_SHARE,
            f"{e['adapt_recovered']}/{e['adapt_entered']} ({100 * share:.0f} %)",
        )
    # 5. Slip reaction.
    if suite and c in suite["per_controller"]:
        s = suite["per_controller"][c]
        react = s.get("slip_reaction_s_median")
        line(
            "slip_reaction",
            f"{label}: median slip reaction (first slip to first tightening) at most "
            f"{1000 * SLIP_REACTION_S:.0f} ms",
            None if react is None else react <= SLIP_REACTION_S,
            f"median {fmt(react, 3)} s over {s.get('slipped_runs', 0)} runs that slipped; "
            f"from the onset {fmt(s.get('reaction_s_median'), 3)} s" + _bound_suite(suite),
        )
    # 6. The pour against the physical limit.
    fr = _pour_fractions(table1, c)
    if fr:
        crushed = sum(
            r["controllers"][c].get("crushes", 0) for r in table1 if c in r["controllers"]
        )
        mean_fr = float(np.mean(list(fr.values())))
        line(
            "pour_limit",
            f"{label}: pour held at least {100 * POUR_MEAN:.0f} % of the physical limit on "
            f"average, every object at least {100 * POUR_WORST:.0f} %",
            mean_fr >= POUR_MEAN and min(fr.values()) >= POUR_WORST,
            f"mean {100 * mean_fr:.0f} %; "
            + ", ".join(f"{o} {100 * v:.0f} %" for o, v in fr.items())
            + f"; crushed runs {crushed}"
            + _bound_pour(table1),
        )
    return out


def _bound_initial(runs: list[dict[str, Any]]) -> str:
    """What the truth bound reaches on the initial grasp ('' when it was not run)."""
    g = initial_grasp_summary(runs, _BOUND)
    if not g["runs"]:
        return ""
    vals = [v for v in g["per_object"].values() if v is not None]
    return f" (truth bound: {fmt(min(vals))}-{fmt(max(vals))}x)" if vals else ""


def _bound_pour(table1: list[dict[str, Any]]) -> str:
    fr = list(_pour_fractions(table1, _BOUND).values())
    if not fr:
        return ""
    return f" (truth bound: mean {100 * float(np.mean(fr)):.0f} %, worst {100 * min(fr):.0f} %)"


def _bound_suite(suite: dict[str, Any]) -> str:
    b = suite["per_controller"].get(_BOUND)
    if not b:
        return ""
    return (
        f" (truth bound: median reaction {fmt(b['reaction_s_median'], 3)} s from the onset, "
        f"{fmt(b.get('slip_reaction_s_median'), 3)} s from the first slip)"
    )
