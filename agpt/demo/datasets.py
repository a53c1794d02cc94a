"""The paper's three training sets, built from any demonstration logs or the simulated protocol.

One builder (:class:`DatasetBuilder`) cuts the sets from episodes and their *marks*
(:mod:`agpt.demo.labels`: the one labelling code path). It is fed two ways:

* :func:`~agpt.demo.from_logs.build_from_logs` -- ``agpt-dataset build --logs DIR... --out DIR``
  (:mod:`agpt.cli.dataset`): run logs of teleoperated demonstrations, on hardware or on the
  simulator, or of scripted trials; every episode's marks are in its ``meta.json`` entry.
* :func:`build_datasets` -- ``tools/make_datasets.py``: the simulated protocol (paper §III-B:
  1200 trials on the 12 training objects, varied over grip height, size/curvature and the
  disturbance -- a pull, a press or water poured in), each trial's marks derived from truth
  by :func:`agpt.demo.trial.run_trial`, fed to the same builder as it runs.

The builder is :mod:`agpt.demo.builder`, the protocol :mod:`agpt.demo.set_protocol`, the card
:mod:`agpt.demo.card`; the layout of a built dataset and loading a set are :mod:`agpt.data.dataset`.
This module builds from the protocol and gathers the building API in one place.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import signal
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from agpt.data.dataset import ALL_PARTS, SETS, DatasetError
from agpt.data.schema import (
    make_schema,
)
from agpt.demo.builder import (
    ADAPT_WINDOW_STEPS,
    MIN_TO_TRAIN,
    PAPER_COUNTS,
    BuildConfig,
    DatasetBuilder,
    select_points,
)
from agpt.demo.card import card_markdown
from agpt.demo.from_logs import build_from_logs, find_logs, read_marks
from agpt.demo.labels import (
    marks_from_json,
)
from agpt.demo.set_protocol import (
    ANSWER_TIME_S,
    DatasetConfig,
    check_no_test_objects,
    disturbance_amount,
    make_protocol,
)

__all__ = [
    "ADAPT_WINDOW_STEPS",
    "ALL_PARTS",
    "ANSWER_TIME_S",
    "MIN_TO_TRAIN",
    "PAPER_COUNTS",
    "SETS",
    "BuildConfig",
    "DatasetBuilder",
    "DatasetConfig",
    "DatasetError",
    "build_datasets",
    "build_from_logs",
    "card_markdown",
    "check_no_test_objects",
    "disturbance_amount",
    "find_logs",
    "make_protocol",
    "read_marks",
    "select_points",
]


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
    yield from ordered_pool_map(_run_one, specs, workers)


def _worker_init() -> None:
    # A forked worker inherits the parent's signal handlers (a rig's only sets a flag; the test
    # suite's process carries Ray's by the time it builds sets): a worker once outlived the
    # pool's SIGTERM there and the join waited for ever. The default handler ends it.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def ordered_pool_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> Iterator[Any]:
    """fn over items in ``workers`` forked processes (spawned where fork is not offered), the
    results in the items' order (imap), so the output does not depend on scheduling; fork is
    cheapest (MuJoCo and the catalog are already imported). Once every result is in, the
    workers are let go and joined (close, not terminate); a consumer that stops early or an
    error terminates them."""
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    pool = ctx.Pool(workers, initializer=_worker_init)
    try:
        yield from pool.imap(fn, items, chunksize=2)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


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
