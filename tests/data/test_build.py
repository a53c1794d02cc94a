"""agpt-dataset build: sets from scripted-trial run logs equal tools/make_datasets.py's, row for
row; labels never read simulator truth; bad logs are refused before anything is written."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

pytest.importorskip("mujoco")

from agpt.cli.dataset import main as dataset_main
from agpt.data.reader import read_log
from agpt.data.recorder import RunRecorder
from agpt.demo.datasets import SETS, DatasetConfig, make_protocol
from agpt.demo.trial import record_trial, run_trial
from agpt.sim.catalog import load_builtin_objects

ROOT = Path(__file__).resolve().parents[2]
TRIALS, SEED = 10, 5
PARTS = (*SETS, "episodes")


def same_tables(a: pa.Table, b: pa.Table, columns: list[str] | None = None) -> list[str]:
    """Names of the columns that differ (NaN equals NaN); [] if the tables are equal."""
    names = columns or a.column_names
    if columns is None and (a.schema.remove_metadata() != b.schema.remove_metadata()):
        return ["<schema>"]
    if a.num_rows != b.num_rows:
        return ["<rows>"]
    bad = []
    for name in names:
        x, y = a.column(name).combine_chunks(), b.column(name).combine_chunks()
        if pa.types.is_floating(x.type):
            eq = np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True)
        else:
            eq = x.equals(y)
        if not eq:
            bad.append(name)
    return bad


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("build")
    # tools/make_datasets.py as a user runs it ...
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "make_datasets.py"), "--out", str(root / "made"),
         "--trials", str(TRIALS), "--seed", str(SEED), "--workers", "2", "--quiet"],
        capture_output=True, text=True, timeout=600, cwd=root,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    # ... and the same trials (same seeds) played again, each recorded as its own run log.
    logs = root / "logs"
    for spec in make_protocol(
        DatasetConfig(n_trials=TRIALS, seed=SEED), load_builtin_objects("train")
    ):
        record_trial(run_trial(spec), logs / f"trial-{spec.trial_index:05d}")
    assert dataset_main(["build", "--logs", str(logs), "--out", str(root / "built")]) == 0
    return {"root": root, "made": root / "made", "logs": logs, "built": root / "built"}


def test_sets_from_trial_logs_equal_make_datasets_row_for_row(made: dict[str, Path]) -> None:
    for name in PARTS:
        a, b = read_log(made["made"] / name).table, read_log(made["built"] / name).table
        assert a.num_rows > 0, name
        assert same_tables(a, b) == [], name
    ca = json.loads((made["made"] / "dataset_card.json").read_text())
    cb = json.loads((made["built"] / "dataset_card.json").read_text())
    for key in (
        "counts",
        "label_balance",
        "episode_outcomes",
        "per_object",
        "deviation_from_paper",
    ):
        if key == "per_object":  # the simulated card also counts trials per object
            ca[key] = {o: {k: v for k, v in r.items() if k != "trials"} for o, r in ca[key].items()}
        assert ca[key] == cb[key], key
    assert ca["protocol"]["n_trials"] == TRIALS and "inputs" in cb
    assert len(cb["inputs"]) == TRIALS
    # make_datasets' own episodes/ are a run log with the marks too: the same sets again.
    again = made["root"] / "again"
    assert (
        dataset_main(["build", "--logs", str(made["made"] / "episodes"), "--out", str(again)]) == 0
    )
    for name in SETS:
        assert same_tables(read_log(made["made"] / name).table, read_log(again / name).table) == []


def _rewrite(src: Path, dst: Path, change: Any) -> None:
    """A copy of the log ``src`` at ``dst`` with ``change(table) -> table`` applied to its rows."""
    meta = json.loads((src / "meta.json").read_text())
    table = change(read_log(src).table)
    dst.mkdir(parents=True)
    (dst / "meta.json").write_text(json.dumps(meta))
    pq.write_table(table, dst / "data.parquet")


def test_labels_never_read_simulator_truth(made: dict[str, Path], tmp_path: Path) -> None:
    """Truth reaches a simulated trial's labels only through its marks: with every ``sim.*``
    column replaced by noise, the builder labels every tick the same."""
    rng = np.random.default_rng(0)

    def scramble(t: pa.Table) -> pa.Table:
        for i, name in enumerate(t.column_names):
            if name.startswith("sim."):
                noise = rng.uniform(-50, 50, t.num_rows).astype(np.float32)
                t = t.set_column(i, name, pa.array(noise))
        return t

    logs = tmp_path / "logs"
    for src in sorted(made["logs"].iterdir()):
        _rewrite(src, logs / src.name, scramble)
    assert dataset_main(["build", "--logs", str(logs), "--out", str(tmp_path / "ds")]) == 0
    labels = ["label.segment", "label.stable", "label.target_opening", "label.dtheta"]
    labels.append("label.dforce_n")
    for name in PARTS:
        a, b = read_log(made["built"] / name).table, read_log(tmp_path / "ds" / name).table
        assert same_tables(a, b, labels) == [], name
        assert same_tables(a, b, ["sim.slip_velocity_mm_s"]) != []  # the truth did change


def _check_nothing_written(out: Path) -> None:
    if out.exists():
        assert sorted(p.name for p in out.iterdir()) == []


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        ("missing_column", r"missing column 'observation\.force_n'"),
        ("schema_version", r"schema version 2, expected 1"),
        ("no_marks", r"no marks in its 1 episode\(s\)"),
        ("two_stable", r"episode 0: 2 'stable' marks"),
        ("no_max_force", r"no info\.max_force_n"),
    ],
)
def test_bad_logs_are_refused_naming_the_log(
    made: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    damage: str,
    expected: str,
) -> None:
    good = made["logs"] / "trial-00001"  # an expert trial (0 is careless)
    bad = tmp_path / "logs" / "bad-log"
    if damage == "missing_column":
        _rewrite(good, bad, lambda t: t.drop_columns(["observation.force_n"]))
    else:
        shutil.copytree(good, bad)
        meta = json.loads((bad / "meta.json").read_text())
        if damage == "schema_version":
            meta["schema_version"] = 2
        elif damage == "no_marks":
            meta["episodes"][0].pop("marks")
        elif damage == "two_stable":
            stable = next(m for m in meta["episodes"][0]["marks"] if m["kind"] == "stable")
            meta["episodes"][0]["marks"].append({**stable, "frame": stable["frame"] + 1})
        elif damage == "no_max_force":
            meta["info"].pop("max_force_n")
            meta["episodes"][0].pop("max_force_n")
        (bad / "meta.json").write_text(json.dumps(meta))
    out = tmp_path / "out"
    # The good log first: the bad one is found before anything is written.
    rc = dataset_main(["build", "--logs", str(good), str(bad), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert str(bad) in err, err
    assert re.search(expected, err), err
    _check_nothing_written(out)


def test_an_existing_output_is_kept_without_overwrite(
    made: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    log = made["logs"] / "trial-00003"
    assert dataset_main(["build", "--logs", str(log), "--out", str(out)]) == 0
    before = (out / "dataset_card.json").read_text()
    assert dataset_main(["build", "--logs", str(log), "--out", str(out)]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert (out / "dataset_card.json").read_text() == before
    assert dataset_main(["build", "--logs", str(log), "--out", str(out), "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*SETS, "episodes", "dataset_card.json", "dataset_card.md"]
    )  # no staging directory left behind


def test_too_small_sets_are_reported(made: dict[str, Path]) -> None:
    card = json.loads((made["built"] / "dataset_card.json").read_text())
    small = {(w["set"], w["what"]) for w in card["too_small"]}
    assert ("stability", "unstable rows (drops: x)") in small  # 10 trials: 2 careless
    md = (made["built"] / "dataset_card.md").read_text()
    assert "**Too small to train**" in md and "| object | episodes |" in md


def test_marks_of_a_log_that_never_closed(tmp_path: Path, made: dict[str, Path]) -> None:
    """A recording killed before meta.json got its episode entries: the marks sidecar (as
    agpt-teleop writes it) still labels it."""
    src = read_log(made["logs"] / "trial-00002")
    marks = src.meta["episodes"][0]["marks"]
    path = tmp_path / "killed"
    rec = RunRecorder(
        path, sim=True, extra_columns=(), info={"max_force_n": 20.0}, compact_on_close=False
    )
    rec.write_rows(src.table.select(rec.schema.names))  # left open, as after kill -9
    (path / "marks.jsonl").write_text(
        json.dumps({"episode_index": 0, "marks": marks[:1]})
        + "\n"
        + json.dumps({"episode_index": 0, "marks": marks})
        + "\n"
        + '{"episode_index": 0, "marks": [{"ki'  # cut short by the kill
    )
    out = tmp_path / "ds"
    try:
        assert dataset_main(["build", "--logs", str(path), "--out", str(out)]) == 0
    finally:
        rec.close()
    card = json.loads((out / "dataset_card.json").read_text())
    assert card["inputs"][0]["complete"] is False
    ep = read_log(out / "episodes").meta["episodes"][0]
    assert ep["marks"] == marks
    ref = read_log(made["built"] / "episodes").episode(2)
    got = read_log(out / "episodes").table
    assert same_tables(ref, got, ["label.segment", "label.stable"]) == []


def test_the_output_inside_the_logs_is_not_an_input(made: dict[str, Path], tmp_path: Path) -> None:
    logs = tmp_path / "runs"
    for name in ("trial-00003", "trial-00004"):
        shutil.copytree(made["logs"] / name, logs / name)
    for _ in range(2):  # the second build finds the first one's logs under runs/ds: skipped
        assert (
            dataset_main(["build", "--logs", str(logs), "--out", str(logs / "ds"), "--overwrite"])
            == 0
        )
        card = json.loads((logs / "ds" / "dataset_card.json").read_text())
        assert [Path(i["log"]).name for i in card["inputs"]] == ["trial-00003", "trial-00004"]
