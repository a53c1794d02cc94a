"""Running many :class:`~agpt.eval.spec.RunSpec` s on an :mod:`agpt.executors` executor:
this process, a process pool or Ray.

Specs are picklable data; each worker builds its world and engine itself. A run that raises is
recorded as a result with an ``error`` field instead of stopping the evaluation, so that one
broken object shows in the report rather than hiding everything else.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Sequence
from typing import Any

from agpt.eval.protocol import run_spec
from agpt.eval.spec import RunSpec
from agpt.executors import Executor, ProcessExecutor

Progress = Callable[[int, int, dict[str, Any]], None]


def safe_run(spec: RunSpec) -> dict[str, Any]:
    """:func:`run_spec` that returns the error instead of raising (worker entry point)."""
    try:
        return run_spec(spec)
    except Exception as exc:  # one bad run must not take the others down
        return error_row(spec, exc)


def error_row(spec: RunSpec, exc: Exception) -> dict[str, Any]:
    """The result row of a run that raised ``exc`` (call it inside the ``except``: the row
    carries the traceback)."""
    return {
        **spec.row_head(),
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": traceback.format_exc(limit=6),
    }


def run_all(
    specs: Sequence[RunSpec],
    *,
    jobs: int = 1,
    progress: Progress | None = None,
    executor: Executor | None = None,
) -> list[dict[str, Any]]:
    """Results in the order of ``specs``, each exactly once. Without an ``executor``, ``jobs`` > 1
    uses a spawn-context process pool. The longest runs are submitted first so that the workers
    finish together. A run re-run after its worker died carries ``attempts`` (> 1)."""
    total = len(specs)
    results: list[dict[str, Any] | None] = [None] * total
    order = sorted(range(total), key=lambda i: -specs[i].max_duration_s)
    ex = executor if executor is not None else ProcessExecutor(jobs)
    for done, d in enumerate(ex.run(safe_run, specs, order), 1):
        if results[d.index] is not None:  # an executor must never hand a run back twice
            raise RuntimeError(f"run {specs[d.index].key()} came back twice")
        row = d.value
        if d.attempts > 1:
            row["attempts"] = d.attempts
        results[d.index] = row
        if progress:
            progress(done, total, row)
    missing = [specs[i].key() for i, r in enumerate(results) if r is None]
    if missing:
        raise RuntimeError(f"{len(missing)} run(s) never came back: {missing[:5]}")
    return [r for r in results if r is not None]
