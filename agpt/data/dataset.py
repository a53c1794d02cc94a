"""The paper's three training sets, from any demonstration logs (issues 4 and 17).

One builder (:class:`DatasetBuilder`) cuts the sets from episodes and their *marks*
(:mod:`agpt.demo.labels`: the one labelling code path). It is fed two ways:

* :func:`build_from_logs` -- ``agpt-dataset build --logs DIR... --out DIR``
  (:mod:`agpt.demo.build`): run logs of teleoperated demonstrations, on hardware or on the
  simulator, or of scripted trials; every episode's marks are in its ``meta.json`` entry.
* :func:`build_datasets` -- ``tools/make_datasets.py``: the simulated protocol (paper §III-B:
  1200 trials on the 12 training objects, varied over grip height, size/curvature and the
  disturbance -- a pull, a press or water poured in), each trial's marks derived from truth
  by :func:`agpt.demo.trial.run_trial`, fed to the same builder as it runs.

Output directory (every part a run log in the recorder's format, readable by
:func:`agpt.data.reader.read_log`)::

    out/episodes/        every tick of every episode (160 Hz), labelled, marks in meta.json
    out/initial_grasp/   points of the 'grasp' segments (contact .. stable minimal-force hold)
    out/stability/       points of 'grasp' (1), 'hold' (1 / 0) and 'drop' (0) segments
    out/adaptation/      points of the 'adapt' segments (disturbance .. end + settle)
    out/dataset_card.json, out/dataset_card.md

What a *point* is: one 160 Hz tick of a segment. Each segment contributes ``points_per_*``
ticks evenly spaced from its first to its last tick (``np.linspace``, rounded, de-duplicated;
a segment shorter than that gives all its ticks). The set rows keep ``episode_index`` and
``frame_index`` so that a model needing history (the adaptation window) takes it from
``episodes/``. Nothing is written under the output's names until the build has finished: the
parts are made in a hidden directory next to them and moved into place at the end.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import multiprocessing as mp
import os
import platform
import shutil
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import agpt
from agpt.data.reader import LogSchemaError, RunLog, data_files, read_log, read_meta
from agpt.data.recorder import META_NAME, RunRecorder, write_json_atomic
from agpt.data.schema import (
    BASE_COLUMNS,
    FPS,
    LABEL_COLUMNS,
    SIM_COLUMNS,
    Column,
    Schema,
    is_reserved,
    make_schema,
)
from agpt.demo.labels import (
    MARKS_SIDECAR,
    SEGMENTING,
    SETTLE_S,
    Mark,
    MarkError,
    Segments,
    label_table,
    marks_from_json,
    segments_from_marks,
)

if TYPE_CHECKING:  # the simulator is imported where the protocol runs, not for log builds
    from agpt.sim.catalog import ObjectSpec

SETS = ("initial_grasp", "stability", "adaptation")
#: Everything a build writes in its output directory.
ALL_PARTS = (*SETS, "episodes", "dataset_card.json", "dataset_card.md")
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
    from agpt.sim.catalog import GRAVITY_M_S2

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
    from agpt.sim.catalog import GRAVITY_M_S2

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


# -- the builder ---------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class BuildConfig:
    """How segments become set points (the ``points_*`` of :class:`DatasetConfig`)."""

    points_initial_grasp: int = 10
    points_stable: int = 3
    points_held: int = 4
    points_unstable: int = 15
    points_adaptation: int = 14
    settle_s: float = SETTLE_S  # an adapt segment goes on this long after its disturbance
    store_episodes: bool = True

    @classmethod
    def of(cls, cfg: DatasetConfig) -> BuildConfig:
        return cls(
            points_initial_grasp=cfg.points_initial_grasp,
            points_stable=cfg.points_stable,
            points_held=cfg.points_held,
            points_unstable=cfg.points_unstable,
            points_adaptation=cfg.points_adaptation,
            store_episodes=cfg.store_episodes,
        )

    def as_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


#: Below these a set is reported as too small to train (agpt-train, its defaults): why, in the
#: words the card uses. Heuristics, not hard limits: agpt-train itself refuses only empty sets
#: and a stability set with one class.
MIN_TO_TRAIN: dict[str, tuple[int, str, str]] = {
    "initial_grasp_episodes": (
        10,
        "demonstrations with a grasp (g)",
        "the generator learns one opening per demonstration",
    ),
    "stable": (80, "stable rows", "the mixture has 40 features"),
    "unstable": (80, "unstable rows (drops: x)", "the mixture has 40 features"),
    "adaptation": (64, "rows with a full 32-tick history", "one training batch"),
    "objects": (
        4,
        "objects with a grasp",
        "agpt-train holds 3 out for validation by default: --set val_objects=1 with fewer",
    ),
}
#: The adaptation window agpt-train uses by default (AdaptTrainConfig.window_steps).
ADAPT_WINDOW_STEPS = 32


@dataclass(slots=True)
class _Tally:
    counts: dict[str, int] = field(default_factory=lambda: {s: 0 for s in SETS})
    per_object: dict[str, Counter[str]] = field(default_factory=lambda: defaultdict(Counter))
    balance: Counter[str] = field(default_factory=Counter)
    outcomes: Counter[str] = field(default_factory=Counter)
    seg_lengths: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    grasp_objects: set[str] = field(default_factory=set)
    grasp_episodes: int = 0
    adapt_full_window: int = 0
    notes: list[str] = field(default_factory=list)
    episodes: int = 0
    frames: int = 0


class DatasetBuilder:
    """Cuts the three sets from labelled episodes; see the module doc.

    ``add_episode()`` labels one episode from its marks (:mod:`agpt.demo.labels`), writes it to
    ``episodes/`` and its points to the sets; ``finish()`` writes the card and moves every part
    into ``out_dir``; ``abort()`` (or an exception inside ``with``) leaves ``out_dir`` as it was.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        schema: Schema,
        config: BuildConfig | None = None,
        *,
        source: str,
        seed: int | None = None,
        set_info: Mapping[str, Any] | None = None,
        overwrite: bool = False,
    ) -> None:
        self.out = Path(out_dir)
        self.config = cfg = config or BuildConfig()
        self.schema = schema
        self.parts = [*SETS, *(["episodes"] if cfg.store_episodes else [])]
        existing = [n for n in ALL_PARTS if (self.out / n).exists()]
        if existing and not overwrite:
            raise DatasetError(
                f"{self.out}: already holds {', '.join(existing)} (pass --overwrite to replace)"
            )
        self.out.mkdir(parents=True, exist_ok=True)
        self.stage = self.out / f".partial-{os.getpid()}-{time.monotonic_ns() % 10**9}"
        self.stage.mkdir()
        self.tally = _Tally()
        self.t0 = time.perf_counter()
        self._closed = False

        def recorder(name: str, info: Mapping[str, Any]) -> RunRecorder:
            # Offline writing: one chunk per episode (flush_rows never reached), compacted at
            # close.
            return RunRecorder(
                self.stage / name,
                source=source,
                seed=seed,
                schema=schema,
                flush_rows=1 << 30,
                flush_interval_s=math.inf,
                info={"dataset.set": name, **info},
            )

        try:
            self.sets = {name: recorder(name, set_info or {}) for name in SETS}
            self.episodes = recorder("episodes", {}) if cfg.store_episodes else None
        except BaseException:
            shutil.rmtree(self.stage, ignore_errors=True)
            raise

    def __enter__(self) -> DatasetBuilder:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if exc_type is not None:
            self.abort()

    def add_episode(
        self,
        table: pa.Table,
        marks: Sequence[Mark],
        *,
        object_name: str,
        max_force_n: float,
        frame_dt_s: float = 1.0 / FPS,
        info: Mapping[str, Any] | None = None,
        where: str = "episode",
    ) -> Segments:
        """Label one episode (rows in tick order, frames 0..n-1) from ``marks`` and cut it."""
        cfg, tally = self.config, self.tally
        n = table.num_rows
        found = segments_from_marks(marks, n, frame_dt_s, settle_s=cfg.settle_s, where=where)
        table = label_table(table, found, max_force_n=max_force_n, frame_dt_s=frame_dt_s)
        ep = tally.episodes
        tally.episodes += 1
        tally.frames += n
        if self.episodes is not None:
            ep_info = dict(info or {})
            ep_info.setdefault("object", object_name)
            ep_info["marks"] = [m.as_json() for m in marks]
            ep_info["segments"] = found.as_json()
            self.episodes.write_episode(table, **ep_info)
        asked = {
            "grasp": cfg.points_initial_grasp,
            "drop": cfg.points_unstable,
            "hold": cfg.points_held,
            "adapt": cfg.points_adaptation,
        }
        for name, a, b in found.spans:
            tally.seg_lengths[name].append(b - a + 1)
            if b - a + 1 < asked[name]:
                found.notes.append(
                    f"{name} segment {a}..{b}: {b - a + 1} ticks, fewer than the "
                    f"{asked[name]} points asked"
                )
        tally.notes.extend(f"{where}: {note}" for note in found.notes)
        picks: dict[str, list[np.ndarray[Any, np.dtype[np.int64]]]] = defaultdict(list)
        for name, a, b in found.spans:
            if name == "grasp":
                picks["initial_grasp"].append(select_points(a, b, cfg.points_initial_grasp))
                picks["stability"].append(select_points(a, b, cfg.points_stable))
        for name, a, b in found.spans:
            if name == "hold":
                picks["stability"].append(select_points(a, b, cfg.points_held))
        for name, a, b in found.spans:
            if name == "drop":
                picks["stability"].append(select_points(a, b, cfg.points_unstable))
        for name, a, b in found.spans:
            if name == "adapt":
                picks["adaptation"].append(select_points(a, b, cfg.points_adaptation))
        for set_name in SETS:
            if set_name not in picks:
                continue
            rows = np.concatenate(picks[set_name])
            sub = table.take(pa.array(rows))
            sub = sub.set_column(0, "episode_index", pa.array(np.full(len(rows), ep)))
            self.sets[set_name].write_rows(sub)
            tally.counts[set_name] += len(rows)
            tally.per_object[object_name][set_name] += len(rows)
            if set_name == "stability":
                st = sub.column("label.stable").to_numpy()
                tally.balance["stable"] += int((st == 1).sum())
                tally.balance["unstable"] += int((st == 0).sum())
            if set_name == "initial_grasp":
                tally.grasp_episodes += 1
                tally.grasp_objects.add(object_name)
            if set_name == "adaptation":
                tally.adapt_full_window += int((rows >= ADAPT_WINDOW_STEPS - 1).sum())
        tally.outcomes[found.outcome] += 1
        tally.per_object[object_name]["episodes"] += 1
        return found

    def too_small(self) -> list[dict[str, Any]]:
        """The sets (or inputs) below :data:`MIN_TO_TRAIN`, each with what it has and needs."""
        t = self.tally
        have = {
            "initial_grasp_episodes": (t.grasp_episodes, "initial_grasp"),
            "stable": (t.balance["stable"], "stability"),
            "unstable": (t.balance["unstable"], "stability"),
            "adaptation": (t.adapt_full_window, "adaptation"),
            "objects": (len(t.grasp_objects), "initial_grasp"),
        }
        out = []
        for key, (need, what, why) in MIN_TO_TRAIN.items():
            n, set_name = have[key]
            if n < need:
                out.append({"set": set_name, "what": what, "have": n, "need": need, "why": why})
        return out

    def finish(self, card_extra: Mapping[str, Any] | None = None, *, name: str) -> dict[str, Any]:
        """Close the parts, write the card, move everything into ``out_dir``; returns the card."""
        try:
            for r in self.sets.values():
                r.close()
            if self.episodes is not None:
                self.episodes.close()
            card = self._card(name, card_extra or {})
            write_json_atomic(self.stage / "dataset_card.json", card)
            (self.stage / "dataset_card.md").write_text(card_markdown(card), encoding="utf-8")
            old = self.out / f"{self.stage.name}.old"
            old.mkdir()
            # Every part of an earlier build goes (an episodes/ this build does not write would
            # not match the new sets), then the new ones move in.
            for part in ALL_PARTS:
                if (self.out / part).exists():
                    os.replace(self.out / part, old / part)
            for part in [*self.parts, "dataset_card.json", "dataset_card.md"]:
                os.replace(self.stage / part, self.out / part)
            shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            self.abort()
            raise
        shutil.rmtree(self.stage, ignore_errors=True)
        self._closed = True
        return card

    def abort(self) -> None:
        """Drop everything written so far (``out_dir`` keeps what it had)."""
        if self._closed:
            return
        self._closed = True
        for r in [*self.sets.values(), *([self.episodes] if self.episodes else [])]:
            with contextlib.suppress(Exception):  # the staging directory goes anyway
                r.close()
        shutil.rmtree(self.stage, ignore_errors=True)

    def _card(self, name: str, extra: Mapping[str, Any]) -> dict[str, Any]:
        t = self.tally
        counts = dict(t.counts)

        def dev(s: str) -> float:
            return round(counts[s] / PAPER_COUNTS[s] - 1.0, 4)

        card: dict[str, Any] = {
            "name": name,
            "software_version": agpt.__version__,
            "counts": counts,
            "total_points": sum(counts.values()),
            "paper_counts": PAPER_COUNTS,
            "deviation_from_paper": {s: dev(s) for s in SETS},
            "label_balance": {"stability": dict(t.balance)},
            "episodes": t.episodes,
            "frames": t.frames,
            "episode_outcomes": dict(sorted(t.outcomes.items())),
            "per_object": {o: dict(sorted(c.items())) for o, c in sorted(t.per_object.items())},
            "segment_ticks_mean": {
                k: round(float(np.mean(v)), 1) for k, v in t.seg_lengths.items()
            },
            "points": (
                "a point is one 160 Hz tick; each segment contributes points_per_* ticks evenly "
                "spaced over it (linspace, rounded, unique)"
            ),
            "build": self.config.as_json(),
            "too_small": self.too_small(),
            "notes": t.notes[:200],
            "notes_total": len(t.notes),
        }
        card.update(extra)
        card["time"] = {
            "wall_s": round(time.perf_counter() - self.t0, 2),
            **card.get("time", {}),
            "host": platform.node(),
            "cpus": os.cpu_count(),
        }
        return card


# -- the simulated protocol (tools/make_datasets.py) ---------------------------------------------
def build_datasets(
    out_dir: str | os.PathLike[str],
    config: DatasetConfig | None = None,
    *,
    workers: int = 2,
    progress: Callable[[int, dict[str, int]], None] | None = None,
    overwrite: bool = False,
    executor: Any = None,
    trial_logs: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Run the protocol and write the three sets, the episodes and the card; returns the card.

    ``trial_logs``: also write every trial as its own run log there (``trial-00000`` ...,
    :func:`agpt.demo.trial.record_trial`), the input ``agpt-dataset build`` takes.

    Every trial's truth-derived marks go through :class:`DatasetBuilder`, as a log's do in
    :func:`build_from_logs`. ``progress(n_done, counts_so_far)`` is called after every trial.
    ``executor`` (an :class:`agpt.executors.Executor`) runs the trials instead of a pool of
    ``workers``; the output is the same either way.
    """
    from agpt.demo.trial import TRIAL_COLUMNS
    from agpt.sim.catalog import resolve_objects

    cfg = config or DatasetConfig()
    t0 = time.perf_counter()
    train = resolve_objects(cfg.objects)
    test = resolve_objects(cfg.test_objects)
    check_no_test_objects(train, test)
    specs = make_protocol(cfg, train)
    schema = make_schema(TRIAL_COLUMNS, sim=True)
    outcomes = Counter[str]()
    sim_s = 0.0
    with DatasetBuilder(
        out_dir,
        schema,
        BuildConfig.of(cfg),
        source="sim",
        seed=cfg.seed,
        set_info={"protocol": cfg.as_json()},
        overwrite=overwrite,
    ) as builder:
        for n, (spec, table, info) in enumerate(_results(specs, workers, executor), start=1):
            if spec.object not in train or spec.object in test:
                raise DatasetError(f"trial {spec.trial_index}: object {spec.object!r} not allowed")
            sim_s += float(info["duration_s"])
            if trial_logs is not None:
                from agpt.demo.trial import TrialResult, record_trial

                result = TrialResult(spec, table, {}, info, marks=marks_from_json(info["marks"]))
                record_trial(
                    result, Path(trial_logs) / f"trial-{spec.trial_index:05d}", overwrite=overwrite
                )
            builder.add_episode(
                table,
                marks_from_json(info["marks"]),
                object_name=spec.object,
                max_force_n=float(info["max_force_n"]),
                info={**spec.as_info(), **_short(info)},
                where=f"trial {spec.trial_index}",
            )
            outcomes[_outcome(spec.operator, info)] += 1
            builder.tally.per_object[spec.object]["trials"] += 1
            if progress is not None:
                progress(n, builder.tally.counts)
        proto = hashlib.sha256(json.dumps(cfg.as_json(), sort_keys=True).encode()).hexdigest()
        card = builder.finish(
            {
                "protocol": cfg.as_json(),
                "protocol_hash": proto[:16],
                "trial_outcomes": dict(sorted(outcomes.items())),
                "train_objects": sorted(train),
                "test_objects_excluded": sorted(test),
                "time": {
                    "wall_s": round(time.perf_counter() - t0, 2),
                    "simulated_s": round(sim_s, 2),
                    "workers": workers,
                },
            },
            name="agpt demonstrations (simulated)",
        )
    return card


def _short(info: dict[str, Any]) -> dict[str, Any]:
    keep = ("width_mm", "reaction_delay_s", "margin", "dropped", "crushed", "final_water_g")
    return {f"result.{k}": info[k] for k in keep} | {"max_force_n": info["max_force_n"]}


def _outcome(operator: str, info: dict[str, Any]) -> str:
    if operator == "expert":
        if info["dropped"]:
            return "expert_dropped"
        if info["stable_frame"] is None:
            return "expert_never_stable"
        return "expert_held"
    return "careless_dropped" if info["dropped"] else "careless_held"


# -- run logs (agpt-dataset build) ---------------------------------------------------------------


def find_logs(
    paths: Iterable[str | os.PathLike[str]], *, exclude: str | os.PathLike[str] | None = None
) -> list[Path]:
    """Every run log under ``paths``: a directory with ``meta.json`` is a log, any other
    directory is searched (sorted) for them; hidden directories, and anything under
    ``exclude`` (the build's own output), are skipped."""
    found: list[Path] = []
    skip = Path(exclude).resolve() if exclude is not None else None
    for p in map(Path, paths):
        if (p / META_NAME).is_file():
            found.append(p)
            continue
        if not p.is_dir():
            raise DatasetError(f"{p}: no such log or directory")
        inner = sorted(
            m.parent
            for m in p.rglob(META_NAME)
            if not any(part.startswith(".") for part in m.parent.relative_to(p).parts)
        )
        if not inner:
            raise DatasetError(f"{p}: no run log in it (a log is a directory with {META_NAME})")
        found.extend(inner)
    if skip is not None:
        found = [p for p in found if not p.resolve().is_relative_to(skip)]
        if not found:
            raise DatasetError(f"no run log outside the output directory {exclude}")
    dup = sorted({str(p) for p in found if found.count(p) > 1})
    if dup:
        raise DatasetError(f"logs given twice: {', '.join(dup)}")
    return found


def read_marks(path: Path, meta: Mapping[str, Any]) -> dict[int, list[Mark]]:
    """Each episode's marks: its ``meta.json`` entry, else the log's ``marks.jsonl`` sidecar."""
    out: dict[int, list[Mark]] = {}
    for e in meta.get("episodes", []):
        if "marks" in e:
            try:
                out[int(e["episode_index"])] = marks_from_json(e["marks"])
            except MarkError as exc:
                raise DatasetError(f"log {path}: episode {e['episode_index']}: {exc}") from exc
    side = path / MARKS_SIDECAR
    if side.is_file():
        # One line per change: {"episode_index": e, "marks": [...]}; the last line of an
        # episode is its marks (a crash may have cut the very last line short).
        late: dict[int, list[Mark]] = {}
        lines = side.read_text(encoding="utf-8").splitlines()
        for k, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
                late[int(d["episode_index"])] = marks_from_json(d["marks"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
                if k == len(lines):
                    continue
                raise DatasetError(f"{side}: line {k}: {exc}") from exc
        for ep, marks in late.items():
            out.setdefault(ep, marks)
    return out


@dataclass(slots=True)
class _LogPlan:
    path: Path
    meta: dict[str, Any]
    schema: pa.Schema
    episodes: dict[int, int]  # episode index -> frames
    marks: dict[int, list[Mark]]
    max_force_n: float
    objects: dict[int, str]
    info: dict[int, dict[str, Any]]


def _plan_log(path: Path, settle_s: float) -> _LogPlan:
    """Every check on one log, before anything is written (errors name the log)."""
    try:
        meta = read_meta(path)
        index = read_log(path, columns=["episode_index", "frame_index"])
    except LogSchemaError as exc:
        raise DatasetError(f"log {path}: {exc}") from exc
    fps = meta.get("fps")
    if fps != FPS:
        raise DatasetError(f"log {path}: meta.json says fps {fps!r}, expected {FPS}")
    schema = pq.ParquetFile(index.files[0]).schema_arrow
    ep = index.table.column("episode_index").to_numpy()
    fr = index.table.column("frame_index").to_numpy()
    episodes: dict[int, int] = {}
    if len(ep):
        bounds = np.flatnonzero(np.diff(ep)) + 1
        for rows in np.split(np.arange(len(ep)), bounds):
            e = int(ep[rows[0]])
            if e in episodes:
                raise DatasetError(f"log {path}: episode {e}: its rows are not together")
            if not np.array_equal(fr[rows], np.arange(len(rows))):
                raise DatasetError(
                    f"log {path}: episode {e}: frame_index is not 0..{len(rows) - 1} in order "
                    "(missing or repeated ticks)"
                )
            episodes[e] = len(rows)
    if not episodes:
        raise DatasetError(f"log {path}: no rows")
    marks = read_marks(path, meta)
    made = [m for ms in marks.values() for m in ms if m.kind in SEGMENTING]
    if not made:
        raise DatasetError(
            f"log {path}: no marks in its {len(episodes)} episode(s): nothing says where a grasp "
            "held, a disturbance ran or the object slipped (mark them while recording: g, d, x "
            "in agpt-teleop; see docs/lab_workflow.md)"
        )
    unknown = sorted(set(marks) - set(episodes))
    if unknown:
        raise DatasetError(f"log {path}: marks for episodes {unknown}, which have no rows")
    info_by_ep = {int(e["episode_index"]): dict(e) for e in meta.get("episodes", [])}
    mf = meta.get("info", {}).get("max_force_n")
    for e in episodes:
        mf_e = info_by_ep.get(e, {}).get("max_force_n", mf)
        if mf_e is None:
            raise DatasetError(
                f"log {path}: meta.json has no info.max_force_n (the grip force of set-point "
                "1000, N): label.dforce_n needs it (agpt-teleop records it)"
            )
        try:
            segments_from_marks(
                marks.get(e, []),
                episodes[e],
                1.0 / FPS,
                settle_s=settle_s,
                where=f"log {path}: episode {e}",
            )
        except MarkError as exc:
            raise DatasetError(str(exc)) from exc
    objects = {
        e: str(info_by_ep.get(e, {}).get("object") or meta.get("object") or "?") for e in episodes
    }
    return _LogPlan(
        path=path,
        meta=meta,
        schema=schema,
        episodes=episodes,
        marks=marks,
        max_force_n=float(mf) if mf is not None else math.nan,
        objects=objects,
        info=info_by_ep,
    )


def _common_schema(plans: Sequence[_LogPlan]) -> Schema:
    """Base + label columns, then the ``sim.*`` and the caller's columns every log has (same
    type): a hardware log in the mix means no ``sim.*`` column in the sets."""
    names = [set(p.schema.names) for p in plans]
    common = set.intersection(*names)
    cols: list[Column] = [*BASE_COLUMNS, *LABEL_COLUMNS]
    cols += [c for c in SIM_COLUMNS if c.name in common]
    declared: dict[str, dict[str, Any]] = {}
    for c in plans[0].meta.get("columns", []):
        declared[c["name"]] = c
    taken = {c.name for c in cols}
    for name in plans[0].schema.names:
        if name in taken or name not in common or is_reserved(name) or name not in declared:
            continue
        types = {str(p.schema.field(name).type) for p in plans}
        if len(types) != 1:
            continue
        d = declared[name]
        cols.append(Column(name, d["type"], d.get("unit", ""), d.get("description", ""), 0))
    return Schema(tuple(cols))


def _episode_tables(path: Path) -> Iterator[tuple[int, pa.Table]]:
    """A log's episodes one at a time, streamed through the Parquet batches."""
    pending: list[pa.Table] = []
    current: int | None = None
    for f in data_files(path):
        for batch in pq.ParquetFile(f).iter_batches(batch_size=65536):
            t = pa.Table.from_batches([batch])
            ep = t.column("episode_index").to_numpy()
            bounds = [0, *(np.flatnonzero(np.diff(ep)) + 1).tolist(), len(ep)]
            for a, b in itertools.pairwise(bounds):
                e = int(ep[a])
                if current is not None and e != current:
                    yield current, pa.concat_tables(pending)
                    pending = []
                current = e
                pending.append(t.slice(a, b - a))
    if current is not None:
        yield current, pa.concat_tables(pending)


def build_from_logs(
    logs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: BuildConfig | None = None,
    *,
    overwrite: bool = False,
    exclude_objects: Iterable[str] = (),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """``agpt-dataset build``: the three sets, the episodes and the card from run logs.

    Every log is checked first (schema version, columns, marks that make segments); a bad log
    raises :class:`DatasetError` naming it and what is missing before anything is written.
    Episodes are renumbered in the order of ``logs`` (a directory's logs sorted by path)."""
    cfg = config or BuildConfig()
    t0 = time.perf_counter()
    paths = find_logs(logs, exclude=out_dir)
    plans = [_plan_log(p, cfg.settle_s) for p in paths]
    excluded = set(exclude_objects)
    for plan in plans:
        bad = sorted({o for o in plan.objects.values() if o in excluded})
        if bad:
            raise DatasetError(f"log {plan.path}: excluded objects {bad} in it")
    sources = sorted({str(p.meta.get("source", "?")) for p in plans})
    schema = _common_schema(plans)
    n_total = sum(len(p.episodes) for p in plans)
    inputs = []
    done = 0
    with DatasetBuilder(
        out_dir,
        schema,
        cfg,
        source=sources[0] if len(sources) == 1 else "mixed",
        set_info={"inputs": [str(p.path) for p in plans]},
        overwrite=overwrite,
    ) as builder:
        for plan in plans:
            for e, table in _episode_tables(plan.path):
                if table.num_rows != plan.episodes.get(e):
                    raise DatasetError(f"log {plan.path}: episode {e} changed while building")
                ep_info = {
                    k: v
                    for k, v in plan.info.get(e, {}).items()
                    if k not in ("episode_index", "frames", "marks", "segments")
                }
                mf = float(ep_info.get("max_force_n", plan.max_force_n))
                table = _conform(table, schema)
                builder.add_episode(
                    table,
                    plan.marks.get(e, []),
                    object_name=plan.objects[e],
                    max_force_n=mf,
                    info={
                        **ep_info,
                        "object": plan.objects[e],
                        "max_force_n": mf,
                        "source": plan.meta.get("source"),
                        "source_log": str(plan.path),
                        "source_episode": e,
                    },
                    where=f"log {plan.path}: episode {e}",
                )
                done += 1
                if progress is not None:
                    progress(done, n_total)
            inputs.append(
                {
                    "log": str(plan.path),
                    "source": plan.meta.get("source"),
                    "object": plan.meta.get("object"),
                    "episodes": len(plan.episodes),
                    "frames": sum(plan.episodes.values()),
                    "complete": plan.meta.get("status") == "complete",
                    "marks": sum(len(v) for v in plan.marks.values()),
                }
            )
        unnamed = [i["log"] for i in inputs if not i["object"]]
        extra: dict[str, Any] = {
            "inputs": inputs,
            "sources": sources,
            "time": {"wall_s": round(time.perf_counter() - t0, 2)},
        }
        if unnamed and any(o == "?" for p in plans for o in p.objects.values()):
            builder.tally.notes.append(
                f"no object name in {len(unnamed)} log(s) (agpt-teleop --object NAME): the "
                "per-object split and agpt-train's held-out objects need it"
            )
        card = builder.finish(extra, name="agpt demonstrations (run logs)")
    return card


def _conform(table: pa.Table, schema: Schema) -> pa.Table:
    """The episode with exactly the builder's columns: label columns added where the log has
    none (they are recomputed from the marks anyway), other columns dropped."""
    n = table.num_rows
    for c in LABEL_COLUMNS:
        if c.name not in table.column_names:
            table = table.append_column(c.name, pa.array([c.default] * n, type=c.arrow))
    return table.select(schema.names)


# -- the card ------------------------------------------------------------------------------------
def card_markdown(card: dict[str, Any]) -> str:
    """The dataset card as Markdown (the JSON card has the same content)."""
    c, p = card["counts"], card["paper_counts"]
    lines = [f"# Dataset card: {card['name']}", ""]
    if "protocol" in card:
        lines.append(
            f"agpt {card['software_version']}, protocol hash `{card['protocol_hash']}`, "
            f"seed {card['protocol']['seed']}, {card['protocol']['n_trials']} trials."
        )
    else:
        srcs = ", ".join(card.get("sources", []))
        lines.append(
            f"agpt {card['software_version']}, {len(card.get('inputs', []))} run logs "
            f"({srcs}), {card['episodes']} episodes, {card['frames']} ticks."
        )
    t = card["time"]
    built = f"Built in {t['wall_s']:.1f} s wall"
    if "simulated_s" in t:
        built += f" ({t['simulated_s']:.0f} s simulated, {t['workers']} workers)"
    lines += [
        built + ".",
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
    ]
    if "trial_outcomes" in card:
        lines += [
            "Trial outcomes: "
            + ", ".join(f"{k} {v}" for k, v in card["trial_outcomes"].items())
            + ".",
            "",
        ]
    lines += [
        "Episodes by their marks: "
        + ", ".join(f"{k} {v}" for k, v in card["episode_outcomes"].items())
        + " (grasp: a grasp segment; drop: slipped; discarded; unmarked: no segment).",
        "",
        "| object | episodes | initial_grasp | stability | adaptation |",
        "|---|---:|---:|---:|---:|",
    ]
    for o, row in card["per_object"].items():
        lines.append(
            f"| {o} | {row.get('episodes', 0)} | {row.get('initial_grasp', 0)} | "
            f"{row.get('stability', 0)} | {row.get('adaptation', 0)} |"
        )
    lines.append("")
    if card.get("test_objects_excluded"):
        lines += [
            f"Test objects excluded (asserted absent): {', '.join(card['test_objects_excluded'])}.",
            "",
        ]
    if card.get("inputs"):
        lines += [
            "| log | source | object | episodes | ticks | marks |",
            "|---|---|---|---:|---:|---:|",
        ]
        for i in card["inputs"]:
            lines.append(
                f"| {i['log']} | {i['source']} | {i['object'] or '?'} | {i['episodes']} | "
                f"{i['frames']} | {i['marks']} |"
            )
        lines.append("")
    if card["too_small"]:
        lines.append("**Too small to train** (agpt-train's defaults):")
        lines.append("")
        for w in card["too_small"]:
            lines.append(
                f"- {w['set']}: {w['have']} {w['what']}; need at least {w['need']} ({w['why']})."
            )
        lines.append("")
    if card.get("notes"):
        lines.append(f"Notes on the marks ({card['notes_total']}):")
        lines.append("")
        lines += [f"- {n}" for n in card["notes"][:20]]
        if card["notes_total"] > 20:
            lines.append(f"- ... {card['notes_total'] - 20} more in dataset_card.json")
        lines.append("")
    lines += [
        f"Points: {card['points']}. Mean segment length in ticks: "
        + ", ".join(f"{k} {v}" for k, v in card["segment_ticks_mean"].items())
        + ".",
        "",
        "Labels come from each episode's marks (agpt.demo.labels), never from a `sim.*` column; "
        "simulator truth (`sim.*` columns, simulated data only) is for evaluation, never a "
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
