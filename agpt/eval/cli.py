"""``agpt-eval``: the Table I protocol, the disturbance suite and the report, in one command.

    agpt-eval run [--objects FILE] [--seeds 3] [--jobs 2] [--out report] [--models DIR]
    agpt-eval tune [--train-objects FILE] [--jobs 2]      # re-tune the slip servo (training set)
    agpt-eval report [--results report/results.json]     # re-render without re-running

With no command it prints its help and starts nothing. Outputs go under the working directory
(``report/``) unless ``--out`` says otherwise; ``--executor ray`` runs the sweep on Ray. See
docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import hashlib
import os
import shlex
import sys
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agpt.eval.controllers import BY_NAME, CONTROLLERS, SHIPPED
from agpt.eval.protocol import MAX_FORCE_N, pour_spec
from agpt.eval.report import (
    RESULTS_JSON,
    build_report_data,
    read_results,
    write_report,
    write_text_outputs,
)
from agpt.eval.runner import run_all
from agpt.eval.slip_servo import SlipServoParams
from agpt.eval.spec import RunSpec
from agpt.eval.suite import cases_by_name, suite_spec
from agpt.eval.tune import TUNED_FILE, load_tuned, save_tuned, tune, tune_size
from agpt.executors import Executor, ExecutorError, add_executor_args, make_executor
from agpt.progress import JobProgress
from agpt.sim.catalog import ObjectSpec, resolve_objects
from agpt.sim.sensors import VARIANTS as SENSOR_VARIANTS

#: Under the working directory, never inside the installed package.
DEFAULT_OUT = Path("report")
#: Where ``agpt-eval tune`` writes by default (``run --servo`` reads the shipped TUNED_FILE).
DEFAULT_TUNE_OUT = DEFAULT_OUT / TUNED_FILE.name
POUR_RATE_G_S = 20.0
POUR_START_S = 1.0
TYPICAL_SEED = 0
PLOT_FIELDS = ("t_s", "normal_n", "load_n", "command", "opening", "mass_g")


class EvalError(Exception):
    """A problem with the command's inputs (catalog, models, options): printed, exit code 2."""


def load_catalog(source: str, only: Sequence[str] | None = None) -> dict[str, ObjectSpec]:
    from agpt.sim.validation import CatalogError

    try:
        objects = resolve_objects(source)
    except CatalogError as exc:
        raise EvalError(f"bad object catalog: {exc}") from exc
    if only:
        missing = [n for n in only if n not in objects]
        if missing:
            raise EvalError(
                f"object(s) {', '.join(missing)} not in {source} (known: {', '.join(objects)})"
            )
        objects = {n: objects[n] for n in only}
    return objects


def model_info(
    models_dir: Path, controllers: Sequence[str] = (SHIPPED,)
) -> dict[str, dict[str, Any]]:
    """Which model files the run used: hash, placeholder flag, training data hash. The policy
    files are the ones ``controllers`` load from ``models_dir`` (the adaptation policy, the
    learned grip's)."""
    from agpt.control.episode import load_engine
    from agpt.core import ModelError, read_metadata

    policies = sorted(
        {
            BY_NAME[c].policy_file
            for c in controllers
            if BY_NAME[c].kind == "controller" and not BY_NAME[c].models_subdir
        }
    )
    for policy_file in policies or [""]:
        try:
            # Refuse broken or mismatched files before any worker starts.
            load_engine(models_dir, policy_file)
        except (ModelError, OSError, ValueError) as exc:
            raise EvalError(f"cannot load the models in {models_dir}: {exc}") from exc
    files = ["initial_grasp.safetensors", "stability.safetensors"] + [
        p or "adaptation.safetensors" for p in policies or [""]
    ]
    out: dict[str, dict[str, Any]] = {}
    for name in files:
        path = models_dir / name
        meta = read_metadata(path)
        out[name.removesuffix(".safetensors")] = {
            "file": path.name,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "placeholder": meta.get("agpt.placeholder") == "1",
            "data_hash": meta.get("agpt.data_hash", "?"),
            "created": meta.get("agpt.created", "?"),
        }
    return out


def build_plan(
    objects: dict[str, ObjectSpec],
    *,
    controllers: Sequence[str],
    seeds: int,
    suite_seeds: int,
    cases: Sequence[str] | None,
    pour_rate_g_s: float,
    models_dir: str,
    servo: SlipServoParams,
    law_config: tuple[tuple[str, Any], ...] = (),
    sensor: str = "nominal",
) -> list[RunSpec]:
    specs: list[RunSpec] = []
    for obj in objects.values():
        for c in controllers:
            for seed in range(seeds):
                specs.append(
                    pour_spec(
                        obj,
                        c,
                        seed,
                        rate_g_s=pour_rate_g_s,
                        start_s=POUR_START_S,
                        models_dir=models_dir,
                        servo=servo,
                        keep_series=seed == TYPICAL_SEED,
                    )
                )
    if suite_seeds > 0:
        for case in cases_by_name(list(cases) if cases else None):
            for obj in objects.values():
                for c in controllers:
                    for seed in range(suite_seeds):
                        specs.append(
                            suite_spec(case, obj, c, seed, models_dir=models_dir, servo=servo)
                        )
    if law_config:
        specs = [
            dataclasses.replace(s, law_config=law_config)
            if BY_NAME[s.controller].configurable
            else s
            for s in specs
        ]
    if sensor != "nominal":
        specs = [dataclasses.replace(s, sensor=sensor) for s in specs]
    return specs


def parse_overrides(items: Sequence[str]) -> tuple[tuple[str, Any], ...]:
    """``--set NAME=VALUE`` items as validated ControllerConfig changes (the value is read as
    TOML: 1.5, true, "open")."""
    from agpt.control.config import ConfigError, parse_config

    raw: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise EvalError(f"--set {item!r}: expected NAME=VALUE (a controller config field)")
        try:
            raw[name.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raw[name.strip()] = text.strip()  # a bare word: a string field's value
    try:
        cfg = parse_config(raw, "--set")  # names the unknown field or the bad value
    except ConfigError as exc:
        raise EvalError(str(exc)) from exc
    return tuple((name, getattr(cfg, name)) for name in raw)


def pick_typical(
    runs: list[dict[str, Any]], objects: dict[str, ObjectSpec]
) -> dict[str, Any] | None:
    """The object whose shipped controller's (else the first's) held fraction is the median,
    seed 0."""
    with_series = [r for r in runs if "series" in r]
    if not with_series:
        return None
    lead = (
        SHIPPED
        if any(r["controller"] == SHIPPED for r in with_series)
        else with_series[0]["controller"]
    )
    fracs = sorted(
        (r["held_g"] / r["limit_g"] if r.get("limit_g") else 0.0, r["object"])
        for r in with_series
        if r["controller"] == lead and "error" not in r
    )
    if not fracs:
        return None
    name = fracs[(len(fracs) - 1) // 2][1]
    series = {}
    for r in with_series:
        if r["object"] == name:
            keep = {k: r["series"][k][::2] for k in PLOT_FIELDS if k in r["series"]}
            series[r["controller"]] = {
                **keep,
                "t_hold_s": r.get("t_hold_s"),
                "drop_t_s": r.get("drop_t_s"),
            }
    return {
        "object": name,
        "seed": TYPICAL_SEED,
        "friction": objects[name].friction if name in objects else 0.5,
        "series": series,
    }


def open_executor(args: argparse.Namespace) -> Executor:
    try:
        return make_executor(args.executor, jobs=max(1, args.jobs), ray_address=args.ray_address)
    except ExecutorError as exc:
        raise EvalError(str(exc)) from exc


def run_tune(
    train: dict[str, ObjectSpec], args: argparse.Namespace, executor: Executor
) -> tuple[Any, int]:
    """The slip servo's grid search with a progress bar; (result, retried runs)."""
    with JobProgress(tune_size(train), "tune", quiet=args.quiet) as bar:
        res = tune(
            train,
            pour_rate_g_s=args.pour_rate,
            executor=executor,
            progress=bar.run_result,
        )
    return res, bar.retried


def evaluate(args: argparse.Namespace, argv: Sequence[str]) -> dict[str, Any]:
    t0 = time.perf_counter()
    objects = load_catalog(args.objects, args.object)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad:
        raise EvalError(f"unknown controller(s) {bad} (known: {', '.join(CONTROLLERS)})")
    models_dir = Path(args.models)
    models = model_info(models_dir, controllers)
    executor = open_executor(args)
    try:
        return _evaluate_on(executor, args, argv, t0, objects, controllers, models_dir, models)
    finally:
        executor.close()


def _evaluate_on(
    executor: Executor,
    args: argparse.Namespace,
    argv: Sequence[str],
    t0: float,
    objects: dict[str, ObjectSpec],
    controllers: list[str],
    models_dir: Path,
    models: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    from agpt.core import MODELS_DIR

    load = os.getloadavg() if hasattr(os, "getloadavg") else (0.0, 0.0, 0.0)
    jobs = max(1, args.jobs)
    out = Path(args.out)
    tuning: dict[str, Any] | None
    retried = 0
    if args.tune:
        train = load_catalog(args.train_objects)
        res, retried = run_tune(train, args, executor)
        saved = save_tuned(res, out / TUNED_FILE.name)
        servo, tuning = res.params, res.as_json()
        source = f"tuned now on {args.train_objects}, saved to {saved}"
    else:
        try:
            servo, tuning = load_tuned(Path(args.servo))
        except ValueError as exc:
            raise EvalError(str(exc)) from exc
        source = (
            f"tuned on training objects, {Path(args.servo).name}"
            if tuning
            else "defaults, NOT tuned (no tuning file)"
        )
    law_config = parse_overrides(args.set or [])
    try:
        specs = build_plan(
            objects,
            controllers=controllers,
            seeds=args.seeds,
            suite_seeds=args.suite_seeds,
            cases=args.cases.split(",") if args.cases else None,
            pour_rate_g_s=args.pour_rate,
            # "" = the shipped models, found by each worker itself (on a cluster node too)
            models_dir=""
            if models_dir.resolve() == MODELS_DIR.resolve()
            else str(models_dir.resolve()),
            servo=servo,
            law_config=law_config,
            sensor=args.sensor,
        )
    except ValueError as exc:
        raise EvalError(str(exc)) from exc
    with JobProgress(len(specs), "eval", quiet=args.quiet) as bar:
        runs = run_all(specs, executor=executor, progress=bar.run_result)
    retried += bar.retried
    typical = pick_typical(runs, objects)
    for r in runs:
        r.pop("series", None)
    meta: dict[str, Any] = {
        "command": "agpt-eval " + " ".join(shlex.quote(a) for a in argv),
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "objects": args.objects,
        "object_names": list(objects),
        "controllers": controllers,
        "seeds": args.seeds,
        "suite_seeds": args.suite_seeds,
        "pour_rate_g_s": args.pour_rate,
        "pour_start_s": POUR_START_S,
        "max_force_n": MAX_FORCE_N,
        "jobs": jobs,
        "executor": executor.describe(),
        "retried_runs": retried,
        "cpu_count": os.cpu_count(),
        "load_average": f"{load[0]:.1f}",
        "runs": len(runs),
        "errors": sum(1 for r in runs if "error" in r),
        "sim_s": float(np.sum([r.get("sim_s", 0.0) for r in runs])),
        "models": models,
        "models_dir": str(models_dir),
        "placeholder_models": any(m["placeholder"] for m in models.values()),
        "servo": servo.as_dict(),
        "law_config": dict(law_config),
        "sensor": args.sensor,
        "servo_source": source,
        "tuning": tuning,
        "wall_s": time.perf_counter() - t0,
    }
    after = model_info(models_dir, controllers)
    meta["models_changed_during_run"] = any(
        after[k]["sha256"] != v["sha256"] for k, v in models.items()
    )
    data = build_report_data(runs, meta, typical)
    write_report(data, out)
    # The wall time includes the plots: measured after writing them, then the text rewritten.
    data["meta"]["wall_s"] = time.perf_counter() - t0
    write_text_outputs(data, out)
    return data


def _add_run_args(p: argparse.ArgumentParser) -> None:
    from agpt.core import MODELS_DIR

    p.add_argument(
        "--objects", default="test", help="catalog: test, train or a TOML file (docs/simulator.md)"
    )
    p.add_argument("--object", action="append", help="only this object (repeatable)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per object and controller (Table I)")
    p.add_argument("--suite-seeds", type=int, default=1, help="seeds per suite case; 0 = no suite")
    p.add_argument("--cases", default="", help="comma-separated suite cases (default: all)")
    p.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated subset")
    _add_jobs_arg(p)
    p.add_argument("--pour-rate", type=float, default=POUR_RATE_G_S, help="pour rate (g/s)")
    p.add_argument("--models", default=str(MODELS_DIR), help="directory with the three models")
    p.add_argument(
        "--servo",
        default=str(TUNED_FILE),
        help="tuned slip servo parameters (default: the shipped file, %(default)s)",
    )
    p.add_argument(
        "--tune", action="store_true", help="re-tune the slip servo first (saved in --out)"
    )
    p.add_argument("--train-objects", default="train", help="catalog for --tune (training only)")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="report directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar or per-run lines")
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="the grip law's controller config field changed from its default (repeatable), e.g. "
        "--set lift_probe_rate=1.5; the baselines keep theirs",
    )
    p.add_argument(
        "--sensor",
        default="nominal",
        choices=list(SENSOR_VARIANTS),
        help="the simulated sensor, nominal or a variant the models were not trained on "
        "(docs/simulator.md, 'Sensor variants')",
    )
    add_executor_args(p)


def _add_jobs_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes, or a local Ray's CPUs (default: %(default)s, this machine's CPUs)",
    )


COMMANDS = ("run", "tune", "report")


def make_parser() -> argparse.ArgumentParser:
    from agpt.command_line import HelpFormatter
    from agpt.command_line import make_parser as make_command_parser

    ap = make_command_parser(
        "agpt-eval",
        __doc__.split("\n")[0].replace("``", "") if __doc__ else None,
        epilog="agpt-eval COMMAND --help lists the command's options. Outputs go under the\n"
        "working directory (report/) unless --out says otherwise; see docs/evaluation.md.",
    )
    sub = ap.add_subparsers(dest="cmd", metavar="COMMAND", required=True)
    run = sub.add_parser(
        "run",
        help="Table I protocol + disturbance suite + report",
        description="The Table I protocol, the disturbance suite and the report.",
        formatter_class=HelpFormatter,
    )
    _add_run_args(run)
    t = sub.add_parser(
        "tune",
        help="grid-search the slip servo on training objects",
        description="Grid-search the slip servo's parameters on the training objects.",
        formatter_class=HelpFormatter,
    )
    t.add_argument("--train-objects", default="train", help="catalog to tune on (training only)")
    _add_jobs_arg(t)
    t.add_argument("--pour-rate", type=float, default=POUR_RATE_G_S, help="pour rate (g/s)")
    t.add_argument(
        "--servo",
        default=str(DEFAULT_TUNE_OUT),
        help=f"where to write the parameters (shipped: {TUNED_FILE})",
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar or per-run lines")
    add_executor_args(t)
    rep = sub.add_parser(
        "report",
        help="re-render the report from results.json",
        description="Re-render the report from a results.json, without re-running.",
        formatter_class=HelpFormatter,
    )
    rep.add_argument(
        "--results", default=str(DEFAULT_OUT / RESULTS_JSON), help="the results file to render"
    )
    rep.add_argument("--out", default="", help="report directory (default: next to --results)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = make_parser()
    if not argv:  # no command: say what there is, start nothing
        parser.print_help()
        return 2
    if argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        parser.print_usage(sys.stderr)
        print(
            f"agpt-eval: error: name the command first, e.g. agpt-eval run {' '.join(argv)} "
            f"(commands: {', '.join(COMMANDS)})",
            file=sys.stderr,
        )
        return 2
    args = parser.parse_args(argv)
    try:
        if args.cmd == "run":
            data = evaluate(args, argv)
            print(f"report: {Path(args.out) / 'report.md'} ({data['meta']['wall_s']:.0f} s)")
            for a in data["acceptance"]:
                mark = {True: "MET", False: "NOT MET", None: "n/a"}[a["met"]]
                print(f"  {mark:8s} {a['criterion']}")
            return 0
        if args.cmd == "tune":
            train = load_catalog(args.train_objects)
            with open_executor(args) as executor:
                res, _ = run_tune(train, args, executor)
            path = save_tuned(res, Path(args.servo))
            print(
                f"slip servo: slip_threshold {res.params.slip_threshold}, hold_gain_units "
                f"{res.params.hold_gain_units} -> {path}"
            )
            return 0
        if args.cmd == "report":
            src = Path(args.results)
            if not src.exists():
                raise EvalError(f"{src}: no results file (run `agpt-eval run` first)")
            data = read_results(src)
            fresh = build_report_data(data["runs"], data["meta"], data.get("typical"))
            out = Path(args.out) if args.out else src.parent
            write_report(fresh, out)
            print(f"report: {out / 'report.md'}")
            return 0
    except (EvalError, ValueError) as exc:
        print(f"agpt-eval: error: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
