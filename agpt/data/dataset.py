"""The paper's three training sets from scripted demonstrations on the simulator (issue 4).

Protocol (paper §III-B): 1200 trials on the 12 training objects, varied over grip position
(height), size/curvature (grip-axis extent scaled per trial) and the disturbance -- a person
pulling or pressing the object, or water poured in. Most trials are played by the skilled
:class:`~agpt.demo.expert.ScriptedExpert`, the rest by the
:class:`~agpt.demo.expert.CarelessOperator`, whose grip is too weak (the negatives).

Output directory (every part a run log in the recorder's format, readable by
:func:`agpt.data.reader.read_log`)::

    out/episodes/        every tick of every trial (160 Hz), one episode per trial
    out/initial_grasp/   points of the 'grasp' segments (contact .. stable minimal-force hold)
    out/stability/       positives from 'grasp' segments, negatives from 'drop' segments
    out/adaptation/      points of the 'adapt' segments (disturbance .. end + settle)
    out/dataset_card.json, out/dataset_card.md

What a *point* is: one 160 Hz tick of a segment. Each segment contributes ``points_per_*``
ticks evenly spaced from its first to its last tick (``np.linspace``, rounded, de-duplicated;
a segment shorter than that gives all its ticks). The set rows keep ``episode_index`` and
``frame_index`` so that a model needing history (the adaptation window) takes it from
``episodes/``. With 996 expert and 204 careless trials and 10 / 3 / 15 / 14 points per segment
the counts land at the paper's 10000 / 6000 / 14000 (the card reports the measured numbers).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import multiprocessing as mp
import os
import platform
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

import agpt
from agpt.data.reader import LogSchemaError, RunLog, read_log
from agpt.data.recorder import RunRecorder, write_json_atomic
from agpt.data.schema import make_schema
from agpt.sim.catalog import GRAVITY_M_S2, ObjectSpec, resolve_objects

SETS = ("initial_grasp", "stability", "adaptation")
#: Paper §III-B: 30000 points = 10000 + 6000 + 14000.
PAPER_COUNTS = {"initial_grasp": 10000, "stability": 6000, "adaptation": 14000}
#: Columns a set must have beyond the base log columns.
SET_REQUIRED = {
    "initial_grasp": ("label.target_opening", "label.segment"),
    "stability": ("label.stable", "label.segment"),
    "adaptation": ("label.dtheta", "label.segment"),
}


class DatasetError(ValueError):
    """Bad dataset input: wrong objects, wrong schema, a set that is not what it claims."""


@dataclass(frozen=True, slots=True)
class DatasetConfig:
    """The protocol as data; the same config gives the same datasets bit for bit."""

    n_trials: int = 1200
    seed: int = 0
    objects: str = "train"  # training catalog: "train" or a catalog file (DESIGN §3 format)
    test_objects: str = "test"  # never allowed in training data
    careless_share: float = 0.17  # 204 of 1200: the stability negatives
    disturbances: tuple[str, ...] = ("pull", "press", "pour")
    height_fraction: float = 0.5  # grip heights within this fraction of the free height
    width_scale: tuple[float, float] = (0.92, 1.08)  # size / curvature variants
    duration_s: tuple[float, float] = (0.9, 1.4)  # disturbance length
    amount_fraction: tuple[float, float] = (0.3, 0.9)  # of what the expert can still hold
    max_push_n: float = 3.0
    points_initial_grasp: int = 10
    points_stable: int = 3
    points_held: int = 4  # lifted holds, disturbances included, labelled from truth
    points_unstable: int = 15
    points_adaptation: int = 14
    store_episodes: bool = True

    def as_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


# -- protocol ------------------------------------------------------------------------------------
#: Effective answer time of the expert to a growing load: reaction delay (<= 0.25 s) plus the
#: tightening time constant, less its lookahead. Measured: faster ramps made it drop.
ANSWER_TIME_S = 0.35


def _expert_hold_n(obj: ObjectSpec) -> float:
    """Per-pad squeeze the least careful expert holds with before a disturbance (clamp 1.2)."""
    mg = obj.mass_g / 1000.0 * GRAVITY_M_S2
    return 1.2 * max(1.1 * mg / (2.0 * obj.friction), 0.3)


def disturbance_amount(
    obj: ObjectSpec, kind: str, profile: str, duration_s: float, fraction: float, max_push_n: float
) -> float:
    """How big a pull / press (N) or pour (g) the expert can answer, times ``fraction``.

    Bounded by (1) the grip at the force limit with the largest margin (2.0), and (2) for a
    ramp or a pour, the load rate the expert can follow (its spare grip over ANSWER_TIME_S);
    a step or an impulse arrives at once, so it must fit in the spare grip itself.
    """
    mg = obj.mass_g / 1000.0 * GRAVITY_M_S2
    limit_n = 0.8 * obj.force_cap_n(20.0)
    extra = 2.0 * obj.friction * limit_n / 2.0 - mg
    spare = 2.0 * obj.friction * _expert_hold_n(obj) - mg
    if kind == "pour" or profile == "ramp":
        extra = min(extra, spare / ANSWER_TIME_S * duration_s)
    else:
        extra = min(extra, 0.8 * spare)
    extra = max(extra, 0.0)
    if kind == "pour":
        return fraction * min(extra / GRAVITY_M_S2 * 1000.0, obj.capacity_g)
    return fraction * min(extra, max_push_n)


def make_protocol(config: DatasetConfig, objects: dict[str, ObjectSpec]) -> list[Any]:
    """The list of :class:`TrialSpec` for a build: objects round-robin, parameters seeded."""
    from agpt.demo.trial import TrialSpec

    names = sorted(objects)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0xDA7A]))
    n_careless = round(config.n_trials * config.careless_share)
    # Careless trials spread evenly over the run (and so over the objects).
    careless = set(np.linspace(0, config.n_trials - 1, n_careless).round().astype(int).tolist())
    specs = []
    for i in range(config.n_trials):
        name = names[i % len(names)]
        obj = objects[name]
        free = max(0.0, obj.height_mm / 2.0 - 15.0)  # pad half height 10 mm + 5 mm clearance
        height = float(rng.uniform(-1.0, 1.0)) * config.height_fraction * free
        scale = float(rng.uniform(*config.width_scale))
        kind = config.disturbances[int(rng.integers(len(config.disturbances)))]
        profile = str(rng.choice(["ramp", "ramp", "step", "impulse"]))
        duration = float(rng.uniform(*config.duration_s))
        frac = float(rng.uniform(*config.amount_fraction))
        direction = (0.0, 0.0, -1.0)
        if kind == "pour":
            profile = "ramp"
        elif profile == "impulse":
            duration *= 0.4  # a tug or a tap, not a sustained push
        amount = disturbance_amount(obj, kind, profile, duration, frac, config.max_push_n)
        if kind == "pull":
            # Pull down and somewhat sideways, as a hand pulls on a held bottle.
            a = float(rng.uniform(0.0, 2.0 * math.pi))
            s = float(rng.uniform(0.0, 0.4))
            direction = (s * math.cos(a), s * math.sin(a), -1.0)
        specs.append(
            TrialSpec(
                trial_index=i,
                object=name,
                seed=int(rng.integers(2**31 - 1)),
                catalog=config.objects,
                operator="careless" if i in careless else "expert",
                grasp_height_mm=round(height, 2),
                width_scale=round(scale, 4),
                disturbance=kind,
                amount=round(amount, 4),
                profile=profile,
                direction=direction,
                disturb_duration_s=round(duration, 3),
            )
        )
    return specs


def check_no_test_objects(train: dict[str, ObjectSpec], test: dict[str, ObjectSpec]) -> None:
    """Raise :class:`DatasetError` if a test object (by name or physical spec) is in ``train``."""
    same_name = sorted(set(train) & set(test))
    if same_name:
        raise DatasetError(f"test objects in the training catalog: {same_name}")

    def key(o: ObjectSpec) -> tuple[Any, ...]:
        return (o.shape, o.size_mm, o.mass_g, o.capacity_g, o.friction)

    test_keys = {key(o): n for n, o in test.items()}
    clones = sorted(f"{n} = {test_keys[key(o)]}" for n, o in train.items() if key(o) in test_keys)
    if clones:
        raise DatasetError(f"training objects identical to test objects: {clones}")


def select_points(first: int, last: int, k: int) -> np.ndarray[Any, np.dtype[np.int64]]:
    """``k`` ticks evenly spaced over [first, last] (all of them if the segment is shorter)."""
    if k <= 0 or last < first:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.round(np.linspace(first, last, k)).astype(np.int64))


# -- workers -------------------------------------------------------------------------------------
def _run_one(spec: Any) -> tuple[Any, pa.Table, dict[str, Any]]:
    from agpt.demo.trial import run_trial

    r = run_trial(spec)
    return spec, r.table, r.info


def _results(
    specs: Sequence[Any], workers: int, executor: Any = None
) -> Iterator[tuple[Any, pa.Table, dict[str, Any]]]:
    if executor is not None:  # an agpt.executors.Executor (process pool or Ray), in protocol order
        yield from executor.map(_run_one, specs)
        return
    if workers <= 1:
        for s in specs:
            yield _run_one(s)
        return
    # fork is cheapest (MuJoCo and the catalog are already imported); results come back in
    # protocol order (imap), so the output does not depend on scheduling.
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(workers) as pool:
        yield from pool.imap(_run_one, specs, chunksize=2)


# -- build ---------------------------------------------------------------------------------------
def build_datasets(
    out_dir: str | os.PathLike[str],
    config: DatasetConfig | None = None,
    *,
    workers: int = 2,
    progress: Callable[[int, dict[str, int]], None] | None = None,
    overwrite: bool = False,
    executor: Any = None,
) -> dict[str, Any]:
    """Run the protocol and write the three sets, the episodes and the card; returns the card.

    ``progress(n_done, counts_so_far)`` is called after every trial. ``executor`` (an
    :class:`agpt.executors.Executor`) runs the trials instead of a pool of ``workers``; the
    output is the same either way.
    """
    from agpt.demo.trial import TRIAL_COLUMNS

    cfg = config or DatasetConfig()
    t0 = time.perf_counter()
    train = resolve_objects(cfg.objects)
    test = resolve_objects(cfg.test_objects)
    check_no_test_objects(train, test)
    specs = make_protocol(cfg, train)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    schema = make_schema(TRIAL_COLUMNS, sim=True)

    def recorder(name: str, **info: Any) -> RunRecorder:
        # Offline writing: one chunk per trial (flush_rows never reached), compacted at close.
        return RunRecorder(
            out / name,
            source="sim",
            seed=cfg.seed,
            schema=schema,
            overwrite=overwrite,
            flush_rows=1 << 30,
            flush_interval_s=math.inf,
            info={"dataset.set": name, **info},
        )

    rec = {name: recorder(name, protocol=cfg.as_json()) for name in SETS}
    episodes = recorder("episodes") if cfg.store_episodes else None
    counts: dict[str, int] = {s: 0 for s in SETS}
    per_object: dict[str, Counter[str]] = defaultdict(Counter)
    balance = Counter[str]()
    outcomes = Counter[str]()
    seg_lengths: dict[str, list[int]] = defaultdict(list)
    sim_s = 0.0
    try:
        for n, (spec, table, info) in enumerate(_results(specs, workers, executor), start=1):
            if spec.object not in train or spec.object in test:
                raise DatasetError(f"trial {spec.trial_index}: object {spec.object!r} not allowed")
            sim_s += float(info["duration_s"])
            ep = spec.trial_index
            if episodes is not None:
                episodes.write_episode(table, **spec.as_info(), **_short(info))
            segs: dict[str, list[int]] = info["segments"]
            for name, (a, b) in segs.items():
                seg_lengths[name].append(b - a + 1)
            picks: dict[str, list[np.ndarray[Any, np.dtype[np.int64]]]] = defaultdict(list)
            if "grasp" in segs:
                a, b = segs["grasp"]
                picks["initial_grasp"].append(select_points(a, b, cfg.points_initial_grasp))
                picks["stability"].append(select_points(a, b, cfg.points_stable))
            if "hold" in segs:
                a, b = segs["hold"]
                picks["stability"].append(select_points(a, b, cfg.points_held))
            if "drop" in segs:
                a, b = segs["drop"]
                picks["stability"].append(select_points(a, b, cfg.points_unstable))
            if "adapt" in segs:
                a, b = segs["adapt"]
                picks["adaptation"].append(select_points(a, b, cfg.points_adaptation))
            for set_name, idx in picks.items():
                rows = np.concatenate(idx)
                sub = table.take(pa.array(rows))
                sub = sub.set_column(0, "episode_index", pa.array(np.full(len(rows), ep)))
                rec[set_name].write_rows(sub)
                counts[set_name] += len(rows)
                per_object[spec.object][set_name] += len(rows)
                if set_name == "stability":
                    st = sub.column("label.stable").to_numpy()
                    balance["stable"] += int((st == 1).sum())
                    balance["unstable"] += int((st == 0).sum())
            outcomes[_outcome(spec.operator, info)] += 1
            per_object[spec.object]["trials"] += 1
            if progress is not None:
                progress(n, counts)
    finally:
        for r in rec.values():
            r.close()
        if episodes is not None:
            episodes.close()
    wall = time.perf_counter() - t0
    card = _card(cfg, counts, per_object, balance, outcomes, seg_lengths, wall, sim_s, workers)
    card["train_objects"] = sorted(train)
    card["test_objects_excluded"] = sorted(test)
    write_json_atomic(out / "dataset_card.json", card)
    (out / "dataset_card.md").write_text(card_markdown(card), encoding="utf-8")
    return card


def _short(info: dict[str, Any]) -> dict[str, Any]:
    keep = ("width_mm", "reaction_delay_s", "margin", "dropped", "crushed", "final_water_g")
    return {f"result.{k}": info[k] for k in keep} | {"segments": info["segments"]}


def _outcome(operator: str, info: dict[str, Any]) -> str:
    if operator == "expert":
        if info["dropped"]:
            return "expert_dropped"
        if info["stable_frame"] is None:
            return "expert_never_stable"
        return "expert_held"
    return "careless_dropped" if info["dropped"] else "careless_held"


def _card(
    cfg: DatasetConfig,
    counts: dict[str, int],
    per_object: dict[str, Counter[str]],
    balance: Counter[str],
    outcomes: Counter[str],
    seg_lengths: dict[str, list[int]],
    wall_s: float,
    sim_s: float,
    workers: int,
) -> dict[str, Any]:
    def dev(name: str) -> float:
        return round(counts[name] / PAPER_COUNTS[name] - 1.0, 4)

    proto = hashlib.sha256(json.dumps(cfg.as_json(), sort_keys=True).encode()).hexdigest()[:16]
    return {
        "name": "agpt demonstrations (simulated)",
        "software_version": agpt.__version__,
        "protocol": cfg.as_json(),
        "protocol_hash": proto,
        "counts": dict(counts),
        "total_points": sum(counts.values()),
        "paper_counts": PAPER_COUNTS,
        "deviation_from_paper": {s: dev(s) for s in SETS},
        "label_balance": {"stability": dict(balance)},
        "trial_outcomes": dict(sorted(outcomes.items())),
        "per_object": {o: dict(sorted(c.items())) for o, c in sorted(per_object.items())},
        "segment_ticks_mean": {k: round(float(np.mean(v)), 1) for k, v in seg_lengths.items()},
        "points": (
            "a point is one 160 Hz tick; each segment contributes points_per_* ticks evenly "
            "spaced over it (linspace, rounded, unique)"
        ),
        "time": {
            "wall_s": round(wall_s, 2),
            "simulated_s": round(sim_s, 2),
            "workers": workers,
            "host": platform.node(),
            "cpus": os.cpu_count(),
        },
    }


def card_markdown(card: dict[str, Any]) -> str:
    """The dataset card as Markdown (the JSON card has the same content)."""
    c, p = card["counts"], card["paper_counts"]
    lines = [
        f"# Dataset card: {card['name']}",
        "",
        f"agpt {card['software_version']}, protocol hash `{card['protocol_hash']}`, "
        f"seed {card['protocol']['seed']}, {card['protocol']['n_trials']} trials.",
        f"Built in {card['time']['wall_s']:.1f} s wall ({card['time']['simulated_s']:.0f} s "
        f"simulated, {card['time']['workers']} workers).",
        "",
        "| set | points | paper | deviation |",
        "|---|---:|---:|---:|",
    ]
    for s in SETS:
        lines.append(f"| {s} | {c[s]} | {p[s]} | {card['deviation_from_paper'][s]:+.1%} |")
    bal = card["label_balance"]["stability"]
    lines += [
        "",
        f"Stability labels: {bal.get('stable', 0)} stable (1), {bal.get('unstable', 0)} "
        "unstable (0).",
        "",
        "Trial outcomes: " + ", ".join(f"{k} {v}" for k, v in card["trial_outcomes"].items()) + ".",
        "",
        "| object | trials | initial_grasp | stability | adaptation |",
        "|---|---:|---:|---:|---:|",
    ]
    for o, row in card["per_object"].items():
        lines.append(
            f"| {o} | {row.get('trials', 0)} | {row.get('initial_grasp', 0)} | "
            f"{row.get('stability', 0)} | {row.get('adaptation', 0)} |"
        )
    lines += [
        "",
        f"Test objects excluded (asserted absent): {', '.join(card['test_objects_excluded'])}.",
        "",
        f"Points: {card['points']}. Mean segment length in ticks: "
        + ", ".join(f"{k} {v}" for k, v in card["segment_ticks_mean"].items())
        + ".",
        "",
        "Simulator truth (`sim.*` columns) is for evaluation and relabelling only, never a "
        "model input. See docs/data.md.",
        "",
    ]
    return "\n".join(lines)


# -- loading -------------------------------------------------------------------------------------
def load_set(out_dir: str | os.PathLike[str], name: str) -> RunLog:
    """One set of a built dataset, checked: schema version, label columns, set name."""
    if name not in SETS:
        raise DatasetError(f"unknown set {name!r} (allowed: {', '.join(SETS)})")
    path = Path(out_dir) / name
    try:
        log = read_log(path, require=SET_REQUIRED[name])
    except LogSchemaError as exc:
        raise DatasetError(f"dataset set {name!r}: {exc}") from exc
    found = log.meta.get("info", {}).get("dataset.set")
    if found != name:
        raise DatasetError(f"{path}: meta.json says set {found!r}, expected {name!r}")
    return log
