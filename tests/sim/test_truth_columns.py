"""The ``sim.*`` truth columns: what SimTruth.as_columns() gives is what the run-log schema
declares, and logs written before a column was added still read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agpt.data.reader import read_log
from agpt.data.recorder import RunRecorder, sim_row
from agpt.data.schema import SIM_COLUMNS, Schema, make_schema
from agpt.sim.catalog import find_object
from agpt.sim.world import SimWorld


def test_on_table_is_a_truth_column() -> None:
    w = SimWorld(find_object("test", "ink"), seed=0)
    w.connect()
    w.run_for(0.2)  # the object has settled on the table
    cols = w.truth().as_columns()
    assert cols["sim.on_table"] == 1.0
    assert bool(cols["sim.on_table"]) is w.truth().on_table


def test_every_truth_column_is_declared() -> None:
    w = SimWorld(find_object("test", "ink"), seed=0)
    declared = {c.name for c in SIM_COLUMNS}
    assert set(sim_row(w.truth())) == declared


def _row(k: int) -> dict[str, object]:
    return {
        "timestamp": k / 160.0,
        "observation.tactile": np.zeros(32, np.uint16),
        "observation.opening": 500,
        "observation.force": 0,
        "observation.force_n": 0.0,
        "observation.pose": np.zeros(7),
        "action.opening": 500,
        "action.speed": 100,
        "action.force": 100,
        "action.sent": False,
        "phase": "hold",
    }


def test_log_without_on_table_still_reads(tmp_path: Path) -> None:
    # A log from before sim.on_table existed: the same schema version, one sim column fewer.
    old = Schema(tuple(c for c in make_schema(sim=True).columns if c.name != "sim.on_table"))
    with RunRecorder(tmp_path / "old", schema=old, source="sim") as rec:
        rec.begin_episode()
        for k in range(3):
            rec.append({**_row(k), "sim.dropped": 0.0})
    log = read_log(tmp_path / "old")
    assert log.table.num_rows == 3
    assert "sim.on_table" not in log.table.column_names
    assert "sim.dropped" in log.table.column_names


def test_a_simulator_instability_is_latched_in_the_truth() -> None:
    """MuJoCo resets its state when the physics blows up; the truth says so from then on."""
    w = SimWorld(find_object("test", "ink"), seed=0)
    w.connect()
    w.run_for(0.1)
    assert not w.truth().unstable and w.truth().as_columns()["sim.unstable"] == 0.0
    w.data.qvel[-1] = np.inf  # what a wedged, exploding contact does
    w.run_for(0.05)
    tr = w.truth()
    assert tr.unstable and tr.unstable_t_s is not None and 0.1 <= tr.unstable_t_s <= 0.16
    assert tr.as_columns()["sim.unstable"] == 1.0
    w.run_for(0.05)
    assert w.truth().unstable_t_s == tr.unstable_t_s  # latched at the first time
