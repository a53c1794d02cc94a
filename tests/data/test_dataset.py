"""The dataset builder: a tiny build with all three sets and the card; bad input refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agpt.data.dataset import load_set
from agpt.data.reader import read_log
from agpt.demo.datasets import (
    SETS,
    DatasetConfig,
    DatasetError,
    build_datasets,
    check_no_test_objects,
    make_protocol,
)
from agpt.sim.catalog import load_builtin_objects

SAMPLE = Path(__file__).parent / "sample"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    out = tmp_path_factory.mktemp("ds")
    cfg = DatasetConfig(n_trials=6, seed=3, careless_share=0.34)
    card = build_datasets(out, cfg, workers=2)
    return out, card


def test_tiny_build_has_three_sets_and_card(tiny: tuple[Path, dict[str, object]]) -> None:
    out, card = tiny
    on_disk = json.loads((out / "dataset_card.json").read_text())
    assert on_disk["counts"] == card["counts"]
    md = (out / "dataset_card.md").read_text()
    assert "| initial_grasp |" in md and "Stability labels" in md
    counts = on_disk["counts"]
    for name in SETS:
        log = load_set(out, name)
        assert log.table.num_rows == counts[name] > 0, name
    # 4 expert trials x 10 points, 3 per grasp segment + 15 per drop segment, 14 per adaptation.
    assert counts["initial_grasp"] == 40 and counts["adaptation"] == 56
    stab = load_set(out, "stability").table.column("label.stable").to_numpy()
    assert set(np.unique(stab)) == {0, 1}
    assert on_disk["label_balance"]["stability"] == {
        "stable": int((stab == 1).sum()),
        "unstable": int((stab == 0).sum()),
    }
    assert sum(r["trials"] for r in on_disk["per_object"].values()) == 6
    assert on_disk["time"]["wall_s"] > 0
    # Set rows point back at the full-rate episodes.
    ep = read_log(out / "episodes")
    ig = load_set(out, "initial_grasp").table
    e0, f0 = ig.column("episode_index")[0].as_py(), ig.column("frame_index")[0].as_py()
    row = ep.episode(e0).filter(ep.episode(e0).column("frame_index").to_numpy() == f0)
    assert row.column("observation.opening").to_pylist() == [
        ig.column("observation.opening")[0].as_py()
    ]


def test_no_test_object_in_training_data(tiny: tuple[Path, dict[str, object]]) -> None:
    out, card = tiny
    test = set(load_builtin_objects("test"))
    train = set(load_builtin_objects("train"))
    assert not test & train
    ep = read_log(out / "episodes")
    objs = {e["object"] for e in ep.meta["episodes"]}
    assert objs <= train and not objs & test
    assert set(card["test_objects_excluded"]) == test  # type: ignore[arg-type]
    specs = make_protocol(DatasetConfig(), load_builtin_objects("train"))
    assert len(specs) == 1200 and not {s.object for s in specs} & test
    with pytest.raises(DatasetError, match="test objects in the training catalog"):
        check_no_test_objects(load_builtin_objects("test"), load_builtin_objects("test"))
    with pytest.raises(DatasetError, match="test objects in the training catalog"):
        build_datasets(out / "bad", DatasetConfig(n_trials=1, objects="test"))


def test_same_seed_same_protocol() -> None:
    objs = load_builtin_objects("train")
    assert make_protocol(DatasetConfig(seed=1), objs) == make_protocol(DatasetConfig(seed=1), objs)
    assert make_protocol(DatasetConfig(seed=1), objs) != make_protocol(DatasetConfig(seed=2), objs)


def test_wrong_schema_dataset_is_refused(
    tiny: tuple[Path, dict[str, object]], tmp_path: Path
) -> None:
    out, _ = tiny
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(out / "stability", bad / "stability")
    meta_path = bad / "stability" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["schema_version"] = 0
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"stability.*schema version 0, expected 1"):
        load_set(bad, "stability")
    # A set that claims to be another one.
    shutil.copytree(out / "adaptation", bad / "initial_grasp")
    meta_path = bad / "initial_grasp" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["info"]["dataset.set"] = "adaptation"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="says set 'adaptation', expected 'initial_grasp'"):
        load_set(bad, "initial_grasp")
    with pytest.raises(DatasetError, match="unknown set"):
        load_set(bad, "grasps")


def test_committed_sample_reads() -> None:
    for name in SETS:
        log = load_set(SAMPLE, name)
        assert log.table.num_rows > 0
    card = json.loads((SAMPLE / "dataset_card.json").read_text())
    assert card["protocol"]["n_trials"] == 6
    size = sum(f.stat().st_size for f in SAMPLE.rglob("*") if f.is_file())
    assert size < 1_000_000


def test_protocol_pool_ends_although_the_parent_keeps_sigterm() -> None:
    """The parent catches SIGTERM and carries on (a Ray driver or a rig does), and forked
    workers inherit that handler: the protocol's workers put SIGTERM back to the default, the
    pool returns the results in order and ends, and a consumer that stops early terminates it.
    (The suite once hung in the pool's join after its terminate; that race is not reproduced
    here, the workers' handler is what is checked.)"""
    code = (
        "import signal; signal.signal(signal.SIGTERM, lambda *a: None)\n"
        "from agpt.demo.datasets import ordered_pool_map\n"
        "print(list(ordered_pool_map(abs, [-3, -1, -2, -5, -4], 2)))\n"
        "print(set(ordered_pool_map(signal.getsignal, [signal.SIGTERM] * 4, 2)))\n"
        "g = ordered_pool_map(abs, list(range(-50, 0)), 2)\n"
        "print(next(g)); g.close(); print('closed')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:4] == [
        "[3, 1, 2, 5, 4]",
        "{<Handlers.SIG_DFL: 0>}",
        "50",
        "closed",
    ]
