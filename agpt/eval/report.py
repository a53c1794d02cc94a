"""From run results to the report: the Markdown, the JSON and the figures, written together.

Everything written here is computed from the results passed in (aggregates in
:mod:`agpt.eval.aggregate`, acceptance lines in :mod:`agpt.eval.acceptance`, figures in
:mod:`agpt.eval.plots`); no sentence of the report is fixed in advance except the description of
the method. :func:`write_report` takes the result dict that :func:`agpt.eval.cli.evaluate` builds
(or one read back from ``results.json``), so a report can be re-rendered without re-running the
simulations."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agpt.data.schema import CRUSH_AT_DROP_S, SLIP_OUT_MM, SLIP_OUT_S
from agpt.eval.acceptance import acceptance, acceptance_load_tracking
from agpt.eval.aggregate import (
    aggregate_suite,
    aggregate_table1,
    economy,
    economy_vs_bound,
    fmt,
    initial_grasp_summary,
    knife_edge,
)
from agpt.eval.controllers import CONTROLLERS, LABELS
from agpt.eval.metrics import AFTER_WINDOW_S, KNIFE_EDGE, NEAR_DROP_MM
from agpt.eval.plots import plot_suite, plot_table1, plot_typical
from agpt.eval.suite import SETTLE_S as SUITE_SETTLE_S

REPORT_MD = "report.md"
RESULTS_JSON = "results.json"
BARS_PNG = "table1_bars.png"
TYPICAL_PNG = "typical_run.png"
SUITE_PNG = "suite.png"
WITHIN_LIMIT = 0.10  # "within 10 % of each object's physical limit"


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
        cells = [fmt(g["per_object"].get(o)) for o in objs]
        lines.append(
            f"| {LABELS[c]} | " + " | ".join(cells) + f" | {g['lift_slipped']}/{g['runs']} |"
        )
    lines += ["", "## Grip economy and recovery", ""]
    lines.append(
        "Over the pour runs and the suite runs below the limit. Against the truth bound: per run "
        "the mean grip over the truth bound's mean grip on the same object, case and seed (runs "
        "where either dropped left out, counted in brackets), averaged per object, then over "
        "objects; the yardstick a sensing controller is held to. Grip / need: mean normal force "
        "over the minimum that holds (load / 2μ), with the vibrations' and shakes' need at its "
        "peak in each cycle (a force loop cannot follow them); grip / minimum: the same over the "
        "mean need everywhere. Excess = mean (grip − minimum) in N over all runs; recovery = runs "
        "that came back from ADAPT to HOLD / runs that entered ADAPT, over the runs whose load "
        "stayed within the physical limit (a pour past it ends in a drop whatever the "
        "controller does)."
    )
    lines.append("")
    head = [
        "controller",
        "vs truth bound (mean)",
        "worst object",
        "grip / need (mean)",
        "worst object",
        "grip / minimum (mean)",
        "worst object",
        "excess N",
        "ADAPT → HOLD",
    ]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for c in ctrls:
        e = economy(runs, c)
        if not e["runs"]:
            continue
        worst = f"{e['worst_object']} {fmt(e['worst_force_ratio'])}" if e["worst_object"] else "–"
        worst_need = (
            f"{e['worst_need_object']} {fmt(e['worst_need_force_ratio'])}"
            if e.get("worst_need_object")
            else "–"
        )
        b = economy_vs_bound(runs, c)
        vb = f"{fmt(b['mean'])} ({b['left_out_dropped']} left out)" if b["runs"] else "–"
        worst_b = f"{b['worst_object']} {fmt(b['worst'])}" if b["worst_object"] else "–"
        rec = (
            f"{e['adapt_recovered']}/{e['adapt_entered']}"
            f" ({100.0 * e['adapt_recovered'] / e['adapt_entered']:.0f} %)"
            if e["adapt_entered"]
            else "–"
        )
        lines.append(
            f"| {LABELS[c]} | {vb} | {worst_b} | {fmt(e.get('need_force_ratio'))} | "
            f"{worst_need} | {fmt(e['mean_force_ratio'])} | {worst} | "
            f"{fmt(e['excess_force_n'])} | {rec} |"
        )
    paired = {c: economy_vs_bound(runs, c) for c in ctrls}
    objs = sorted({o for e in paired.values() for o in e["per_object"]})
    if objs:
        lines += ["", "Against the truth bound, per object (mean over its paired runs):", ""]
        head = ["controller", *objs]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for c in ctrls:
            if paired[c]["runs"]:
                cells = [fmt(paired[c]["per_object"].get(o)) for o in objs]
                lines.append(f"| {LABELS[c]} | " + " | ".join(cells) + " |")
    return lines


def _classes_lines(data: dict[str, Any], ctrls: list[str]) -> list[str]:
    """The suite's runs by load class, near-drops, and the knife-edge runs one by one."""
    suite = data["suite"]
    lines = ["", "### Runs by load over the physical limit", ""]
    lines.append(
        f"Within = peak load below {KNIFE_EDGE:g} of the limit 2μF_cap (the no-drop, no-crush "
        f"criterion); knife-edge = {KNIFE_EDGE:g}-1.0 of it (holding it asks to know the crush "
        "force within a few per cent); above = more than two pads hold at the force cap. "
        f"Near-drop = a run counted as held whose object slid more than {NEAR_DROP_MM:g} mm in "
        "the fingers (the drop latch is at 15 mm)."
    )
    lines.append("")
    head = [
        "controller",
        "within: drops",
        "crushes",
        "near-drops",
        "knife-edge: held",
        "near-drops",
        "above: drops",
    ]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for c in ctrls:
        s = suite["per_controller"].get(c)
        if not s or "within_runs" not in s:
            continue
        edge_held = s["knife_edge_runs"] - s["drops_knife_edge"]
        lines.append(
            f"| {LABELS[c]} | {s['drops_within']}/{s['within_runs']} | {s['crushes_within']} | "
            f"{s['near_drops_within']} | {edge_held}/{s['knife_edge_runs']} | "
            f"{s['near_drops_knife_edge']} | {s['drops_above_limit']}/{s['above_limit_runs']} |"
        )
    edge = knife_edge(data["runs"], ctrls)
    if edge:
        lines += ["", "Knife-edge runs, what each controller did (slid mm):", ""]
        head = ["object", "case", "seed", "load / limit", *[LABELS[c] for c in ctrls]]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for r in edge:
            cells = [r["object"], r["case"], str(r["seed"]), fmt(r["load_fraction"], 3)]
            for c in ctrls:
                x = r["controllers"].get(c)
                cells.append(f"{x['outcome']} ({fmt(x['slip_mm'], 1)})" if x else "–")
            lines.append("| " + " | ".join(cells) + " |")
    periodic = [
        case
        for case, v in suite["per_case"].items()
        if any(x.get("cycle_peak_force_ratio") is not None for x in v.values())
    ]
    if periodic:
        lines += ["", "Periodic cases: grip over the mean need / over the per-cycle peak need:", ""]
        head = ["case", *[LABELS[c] for c in ctrls]]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for case in periodic:
            cells = [case]
            for c in ctrls:
                x = suite["per_case"][case].get(c)
                cells.append(
                    f"{fmt(x['mean_force_ratio'])} / {fmt(x.get('cycle_peak_force_ratio'))}"
                    if x
                    else "–"
                )
            lines.append("| " + " | ".join(cells) + " |")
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
            "(untrained). The controllers' numbers below only show that the pipeline "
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
    if meta.get("law_config"):
        changed = ", ".join(f"{k} = {v}" for k, v in meta["law_config"].items())
        lines.append(f"- the grip law's config changed from the shipped defaults: {changed}")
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
        "## Acceptance (the paper's claims)",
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
        "hold, i.e. at contact or while loading; the wall squeezed past its limit load, the "
        "peak of its force-squeeze curve at `crush_force_n`; mass counted up to the crush; a "
        f"flag within {CRUSH_AT_DROP_S:g} s before a drop while the object already slides out "
        f"({SLIP_OUT_MM:g} mm in the fingers over the {SLIP_OUT_S:g} s before the flag) is the "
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
            fmt(r["paper_without_g"], 0),
            fmt(r["paper_with_g"], 0),
            fmt(r["paper_gain"], 2),
        ]
        cells += [_cell(r["controllers"].get(c)) for c in ctrls]
        gain = "∞ (w/o held 0)" if r.get("gain_unbounded") else fmt(r.get("gain"), 2)
        cells += [gain, fmt(r["limit_g"], 0)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Mean grip force during the pour relative to the minimum needed (load / 2μ):", ""]
    head = ["object", *[LABELS[c] for c in ctrls]]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in data["table1"]:
        cells = [r["object"]]
        cells += [fmt(r["controllers"].get(c, {}).get("mean_force_ratio"), 2) for c in ctrls]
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
        cells += [fmt(r["controllers"].get(c, {}).get("held_any_mean_g"), 0) for c in ctrls]
        cells += [fmt(r["limit_g"], 0), fmt(r.get("full_g"), 0)]
        lines.append("| " + " | ".join(cells) + " |")
    suite = data.get("suite")
    if suite:
        lines += ["", "## Disturbance suite", ""]
        lines.append(
            "Over the runs below the physical limit: success = no drop (drops before onset: the "
            "object was lost at the grasp or the lift, before the disturbance); slip = object "
            "travel relative to the fingers from the onset (truth); force ratio = grip force / "
            "minimum needed over the disturbance window (after: over the run's last "
            f"{AFTER_WINDOW_S:g} s, {SUITE_SETTLE_S - AFTER_WINDOW_S:g} s after the disturbance "
            "ended); reaction = onset to the first tightening "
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
            "force ratio after",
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
                        fmt(s["slip_mm_median"], 2),
                        fmt(s["mean_force_ratio"], 2),
                        fmt(s["peak_force_ratio"], 2),
                        fmt(s.get("after_force_ratio"), 2),
                        fmt(s["reaction_s_median"], 3),
                        f"{s['no_reaction_runs']}",
                        fmt(s.get("slip_reaction_s_median"), 3),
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
    if suite:
        lines += _classes_lines(data, ctrls)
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
                f"{fmt(g['mean_force_ratio'], 2)} | {'yes' if g.get('chosen') else ''} |"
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
