"""A built dataset as data: its three sets, their required columns, and loading one checked.

A dataset directory (every part a run log in the recorder's format, readable by
:func:`agpt.data.reader.read_log`)::

    out/episodes/        every tick of every episode (160 Hz), labelled, marks in meta.json
    out/initial_grasp/   points of the 'grasp' segments (contact .. stable minimal-force hold)
    out/stability/       points of 'grasp' (1), 'hold' (1 / 0) and 'drop' (0) segments
    out/adaptation/      points of the 'adapt' segments (disturbance .. end + settle)
    out/dataset_card.json, out/dataset_card.md

Building one (from demonstration logs or the simulated protocol) is :mod:`agpt.demo.datasets`;
this module reads one, and imports neither the demonstrators nor the simulator.
"""

from __future__ import annotations

import os
from pathlib import Path

from agpt.data.reader import LogSchemaError, RunLog, read_log

SETS = ("initial_grasp", "stability", "adaptation")
#: Everything a build writes in its output directory.
ALL_PARTS = (*SETS, "episodes", "dataset_card.json", "dataset_card.md")
#: Columns a set must have beyond the base log columns.
SET_REQUIRED = {
    "initial_grasp": ("label.target_opening", "label.segment"),
    "stability": ("label.stable", "label.segment"),
    "adaptation": ("label.dtheta", "label.segment"),
}


class DatasetError(ValueError):
    """Bad dataset input: wrong objects, wrong schema, a set that is not what it claims."""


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
