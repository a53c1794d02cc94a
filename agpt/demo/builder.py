"""The one dataset builder: cuts the three sets from labelled episodes and writes the card.

``add_episode()`` labels one episode from its marks (:mod:`agpt.demo.labels`: the one labelling
code path), writes it to ``episodes/`` and its points to the sets. What a *point* is: one 160 Hz
tick of a segment. Each segment contributes ``points_per_*`` ticks evenly spaced from its first
to its last tick (``np.linspace``, rounded, de-duplicated; a segment shorter than that gives all
its ticks). The set rows keep ``episode_index`` and ``frame_index`` so that a model needing
history (the adaptation window) takes it from ``episodes/``. Nothing is written under the
output's names until the build has finished: the parts are made in a hidden directory next to
them and moved into place at the end.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import platform
import shutil
import time
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

import agpt
from agpt.data.dataset import ALL_PARTS, SETS, DatasetError
from agpt.data.recorder import RunRecorder, write_json_atomic
from agpt.data.schema import (
    FPS,
    Schema,
)
from agpt.demo.card import card_markdown
from agpt.demo.labels import (
    SETTLE_S,
    Mark,
    Segments,
    label_table,
    segments_from_marks,
)
from agpt.demo.set_protocol import DatasetConfig

#: Paper §III-B: 30000 points = 10000 + 6000 + 14000.
PAPER_COUNTS = {"initial_grasp": 10000, "stability": 6000, "adaptation": 14000}


def select_points(first: int, last: int, k: int) -> np.ndarray[Any, np.dtype[np.int64]]:
    """``k`` ticks evenly spaced over [first, last] (all of them if the segment is shorter)."""
    if k <= 0 or last < first:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.round(np.linspace(first, last, k)).astype(np.int64))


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
    "stable": (80, "stable rows", "the mixture has 40 features (42 with the skin's change)"),
    "unstable": (
        80,
        "unstable rows (drops: x)",
        "the mixture has 40 features (42 with the skin's change)",
    ),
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
            "takeover": cfg.points_adaptation,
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
            if name in ("adapt", "takeover"):
                # A person's correction of a running learned grip is an adaptation label too.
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
