#!/usr/bin/env python3
"""What a grip that knows the load exactly needs, in margin and in reaction time, to hold the
disturbance suite: the truth bound with a reaction delay.

The evaluation's truth bound (``agpt.eval.controllers.TRUTH_BOUND``) sees the load (weight,
pulls, presses) one frame late, the scenario's peak load over the next 0.1 s (what a force loop
cannot follow: a vibration's cycle, a tug's rise), and holds ``margin`` (1.1) times the Coulomb
minimum of it, up to one ceiling of 96 % of the object's force cap. A sensing controller learns
of a load later than that: a skin sees a tug once it has moved the pads' pressure pattern above
the readout's noise, or once the object slips. This tool runs the same truth-driven grip with
``reaction_delay_s`` (the preview is seen as late) and ``margin`` swept over a grid, on the
suite's cases and the test objects, and reports per cell the drops and crushes below 0.9 of the
physical limit, the near-drops (held, slid more than 5 mm), the knife-edge runs (0.9-1.0 of the
limit) apart, the drops in each chosen case, and the grip economy over the suite (mean and worst
per-object grip over the need, the periodic cases' need at its per-cycle peak, as docs/report's
"Grip economy")::

    python tools/reaction_bound.py                      # the grid below, docs/reaction_bound.md
    python tools/reaction_bound.py --cases pull_impulse_2w --delays-ms 0,25 --margins 1.3

Delay 0 is the evaluation's truth bound (one frame, 6.25 ms, before the grip acts).
``--previews-ms`` sweeps the preview too: 0 is a grip that knows the present load exactly and
nothing of what comes, the bound for a controller that cannot see a disturbance coming::

    python tools/reaction_bound.py --previews-ms 0 --delays-ms 0 --margins 1.1,1.3,1.6,2 \
        --out docs/reaction_bound_causal.md

It writes ``--out`` (Markdown) and the same figures as JSON beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from agpt.eval.aggregate import economy
from agpt.eval.runner import run_all
from agpt.eval.suite import CASES, cases_by_name, suite_spec
from agpt.progress import JobProgress
from agpt.sim.catalog import resolve_objects

DELAYS_MS = (0.0, 25.0, 50.0)
PREVIEWS_MS = (100.0,)  # the evaluation's truth bound's (TRUTH_BOUND.preview_s)
MARGINS = (1.1, 1.3, 1.6, 2.0)
#: Cases whose drops get their own column (beside the total over every case).
SHOWN = ("pull_impulse_2w", "pull_ramp_4w", "vibration_2hz")


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise SystemExit(f"expected comma-separated numbers, got {text!r}") from None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delays-ms", default=",".join(f"{d:g}" for d in DELAYS_MS))
    ap.add_argument("--margins", default=",".join(f"{m:g}" for m in MARGINS))
    ap.add_argument("--previews-ms", default=",".join(f"{p:g}" for p in PREVIEWS_MS))
    ap.add_argument("--cases", default="", help="comma-separated suite cases (default: all)")
    ap.add_argument("--objects", default="test", help="catalog: test, train or a TOML file")
    ap.add_argument("--seeds", type=int, default=3, help="suite seeds per case")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=Path("docs/reaction_bound.md"))
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()

    delays = _floats(args.delays_ms)
    margins = _floats(args.margins)
    previews = _floats(args.previews_ms)
    cases = cases_by_name([c for c in args.cases.split(",") if c]) if args.cases else CASES
    objects = list(resolve_objects(args.objects).values())
    specs = []
    cells = [(pv, d, m) for pv in previews for d in delays for m in margins]
    for pv, d, m in cells:
        override = (
            ("reaction_delay_s", (d / 1000.0, d / 1000.0)),
            ("margin", (m, m)),
            ("preview_s", pv / 1000.0),
        )
        for case in cases:
            for obj in objects:
                for seed in range(args.seeds):
                    s = suite_spec(case, obj, "truth_bound", seed)
                    specs.append(replace(s, operator_config=override))
    t0 = time.perf_counter()
    with JobProgress(len(specs), "reaction bound", quiet=args.quiet) as bar:
        runs = run_all(specs, jobs=args.jobs, progress=bar.run_result)
    errors = [r for r in runs if "error" in r]
    if errors:
        print(f"{len(errors)} run(s) failed, e.g. {errors[0]['key']}: {errors[0]['error']}")
        return 1
    per_cell = len(cases) * len(objects) * args.seeds
    rows: list[dict[str, Any]] = []
    for k, (pv, d, m) in enumerate(cells):
        rs = runs[k * per_cell : (k + 1) * per_cell]
        within = [r for r in rs if r["load_class"] == "within"]
        edge = [r for r in rs if r["load_class"] == "knife_edge"]
        e = economy(rs, "truth_bound")
        rows.append(
            {
                "preview_ms": pv,
                "delay_ms": d,
                "margin": m,
                "within_runs": len(within),
                "drops": sum(1 for r in within if r["dropped"]),
                "crushes": sum(1 for r in within if r["crushed"]),
                "near_drops": sum(1 for r in within if r["near_drop"]),
                "knife_edge_runs": len(edge),
                "knife_edge_held": sum(1 for r in edge if not r["dropped"]),
                "drops_by_case": {
                    c.name: sum(1 for r in within if r["case"] == c.name and r["dropped"])
                    for c in cases
                },
                "dropped": sorted(
                    f"{r['case']}/{r['object']}/{r['seed']}" for r in within if r["dropped"]
                ),
                "need_force_ratio": e["need_force_ratio"],
                "worst_object": e["worst_need_object"],
                "worst_force_ratio": e["worst_need_force_ratio"],
                "mean_force_ratio": e["mean_force_ratio"],
                "excess_force_n": e["excess_force_n"],
            }
        )
    wall_s = time.perf_counter() - t0
    # The command quoted: the options that change the figures, as given (not --quiet, --jobs).
    shown_args = [
        f"--{k.replace('_', '-')} {v}"
        for k, v in vars(args).items()
        if k not in ("quiet", "jobs") and v != ap.get_default(k)
    ]
    command = " ".join(["python tools/reaction_bound.py", *shown_args])
    meta = {
        "command": command,
        "runs": len(specs),
        "wall_s": round(wall_s, 1),
        "objects": [o.name for o in objects],
        "cases": [c.name for c in cases],
        "seeds": args.seeds,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    args.out.write_text(_markdown(meta, rows, [c.name for c in cases]))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')} ({wall_s:.0f} s)")
    return 0


def _markdown(meta: dict[str, Any], rows: list[dict[str, Any]], cases: list[str]) -> str:
    shown = [c for c in SHOWN if c in cases]
    head = ["preview", "reaction delay", "margin", "drops (within)", *shown, "crushes"]
    head += ["near-drops"]
    head += ["knife-edge held", "grip / need (mean)", "worst object", "grip / minimum", "excess N"]
    out = [
        "# The truth bound with a reaction delay",
        "",
        f"Generated by `{meta['command']}` ({meta['runs']} runs, {meta['wall_s']:.0f} s). "
        "Method: tools/reaction_bound.py's docstring. Each row is the evaluation's truth-driven "
        "grip (it sees the weight, the pulls and presses, and the scenario's peak load over the "
        "preview ahead, 0.1 s in the evaluation's) with the preview, reaction delay and margin "
        "of the row, over the suite's cases "
        f"({len(cases)}) on the objects {', '.join(meta['objects'])}, {meta['seeds']} seed(s). "
        "Delay 0 is the evaluation's truth bound: one frame (6.25 ms) before the grip acts. "
        "Drops, crushes and near-drops (held, slid more than 5 mm) count the runs below 0.9 of "
        "the physical limit; the knife-edge runs (0.9-1.0 of it: the paperboard tea can's 1 W "
        "pull and press) are counted apart. Grip / need is the mean normal force over the "
        "minimum that holds (the vibrations' and shakes' at its per-cycle peak), per object over "
        "the suite's runs, then over objects; grip / minimum the same over the mean need.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [
            f"{r.get('preview_ms', 100.0):g} ms",
            f"{r['delay_ms']:g} ms",
            f"{r['margin']:g}",
            f"{r['drops']}/{r['within_runs']}",
            *(str(r["drops_by_case"][c]) for c in shown),
            str(r["crushes"]),
            str(r["near_drops"]),
            f"{r['knife_edge_held']}/{r['knife_edge_runs']}",
            f"{r['need_force_ratio']:.2f}",
            f"{r['worst_object']} {r['worst_force_ratio']:.2f}",
            f"{r['mean_force_ratio']:.2f}",
            f"{r['excess_force_n']:.2f}",
        ]
        out.append("| " + " | ".join(cells) + " |")
    out += ["", "Runs dropped, per row:", ""]
    for r in rows:
        dropped = ", ".join(r["dropped"]) or "-"
        out.append(
            f"- preview {r.get('preview_ms', 100.0):g} ms, {r['delay_ms']:g} ms late, "
            f"margin {r['margin']:g}: {dropped}"
        )
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
