"""What an episode leaves behind: the run log, a JSON summary and a PNG a person can look at."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agpt.control.loop import Controller
from agpt.control.summary import EpisodeSummary
from agpt.control.viz import DisturbanceSpan, plot_episode


def summary_dict(summary: EpisodeSummary) -> dict[str, Any]:
    d = dataclasses.asdict(summary)
    d["transitions"] = [
        {
            "tick": t.tick,
            "t_s": t.t_s,
            "trigger": t.trigger,
            "from": t.source.value,
            "to": t.dest.value,
            "detail": t.detail,
        }
        for t in summary.transitions
    ]
    return d


def write_outputs(
    ctrl: Controller,
    summary: EpisodeSummary,
    out_dir: Path,
    name: str,
    *,
    png: bool = True,
    log_path: Path | None = None,
    disturbances: Sequence[DisturbanceSpan] = (),
) -> list[Path]:
    """The run log (unless it was streamed to ``log_path`` already), the summary JSON, the PNG
    (:func:`agpt.control.viz.plot_episode`, with ``disturbances`` marked)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    if log_path is None:
        from agpt.control.runlog_io import write_run_log

        log_path = write_run_log(ctrl, out_dir / name)
    paths.append(log_path)
    js = out_dir / f"{name}.summary.json"
    js.write_text(json.dumps(summary_dict(summary), indent=2, default=str))
    paths.append(js)
    if png:
        paths.append(
            plot_episode(ctrl, summary, out_dir / f"{name}.png", disturbances=disturbances)
        )
    return paths
