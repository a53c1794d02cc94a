"""LeRobot v3.0 datasets: the export follows LeRobot's layout (a sample written by its own
writer, lerobot_v30_sample/, is the reference), LeRobot's reader opens it, logs -> export ->
build gives the sets of logs -> build row for row, and bad datasets are refused with one line
naming file and field, nothing written."""

from __future__ import annotations

import importlib.machinery
import json
import shutil
import subprocess
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

pytest.importorskip("mujoco")

from agpt.cli.dataset import main as dataset_main
from agpt.data.lerobot import CALIBRATION_TICKS, read_lerobot
from agpt.data.reader import read_log
from agpt.demo.datasets import SETS, DatasetConfig, make_protocol
from agpt.demo.trial import record_trial, run_trial
from agpt.hardware.tactile import Calibration
from agpt.sim.catalog import load_builtin_objects

ROOT = Path(__file__).resolve().parents[2]
#: LeRobot's own writer's output (lerobot-dataset 0.4.4, its README says how): the reference.
SAMPLE = Path(__file__).parent / "lerobot_v30_sample"
TRIALS, SEED = 6, 5  # trial 0 is a careless one that drops: every segment kind occurs
PARTS = (*SETS, "episodes")
DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"


def differing(a: pa.Table, b: pa.Table, *, nullable: bool = True) -> list[str]:
    """Names of the columns that differ (NaN equals NaN); [] if the tables are equal.
    ``nullable=False``: the columns' names and types only (a build, and so an export, declares
    a caller's columns nullable)."""
    if not nullable:
        if [(f.name, f.type) for f in a.schema] != [(f.name, f.type) for f in b.schema]:
            return ["<schema>"]
    elif a.schema.remove_metadata() != b.schema.remove_metadata():
        return ["<schema>"]
    if a.num_rows != b.num_rows:
        return ["<rows>"]
    bad = []
    for name in a.column_names:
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
    root = tmp_path_factory.mktemp("lerobot")
    logs = root / "logs"
    for spec in make_protocol(
        DatasetConfig(n_trials=TRIALS, seed=SEED), load_builtin_objects("train")
    ):
        record_trial(run_trial(spec), logs / f"trial-{spec.trial_index:05d}")
    args = ["--quiet"]
    assert (
        dataset_main(["build", "--logs", str(logs), "--out", str(root / "from_logs"), *args]) == 0
    )
    assert dataset_main(["export", "--format", "lerobot", "--logs", str(logs), "--out",
                         str(root / "export"), *args]) == 0  # fmt: skip
    assert dataset_main(["build", "--logs", str(root / "export"), "--out",
                         str(root / "from_export"), *args]) == 0  # fmt: skip
    return {"root": root, "logs": logs, "export": root / "export"}


def _info(root: Path) -> dict[str, Any]:
    return json.loads((root / "meta" / "info.json").read_text())


def test_logs_export_build_gives_the_sets_of_logs_build_row_for_row(made: dict[str, Path]) -> None:
    root = made["root"]
    for name in PARTS:
        a = read_log(root / "from_logs" / name).table
        b = read_log(root / "from_export" / name).table
        assert a.num_rows > 0, name
        assert differing(a, b) == [], name
    ca = json.loads((root / "from_logs" / "dataset_card.json").read_text())
    cb = json.loads((root / "from_export" / "dataset_card.json").read_text())
    for key in ("counts", "label_balance", "episode_outcomes", "per_object", "too_small"):
        assert ca[key] == cb[key], key
    assert set(ca["episode_outcomes"]) >= {"grasp", "drop"}


def test_export_follows_lerobots_own_layout(made: dict[str, Path]) -> None:
    ex, ref = made["export"], SAMPLE
    files = sorted(str(p.relative_to(ex)) for p in ex.rglob("*") if p.is_file())
    want = sorted(str(p.relative_to(ref)) for p in ref.rglob("*") if p.is_file())
    assert files == [f for f in want if f != "README.md"]
    info, ref_info = _info(ex), _info(ref)
    assert list(info)[: len(ref_info)] == list(ref_info)  # LeRobot's keys, in its order
    assert info["codebase_version"] == "v3.0" and info["fps"] == 160
    for key in ("chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "data_path"):
        assert info[key] == ref_info[key], key
    assert info["robot_type"] == "eg2-sim" and info["video_path"] is None
    assert info["total_episodes"] == TRIALS and info["splits"] == {"train": f"0:{TRIALS}"}
    feats = info["features"]
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert feats[name] == ref_info["features"][name], name
    assert list(feats)[-5:] == list(ref_info["features"])[-5:]
    assert feats["observation.tactile"] == {
        "dtype": "float32",
        "shape": [2, 4, 4],
        "names": ["pad", "row", "column"],
    }
    assert feats["observation.state"]["names"] == ["opening", "force", "arm_z_m"]
    assert feats["action"] == ref_info["features"]["action"]
    for kind in ("contact", "stable", "lifted", "disturb_start", "slipped", "unstable"):
        assert feats[f"mark.{kind}"]["dtype"] == "bool"
    agpt = info["agpt"]
    assert agpt["grippers"]["eg2-sim"]["max_force_n"] == 20.0
    assert agpt["pad"]["rows"] == 4 and len(agpt["calibration"]["episodes"]) == TRIALS
    # The data file: LeRobot's three as its writer types them, LeRobot's fields last.
    data = pq.read_table(ex / DATA_FILE)
    ref_data = pq.read_table(ref / DATA_FILE)
    assert data.column_names == list(feats)
    for name in ("observation.state", "observation.tactile", "action", "timestamp", "index"):
        t, r = data.schema.field(name).type, ref_data.schema.field(name).type
        if name == "observation.state":  # 3 here (the arm height), 2 in the sample
            assert pa.types.is_fixed_size_list(t) and t.value_type == r.value_type
        else:
            assert t == r, name
    assert b"huggingface" in (data.schema.metadata or {})
    eps = pq.read_table(ex / EPISODES_FILE)
    ref_eps = pq.read_table(ref / EPISODES_FILE)
    plain = [c for c in ref_eps.column_names if not c.startswith("stats/")]
    assert [c for c in eps.column_names if c in plain] == plain
    for c in plain:
        assert eps.schema.field(c).type == ref_eps.schema.field(c).type, c
    stats, ref_stats = (json.loads((d / "meta" / "stats.json").read_text()) for d in (ex, ref))
    for name in ref_stats:
        assert set(stats[name]) == set(ref_stats[name]), name
        assert f"stats/{name}/mean" in eps.column_names
        for stat in ("min", "max", "mean", "std", "q50"):  # per last axis, as LeRobot's
            assert len(stats[name][stat]) == len(ref_stats[name][stat]) + (
                name == "observation.state"
            ), (name, stat)
    assert stats["index"]["count"] == [info["total_frames"]]
    tasks = pq.read_table(ex / "meta" / "tasks.parquet")
    assert tasks.schema.names == pq.read_table(ref / "meta" / "tasks.parquet").schema.names


def test_export_frames_are_the_log_s(made: dict[str, Path]) -> None:
    """Episode 2's rows against its run log: the raw and calibrated taxels, the state, the
    marks as columns, the labels the build gives, the task string."""
    ex = made["export"]
    data = pq.read_table(ex / DATA_FILE)
    log_path = sorted(made["logs"].iterdir())[2]
    log = read_log(log_path)
    ep_meta = log.meta["episodes"][0]
    rows = data.filter(pc.equal(data.column("episode_index"), 2))
    n = log.table.num_rows
    assert rows.num_rows == n
    counts = np.asarray(log.table.column("observation.tactile").to_pylist(), dtype=np.float64)
    raw = np.asarray(rows.column("observation.tactile_counts").to_pylist()).reshape(n, 32)
    assert np.array_equal(raw, counts)
    cal = Calibration.fit(counts[:CALIBRATION_TICKS], min_frames=CALIBRATION_TICKS)
    tactile = np.asarray(rows.column("observation.tactile").to_pylist()).reshape(n, 32)
    assert np.allclose(tactile, cal.apply(counts), atol=1e-4)
    assert tactile.max() > 100 and tactile[:CALIBRATION_TICKS].max() < 50  # at rest, then loaded
    state = np.asarray(rows.column("observation.state").to_pylist())
    assert np.array_equal(state[:, 0], log.table.column("observation.opening").to_numpy())
    pose_z = np.asarray(log.table.column("observation.pose").to_pylist())[:, 2]
    assert np.allclose(state[:, 2], pose_z, atol=1e-6)
    for m in ep_meta["marks"]:
        assert rows.column(f"mark.{m['kind']}")[m["frame"]].as_py() is True, m
    n_marks = sum(int(np.sum(rows.column(c).to_numpy(zero_copy_only=False))) for c in
                  rows.column_names if c.startswith("mark.") and c != "mark.unstable")  # fmt: skip
    assert n_marks == len([m for m in ep_meta["marks"] if m["kind"] != "unstable"])
    built = read_log(made["root"] / "from_logs" / "episodes").table
    built = built.filter(pc.equal(built.column("episode_index"), 2))
    for label in ("label.segment", "label.stable", "label.target_opening"):
        assert rows.column(label).equals(built.column(label)), label
    assert set(rows.column("label.segment").to_pylist()) >= {"grasp", "adapt"}
    tasks = pq.read_table(ex / "meta" / "tasks.parquet")
    (task,) = {
        tasks.column("__index_level_0__")[int(i)].as_py()
        for i in rows.column("task_index").to_numpy()
    }
    assert task == f"hold the {ep_meta['object']} through a {ep_meta['disturbance']}"


def _lerobot_dataset_class(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Any:
    """LeRobot's reader, imported here. Its module imports torchvision at load time (for image
    transforms and video decoding, neither used by a dataset without video); where torchvision
    itself does not import (here: a CUDA build beside the CPU torch) an empty module stands in
    for it, in this test only. Skips, saying why, where the reader still cannot import."""
    for var, sub in (("HF_HOME", "hf"), ("HF_DATASETS_CACHE", "hf/datasets")):
        monkeypatch.setenv(var, str(tmp_path / sub))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    try:
        import torchvision  # noqa: F401
    except Exception:
        stand_in = types.ModuleType("torchvision")
        stand_in.__spec__ = importlib.machinery.ModuleSpec("torchvision", None)
        transforms = types.ModuleType("torchvision.transforms")
        stand_in.transforms = transforms  # type: ignore[attr-defined]
        monkeypatch.setitem(sys.modules, "torchvision", stand_in)
        monkeypatch.setitem(sys.modules, "torchvision.transforms", transforms)
    try:
        from ledataset.datasets.lerobot_dataset import LeRobotDataset
    except Exception as exc:
        pytest.skip(
            f"LeRobot's reader (lerobot-dataset 0.4.4, the dev extra and tools/bootstrap.sh "
            f"test) does not import here: {type(exc).__name__}: {exc}"
        )
    return LeRobotDataset


def test_lerobots_own_reader_opens_the_export(
    made: dict[str, Path], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    LeRobotDataset = _lerobot_dataset_class(monkeypatch, tmp_path)
    ex = tmp_path / "agpt_export"
    shutil.copytree(made["export"], ex)
    ds = LeRobotDataset("agpt/export", root=ex)
    logs = sorted(made["logs"].iterdir())
    tables = [read_log(p).table for p in logs]
    assert len(ds) == sum(t.num_rows for t in tables) and ds.num_episodes == TRIALS
    assert ds.fps == 160 and ds.meta.robot_type == "eg2-sim"
    # Episode 3, its 300th tick.
    k = 300
    first = sum(t.num_rows for t in tables[:3])
    item = ds[first + k]
    assert int(item["episode_index"]) == 3 and int(item["frame_index"]) == k
    assert tuple(item["observation.tactile"].shape) == (2, 4, 4)
    assert tuple(item["observation.state"].shape) == (3,)
    assert tuple(item["action"].shape) == (3,)
    assert tuple(item["observation.tactile_counts"].shape) == (2, 4, 4)
    counts = np.asarray(tables[3].column("observation.tactile").to_pylist(), dtype=np.float64)
    assert np.array_equal(item["observation.tactile_counts"].numpy().reshape(32), counts[k])
    cal = Calibration.fit(counts[:CALIBRATION_TICKS], min_frames=CALIBRATION_TICKS)
    got = item["observation.tactile"].numpy().reshape(32)
    assert got.max() > 50  # the object is held: the pads are loaded
    assert np.allclose(got, cal.apply(counts[k]), atol=1e-4)
    assert float(item["timestamp"]) == pytest.approx(
        tables[3].column("timestamp")[k].as_py(), abs=1e-5
    )
    obj = read_log(logs[3]).meta["object"]
    assert item["task"].startswith(f"hold the {obj}")
    assert ds.meta.stats["observation.tactile"]["mean"].shape == (4,)
    assert ds.meta.episodes[3]["agpt/object"] == obj


def _copy(made: dict[str, Path], tmp_path: Path) -> Path:
    ds = tmp_path / "ds"
    shutil.copytree(made["export"], ds)
    return ds


def _edit_info(ds: Path, change: Callable[[dict[str, Any]], None]) -> None:
    info = _info(ds)
    change(info)
    (ds / "meta" / "info.json").write_text(json.dumps(info))


def _edit_parquet(path: Path, change: Callable[[pa.Table], pa.Table]) -> None:
    t = pq.read_table(path)
    pq.write_table(change(t), path)


def _other_version(ds: Path) -> None:
    _edit_info(ds, lambda i: i.update(codebase_version="v2.1"))


def _missing_feature(ds: Path) -> None:
    _edit_info(ds, lambda i: i["features"].pop("action"))
    _edit_parquet(ds / DATA_FILE, lambda t: t.drop_columns(["action"]))


def _missing_column(ds: Path) -> None:
    _edit_parquet(ds / DATA_FILE, lambda t: t.drop_columns(["observation.tactile"]))


def _tactile_3x3(ds: Path) -> None:
    """A dataset from 3 x 3 pads: the features say so, the rows are so."""

    def cut(t: pa.Table) -> pa.Table:
        for name in ("observation.tactile", "observation.tactile_counts"):
            a = np.asarray(t.column(name).to_pylist())[:, :, :3, :3]
            i = t.schema.get_field_index(name)
            t = t.set_column(i, name, pa.array(a.tolist(), type=t.schema.field(name).type))
        return t

    def shape(i: dict[str, Any]) -> None:
        for name in ("observation.tactile", "observation.tactile_counts"):
            i["features"][name]["shape"] = [2, 3, 3]

    _edit_info(ds, shape)
    _edit_parquet(ds / DATA_FILE, cut)


def _tactile_rows_3x3(ds: Path) -> None:
    """info.json says 2 x 4 x 4, the rows are 2 x 3 x 3."""

    def cut(t: pa.Table) -> pa.Table:
        name = "observation.tactile_counts"
        a = np.asarray(t.column(name).to_pylist())[:, :, :3, :3]
        i = t.schema.get_field_index(name)
        return t.set_column(i, name, pa.array(a.tolist(), type=t.schema.field(name).type))

    _edit_parquet(ds / DATA_FILE, cut)


def _episodes_swapped_in_data(ds: Path) -> None:
    def swap(t: pa.Table) -> pa.Table:
        ep = t.column("episode_index").to_numpy()
        order = np.concatenate([np.flatnonzero(ep == 1), np.flatnonzero(ep == 0),
                                np.flatnonzero(ep > 1)])  # fmt: skip
        return t.take(pa.array(order))

    _edit_parquet(ds / DATA_FILE, swap)


def _episodes_swapped_in_meta(ds: Path) -> None:
    _edit_parquet(ds / EPISODES_FILE, lambda t: t.take(pa.array([1, 0, *range(2, t.num_rows)])))


@pytest.mark.parametrize(
    ("damage", "file", "field"),
    [
        (_other_version, "meta/info.json", r"codebase_version 'v2\.1', expected 'v3\.0'"),
        (_missing_feature, "meta/info.json", r"features: no 'action'"),
        (_missing_column, DATA_FILE, r"no column 'observation\.tactile' \(a feature"),
        (_tactile_3x3, "meta/info.json",
         r"features\.observation\.tactile\.shape \[2, 3, 3\], expected \[2, 4, 4\]"),
        (_tactile_rows_3x3, DATA_FILE,
         r"observation\.tactile_counts: dimension 1 has length 3, expected shape \[2, 4, 4\]"),
        (_episodes_swapped_in_data, DATA_FILE, r"episode_index: episode 0 at row \d+ follows "
         r"episode 1"),
        (_episodes_swapped_in_meta, EPISODES_FILE, r"episode_index: 1 in row 0, expected 0"),
    ],
)  # fmt: skip
def test_bad_lerobot_datasets_are_refused_naming_file_and_field(
    made: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    damage: Callable[[Path], None],
    file: str,
    field: str,
) -> None:
    import re

    ds = _copy(made, tmp_path)
    damage(ds)
    out = tmp_path / "out"
    capsys.readouterr()
    assert dataset_main(["build", "--logs", str(ds), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(ds / file) in err, err
    assert re.search(field, err), err
    assert not out.exists() or not any(out.iterdir())


def test_lerobot_sample_reads_and_is_refused_for_want_of_marks(tmp_path: Path) -> None:
    """A dataset written by LeRobot itself reads (its synthetic tactile frame i is all i), and
    the build refuses it in one line: nothing says where a grasp held."""
    log = read_lerobot(SAMPLE)
    assert (
        log.table.num_rows == 100
        and [e["task"] for e in log.meta["episodes"]] == ["hold the ink"] * 2
    )
    row = log.table.slice(57, 1).to_pylist()[0]
    assert row["episode_index"] == 1 and row["frame_index"] == 7
    assert row["observation.tactile"] == [7] * 32
    proc = subprocess.run(
        [sys.executable, "-m", "agpt.cli.dataset", "build", "--logs", str(SAMPLE),
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert str(SAMPLE) in line and "no marks in its 2 episode(s)" in line
    assert not (tmp_path / "out").exists()


def test_export_refuses_a_bad_log_and_writes_nothing(made: dict[str, Path], tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    shutil.copytree(made["logs"], logs)
    bad = sorted(logs.iterdir())[1]
    meta = json.loads((bad / "meta.json").read_text())
    meta["episodes"][0]["marks"].append({"kind": "stable", "frame": 5, "source": "key"})
    (bad / "meta.json").write_text(json.dumps(meta))
    out = tmp_path / "export"
    assert dataset_main(["export", "--logs", str(logs), "--out", str(out), "--quiet"]) == 2
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".export")]


@pytest.mark.slow
@pytest.mark.train
# Three episodes: some of agpt-train's held-out folds have one class (its figures say so).
@pytest.mark.filterwarnings("ignore::sklearn.exceptions.UndefinedMetricWarning")
# LeRobot's writer, on its statistics of the bool mark features.
@pytest.mark.filterwarnings("ignore:Converting input from bool:RuntimeWarning")
def test_a_dataset_written_by_lerobots_writer_builds_and_trains(
    made: dict[str, Path], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A set recorded elsewhere: three of the trials written by LeRobot's own writer
    (``LeRobotDataset.create``, ``add_frame``, ``save_episode``, ``finalize``) with LeRobot's
    three features, the marks as bool features and nothing else of agpt's; info.json given the
    force scale. It builds the sets the trials' logs build (the same points, the same labels but
    ``label.dforce_n``, which reads the grip in newtons: here force x max_force_n / 1000) and
    ``agpt-train`` trains the three models from them."""
    pytest.importorskip("torch")
    LeRobotDataset = _lerobot_dataset_class(monkeypatch, tmp_path)
    from agpt.cli.train import main as train_main

    picks = (0, 2, 5)  # the careless trial's drop, two held ones, three objects
    src = pq.read_table(made["export"] / DATA_FILE)
    tasks = pq.read_table(made["export"] / "meta" / "tasks.parquet")
    kinds = [c[len("mark.") :] for c in src.column_names if c.startswith("mark.")]
    features: dict[str, dict[str, Any]] = {
        "observation.state": {"dtype": "float32", "shape": (3,),
                              "names": ["opening", "force", "arm_z_m"]},
        "observation.tactile": {"dtype": "float32", "shape": (2, 4, 4),
                                "names": ["pad", "row", "column"]},
        "action": {"dtype": "float32", "shape": (3,), "names": ["opening", "speed", "force"]},
        **{f"mark.{k}": {"dtype": "bool", "shape": (1,), "names": None} for k in kinds},
    }  # fmt: skip
    root = tmp_path / "recorded_elsewhere"
    ds = LeRobotDataset.create(
        "lab/elsewhere", fps=160, features=features, root=root, robot_type="eg2",
        use_videos=False,
    )  # fmt: skip
    ep = src.column("episode_index").to_numpy()
    values = {
        k: np.asarray(src.column(k).to_pylist(), dtype=np.float32)
        for k in ("observation.state", "observation.tactile", "action")
    }
    marks = {k: src.column(f"mark.{k}").to_numpy(zero_copy_only=False) for k in kinds}
    task_of = tasks.column("__index_level_0__").to_pylist()
    task_index = src.column("task_index").to_numpy()
    for e in picks:
        for r in np.flatnonzero(ep == e):
            frame: dict[str, Any] = {k: v[r] for k, v in values.items()}
            frame.update({f"mark.{k}": np.array([bool(v[r])]) for k, v in marks.items()})
            frame["task"] = task_of[task_index[r]]
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    out = tmp_path / "sets"
    assert dataset_main(["build", "--logs", str(root), "--out", str(out), "--quiet"]) == 2
    _edit_info(root, lambda i: i.update(agpt={"max_force_n": 20.0}))  # the lab's force scale
    assert dataset_main(["build", "--logs", str(root), "--out", str(out), "--quiet"]) == 0
    logs = sorted(made["logs"].iterdir())
    ref = tmp_path / "ref"
    args = [str(logs[e]) for e in picks]
    assert dataset_main(["build", "--logs", *args, "--out", str(ref), "--quiet"]) == 0
    ca, cb = (json.loads((d / "dataset_card.json").read_text()) for d in (ref, out))
    for key in ("counts", "label_balance", "episode_outcomes", "per_object"):
        assert ca[key] == cb[key], key
    for name in SETS:
        a, b = read_log(ref / name).table, read_log(out / name).table
        for col in (
            "episode_index",
            "frame_index",
            "observation.opening",
            "action.opening",
            "label.segment",
            "label.stable",
            "label.target_opening",
            "label.dtheta",
        ):
            assert a.column(col).equals(b.column(col)), (name, col)  # fmt: skip
    models = tmp_path / "models"
    rc = train_main(["--data", str(out), "--out", str(models), "--report", str(tmp_path / "r"),
                     "--set", "val_objects=1", "--set", "grasp.epochs=3",
                     "--set", "adaptation.epochs=2"])  # fmt: skip
    assert rc == 0
    for name in ("initial_grasp", "stability", "adaptation"):
        assert (models / f"{name}.safetensors").stat().st_size > 0, name


def test_a_controller_run_exports_and_reads_back_exactly(tmp_path: Path) -> None:
    """agpt-controller's run log (no marks, its own core.* fsm.* timing.* columns, the force
    scale recorded): exported, every column of every row reads back as the log has it."""
    from agpt.cli.controller import main as controller_main

    runs = tmp_path / "runs"
    assert controller_main(["--duration", "1.5", "--out", str(runs), "--no-png"]) == 0
    (run,) = [p for p in runs.iterdir() if p.is_dir()]
    ex = tmp_path / "export"
    assert dataset_main(["export", "--logs", str(run), "--out", str(ex), "--quiet"]) == 0
    info = _info(ex)
    assert "core.score" in info["features"] and "fsm.state" in info["features"]
    assert info["robot_type"] == "eg2-sim" and info["agpt"]["max_force_n"] == 20.0
    log = read_log(run)
    back = read_lerobot(ex)
    assert back.table.column_names == log.table.column_names
    assert differing(log.table, back.table, nullable=False) == []
    (entry,) = back.meta["episodes"]
    assert entry["marks"] == [] and entry["max_force_n"] == 20.0
    assert entry["task"] == f"hold the {log.meta['object']}"
    # Built, it is refused as its log is: nothing says where a grasp held.
    assert dataset_main(["build", "--logs", str(ex), "--out", str(tmp_path / "o"), "--quiet"]) == 2


def test_export_replaces_only_a_lerobot_dataset(made: dict[str, Path], tmp_path: Path) -> None:
    log = sorted(made["logs"].iterdir())[3]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    args = ["export", "--logs", str(log), "--quiet", "--out"]
    assert dataset_main([*args, str(other), "--overwrite"]) == 2
    assert [p.name for p in other.iterdir()] == ["keep.txt"]
    ex = tmp_path / "ex"
    assert dataset_main([*args, str(ex)]) == 0
    assert dataset_main([*args, str(ex)]) == 2  # already there
    assert dataset_main(["export", "--logs", *map(str, sorted(made["logs"].iterdir())[:2]),
                         "--quiet", "--out", str(ex), "--overwrite"]) == 0  # fmt: skip
    assert _info(ex)["total_episodes"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ex", "notes"]


def test_span_marks_come_back_from_the_mark_columns_alone() -> None:
    """A LeRobot dataset without agpt's stored marks: the marks are rebuilt from the mark.*
    columns, a span kind (unstable, takeover) as one mark per run of ticks with its end."""
    from agpt.data.lerobot import _marks_of
    from agpt.demo.labels import marks_from_json

    n = 20
    takeover = np.zeros(n, dtype=bool)
    takeover[5:10] = True
    stable = np.zeros(n, dtype=bool)
    stable[3] = True
    data = pa.table({"mark.takeover": takeover, "mark.stable": stable})
    marks = _marks_of(data, 0, n, pa.table({"episode_index": [0]}), 0, "episode 0")
    assert marks is not None
    assert sorted(marks, key=lambda m: m["frame"]) == [
        {"kind": "stable", "frame": 3, "source": "key"},
        {"kind": "takeover", "frame": 5, "source": "key", "end_frame": 9},
    ]
    marks_from_json(marks)  # valid marks (a takeover needs its end)
