"""A stability estimator from a table: real-data fit with model selection (small subsample),
C++ parity of its file, bad tables refused naming the column, the agpt-train stability command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sklearn")

from agpt.core import load_stability
from agpt.learning.stability import SelectGrid, StabilityEstimator
from agpt.learning.table import TableError, load_table, main
from tests.core.helpers import assert_rel_close

SAMPLE = Path(__file__).resolve().parents[1] / "golden" / "bts3v2_sample.csv"


def _write(path: Path, header: list[str], rows: list[list[object]]) -> Path:
    path.write_text(
        "\n".join([",".join(header)] + [",".join(str(v) for v in r) for r in rows]) + "\n"
    )
    return path


def _synthetic(path: Path, n: int = 120, groups: int = 6, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        slipped = int(rng.uniform() < 0.5)
        x = rng.normal(size=4) * (2.0 if slipped else 1.0) + (0.0 if slipped else 1.5)
        rows.append([f"obj{i % groups}", slipped, *np.round(x * 100 + 1000, 2)])
    return _write(path, ["object", "slipped", "s_1", "s_2", "s_3", "s_4"], rows)


def test_real_data_subsample_selects_by_grouped_cv_and_core_agrees(tmp_path: Path) -> None:
    # 8 real objects, 40 grasps each (tests/golden/README.md): small enough for CI.
    table = load_table(SAMPLE, "slipped", "object", "_biotac_", stable_value="0")
    assert table.X.shape == (320, 72) and set(table.y.tolist()) == {0, 1}
    assert len(set(table.groups.tolist())) == 8
    X, y, g = table.X, table.y, table.groups
    grid = SelectGrid(
        compressions=("none", "quantile", "woe"),
        projections=(("pls", 4), ("pca", 4)),
        screen=((1, 1.0, "full"),),
        top_transforms=2,
        n_components=(1, 2),
        reg_covar=(0.1, 1.0),
        covariance_types=("full",),
    )
    est = StabilityEstimator(
        mode="auto",
        select=True,
        select_folds=4,
        select_grid=grid,
        select_seconds=1e9,
        select_quantiles=20,
        init_params="k-means++",
    ).fit(X, y, groups=g)
    sel = est.selection_
    assert sel["grouped"] and sel["folds"] == 4
    assert len(sel["tried"]) == 6 + 2 * 4 - 2  # screen 3 x 2 transforms, then 2 x 4 mixtures
    # The members are candidates the grouped CV scored (stacked, averaged or the single best,
    # as the cross-validated combining chose); the two best-screened transforms got the grid.
    labels = {t["label"] for t in sel["tried"]}
    assert {m["label"] for m in sel["members"]} <= labels
    assert len(sel["top_transforms"]) == 2
    assert sel["combine"] in ("stack", "best", "average") and len(sel["combine_cv_auc"]) == 6
    if sel["combine"] == "stack":  # fitted on those out-of-fold scores (the average is not)
        assert sel["cv_auc"] >= sel["best_single_cv_auc"] - 0.01
    path = est.save(tmp_path / "real.safetensors", features=table.features)
    core = load_stability(path)
    assert core.metadata["agpt.format_version"] == "4"  # a stacked, calibrated ensemble
    assert core.features == table.features
    assert core.native.n_members == len(est.members_)
    assert_rel_close(core.score_batch(np.ascontiguousarray(table.X)), est.score(table.X), 1e-9)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda h, r: (["obj", *h[1:]], r), "group column 'object' not found"),
        (lambda h, r: ([h[0], "label", *h[2:]], r), "label column 'slipped' not found"),
        (lambda h, r: (h, [[x[0], 1, *x[2:]] for x in r]), "label column 'slipped' holds only"),
        (lambda h, r: (h, [[x[0], 2 + i % 3, *x[2:]] for i, x in enumerate(r)]), "3 values"),
        (lambda h, r: (h, [["same", *x[1:]] for x in r]), "group column 'object' holds 1"),
        (lambda h, r: (h, [*r[:5], [*r[5][:3], "nan", *r[5][4:]], *r[6:]]), "'s_2', data row 6"),
        (lambda h, r: (h, [*r[:2], [*r[2][:5], "", *r[2][6:]], *r[3:]]), "'s_4', data row 3"),
        (lambda h, r: (h, [*r[:2], [*r[2][:4], "x1", *r[2][5:]], *r[3:]]), "'s_3', data row 3"),
    ],
)
def test_bad_tables_name_the_column(tmp_path: Path, edit, pattern: str) -> None:
    src = _synthetic(tmp_path / "t.csv", n=20)
    lines = [ln.split(",") for ln in src.read_text().splitlines()]
    header, rows = edit(lines[0], lines[1:])
    bad = _write(tmp_path / "bad.csv", header, rows)
    with pytest.raises(TableError, match=pattern):
        load_table(bad, "slipped", "object", r"^s_", stable_value="0")


def test_features_and_labels_are_checked(tmp_path: Path) -> None:
    src = _synthetic(tmp_path / "t.csv", n=20)
    with pytest.raises(TableError, match="no column matches --features"):
        load_table(src, "slipped", "object", "^nothing")
    with pytest.raises(TableError, match="never equals --stable-value '5'"):
        load_table(src, "slipped", "object", "^s_", stable_value="5")
    with pytest.raises(TableError, match=r"missing\.csv: cannot read"):
        load_table(tmp_path / "missing.csv", "slipped", "object", "^s_")
    t = load_table(src, "slipped", "object", "s_|slipped|object", stable_value="0")
    assert t.features == ["s_1", "s_2", "s_3", "s_4"]  # the label and group never count


def test_command_writes_model_and_report(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    src = _synthetic(tmp_path / "t.csv")
    out, rep = tmp_path / "m.safetensors", tmp_path / "rep"
    args = ["--csv", str(src), "--label-column", "slipped", "--stable-value", "0"]
    args += ["--group-column", "object", "--features", "^s_", "--out", str(out)]
    args += ["--report", str(rep), "--folds", "3", "--no-select"]
    assert main(args) == 0
    for name in ("report.md", "report.json", "report_roc.png", "report_per_object.png"):
        assert (rep / name).is_file(), name
    md = (rep / "report.md").read_text()
    for section in ("## ROC AUC, leave-objects-out", "## Threshold", "ROC AUC per held-out"):
        assert section in md
    js = json.loads((rep / "report.json").read_text())
    assert set(js["methods"]) == {"GMM estimator", "random forest"}
    assert len(js["methods"]["GMM estimator"]["fold_auc"]) == 3
    core = load_stability(out)
    assert core.features == ["s_1", "s_2", "s_3", "s_4"]
    assert core.metrics["leave_objects_out_auc"] == js["methods"]["GMM estimator"]["auc"]
    # Errors are one line naming the column, exit code 2.
    assert main([*args[:6], "--group-column", "nope", *args[8:]]) == 2
    assert "group column 'nope' not found" in capsys.readouterr().err


def test_train_entry_point_dispatches(tmp_path: Path) -> None:
    from agpt.cli.train import main as train_main

    src = _synthetic(tmp_path / "t.csv")
    args = ["stability", "--csv", str(src), "--label-column", "slipped", "--group-column"]
    args += ["object", "--features", "^s_", "--out", str(tmp_path / "m.safetensors")]
    args += ["--report", str(tmp_path / "r"), "--folds", "2", "--no-select"]
    assert train_main(args) == 0
    assert (tmp_path / "m.safetensors").is_file()
