"""The Table I runner and the command: a well-formed row on the shipped models (whatever they
are: no assertion on quality), custom catalogs, clear errors on bad ones."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from agpt.eval import cli
from agpt.eval.aggregate import aggregate_table1
from agpt.eval.controllers import CONTROLLERS
from agpt.eval.protocol import pour_spec, run_spec
from agpt.eval.suite import CASES, case_disturbance, limit_load_n, suite_spec
from agpt.eval.tune import check_training_only
from agpt.sim.catalog import load_builtin_objects

pytestmark = pytest.mark.sim

ROW_KEYS = {"held_mean_g", "held_sd_g", "drops", "crushes", "n", "errors", "mean_force_ratio"}


def test_table1_row_one_object_one_seed() -> None:
    obj = load_builtin_objects("test")["perfume"]  # 45 g of capacity: a short pour
    runs = [
        run_spec(pour_spec(obj, c, 0, rate_g_s=60.0, full_hold_s=0.3))
        for c in ("no_adapt", "grip_law")
    ]
    for r in runs:
        assert "error" not in r, r
        assert r["object"] == "perfume" and r["case"] == "pour"
        assert r["limit_g"] == pytest.approx(obj.holding_limit_g(20.0), abs=0.01)
        assert 0.0 <= r["held_g"] <= obj.full_mass_g + 1e-6
        assert r["held_any_g"] >= r["held_g"]
        assert isinstance(r["dropped"], bool) and isinstance(r["crushed"], bool)
        assert r["outcome"] in ("held", "dropped", "crushed", "not_grasped")
        assert r["sim_s"] > 0.0
    (row,) = aggregate_table1(runs, ["no_adapt", "grip_law"])
    assert row["object"] == "perfume"
    assert (row["paper_without_g"], row["paper_with_g"]) == (94.0, 133.0)
    for c in ("no_adapt", "grip_law"):
        assert set(row["controllers"][c]) >= ROW_KEYS
        assert row["controllers"][c]["n"] == 1
    assert "gain" in row and "gain_unbounded" in row


def test_expert_runs_the_same_protocol() -> None:
    obj = load_builtin_objects("test")["perfume"]
    r = run_spec(pour_spec(obj, "expert", 0, rate_g_s=60.0, full_hold_s=0.3))
    assert "error" not in r, r
    assert r["grasped"] and r["t_hold_s"] is not None


CUSTOM = """
[test_block]
shape = "box"
size_mm = [40.0, 50.0, 80.0]
mass_g = 60.0
capacity_g = 30.0
friction = 0.5
wall_stiffness_n_per_mm = 300.0
"""


def test_objects_file_with_a_custom_catalog(tmp_path: Path) -> None:
    cat = tmp_path / "objects.toml"
    cat.write_text(CUSTOM)
    out = tmp_path / "report"
    rc = cli.main(
        [
            "run",
            "--objects",
            str(cat),
            "--seeds",
            "1",
            "--suite-seeds",
            "1",
            "--cases",
            "pull_impulse_2w",
            "--controllers",
            "slip_servo,expert",
            "--pour-rate",
            "60",
            "--jobs",
            "1",
            "--quiet",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert {r["object"] for r in data["runs"]} == {"test_block"}
    assert {r["protocol"] for r in data["runs"]} == {"table1", "suite"}
    assert all("error" not in r for r in data["runs"]), data["runs"]
    assert data["table1"][0]["paper_with_g"] is None  # not a paper object
    md = (out / "report.md").read_text()
    assert "test_block" in md and "## Acceptance" in md


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            "[bad]\nshape = 'cylinder'\nsize_mm = [40.0, 80.0]\nmass_g = 50.0\ncapacity_g = 10.0\n"
            "friction = 9.0\nwall_stiffness_n_per_mm = 100.0\n",
            "friction",
        ),
        ("[broken\n", "not valid TOML"),
        ("", "no objects"),
    ],
)
def test_bad_catalog_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str
) -> None:
    cat = tmp_path / "bad.toml"
    cat.write_text(text)
    rc = cli.main(["run", "--objects", str(cat), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "agpt-eval: error: bad object catalog" in err
    assert str(cat) in err and needle in err
    assert not (tmp_path / "o").exists()


def test_missing_catalog_and_unknown_object(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["run", "--objects", str(tmp_path / "nope.toml"), "--quiet"]) == 2
    assert "cannot read object catalog" in capsys.readouterr().err
    assert cli.main(["run", "--object", "teapot", "--quiet"]) == 2
    assert "teapot" in capsys.readouterr().err


def test_suite_cases_are_scaled_and_flagged() -> None:
    objs = load_builtin_objects("test")
    for obj in objs.values():
        for case in CASES:
            spec = suite_spec(case, obj, "no_adapt", 0)
            _, peak = case_disturbance(case, obj)
            assert spec.below_limit == (peak <= limit_load_n(obj) + 1e-9)
            assert spec.window_s[1] > spec.window_s[0]
    # The tea can (mu 0.35, crush 1.15 N) cannot carry four times its weight on top.
    tea = objs["tea_can"]
    four = next(c for c in CASES if c.name == "pull_ramp_4w")
    assert not suite_spec(four, tea, "grip_law", 0).below_limit


def test_tuning_refuses_test_objects() -> None:
    with pytest.raises(ValueError, match="training objects only"):
        check_training_only(load_builtin_objects("test"))
    check_training_only(load_builtin_objects("train"))


def test_controllers_are_the_seven() -> None:
    assert CONTROLLERS == (
        "no_adapt",
        "grip_law",
        "he_agpt_paper",
        "learned_grip",
        "slip_servo",
        "expert",
        "truth_bound",
    )


def test_the_truth_bound_runs_the_expert_without_its_human_limits() -> None:
    from agpt.eval.controllers import TRUTH_BOUND

    obj = load_builtin_objects("test")["ink"]
    r = run_spec(pour_spec(obj, "truth_bound", 0, rate_g_s=60.0, full_hold_s=0.3))
    assert r["controller"] == "truth_bound" and r["outcome"] == "held"
    assert r["expert_delay_s"] == 0.0 and TRUTH_BOUND.margin == (1.1, 1.1)


def test_operator_config_changes_the_experts_operator() -> None:
    """tools/reaction_bound.py's lever: the truth bound with a reaction delay and a margin of
    its own. The delay is the one the run reports, and the held grip follows the margin."""
    obj = load_builtin_objects("test")["ink"]
    case = next(c for c in CASES if c.name == "pull_ramp_0.5w")
    base = suite_spec(case, obj, "truth_bound", 0)
    firm = dataclasses.replace(
        base, operator_config=(("reaction_delay_s", (0.05, 0.05)), ("margin", (2.0, 2.0)))
    )
    r0, r1 = run_spec(base), run_spec(firm)
    assert r0["expert_delay_s"] == 0.0 and r1["expert_delay_s"] == 0.05
    assert r1["mean_force_ratio"] > 1.5 * r0["mean_force_ratio"]
    with pytest.raises(TypeError, match="no_such_field"):
        run_spec(dataclasses.replace(base, operator_config=(("no_such_field", 1.0),)))


def test_set_changes_he_agpt_config_only_and_is_validated() -> None:
    from agpt.eval.slip_servo import SlipServoParams

    changes = cli.parse_overrides(["lift_probe_rate=1.5", "on_fault=open", "adapt=false"])
    assert changes == (("lift_probe_rate", 1.5), ("on_fault", "open"), ("adapt", False))
    objects = {"ink": load_builtin_objects("test")["ink"]}
    specs = cli.build_plan(
        objects,
        controllers=["grip_law", "no_adapt"],
        seeds=1,
        suite_seeds=0,
        cases=None,
        pour_rate_g_s=25.0,
        models_dir="",
        servo=SlipServoParams(),
        law_config=changes[:1],
    )
    by = {s.controller: s for s in specs}
    assert by["grip_law"].law_config == (("lift_probe_rate", 1.5),)
    assert by["no_adapt"].law_config == ()  # a baseline keeps its definition
    for bad, says in (
        ("no_such_field=1", "unknown field 'controller.no_such_field'"),
        ("lift_probe_rate=fast", "expected a number"),
        ("lift_probe_rate=-1", "outside the allowed range"),
        ("lift_probe_rate", "expected NAME=VALUE"),
    ):
        with pytest.raises(cli.EvalError, match=says):
            cli.parse_overrides([bad])


def test_a_set_field_reaches_the_he_agpt_controller() -> None:
    obj = load_builtin_objects("test")["perfume"]
    spec = pour_spec(obj, "grip_law", 0, rate_g_s=60.0, full_hold_s=0.3)
    plain = run_spec(spec)
    probed = run_spec(
        dataclasses.replace(spec, law_config=(("lift_probe_rate", 1.5), ("probe_margin", 0.3)))
    )
    assert plain["outcome"] == probed["outcome"] == "held"
    # The probe brings the first hold down from the touch plus the lift's boost.
    assert probed["initial_force_ratio"] < plain["initial_force_ratio"]
