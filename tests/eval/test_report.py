"""The report writer: Markdown, JSON and PNG from a small synthetic result set."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agpt.eval import cli
from agpt.eval.report import build_report_data, write_report


def _run(controller: str, obj: str, held: float, **kw: Any) -> dict[str, Any]:
    r = {
        "key": f"table1/pour/{controller}/{obj}/0",
        "protocol": "table1",
        "case": "pour",
        "controller": controller,
        "object": obj,
        "seed": 0,
        "limit_g": 240.0,
        "held_g": held,
        "held_any_g": held,
        "dropped": held < 240.0,
        "crushed": False,
        "grasped": True,
        "full": held >= 240.0,
        "mean_force_ratio": 2.0,
        "mean_force_n": 3.0,
        "sim_s": 10.0,
        "outcome": "held",
    }
    r.update(kw)
    return r


def _suite(
    controller: str, case: str, success: bool, ratio: float, below: bool = True
) -> dict[str, Any]:
    return {
        "key": f"suite/{case}/{controller}/wine_bottle/0",
        "protocol": "suite",
        "case": case,
        "controller": controller,
        "object": "wine_bottle",
        "seed": 0,
        "success": success,
        "dropped": not success,
        "crushed": False,
        "grasped": True,
        "below_limit": below,
        "slip_mm": 0.1,
        "mean_force_ratio": ratio,
        "peak_force_ratio": ratio * 1.2,
        "reaction_s": 0.05 if controller != "no_adapt" else None,
        "sim_s": 5.0,
    }


def _meta(placeholder: bool) -> dict[str, Any]:
    return {
        "command": "agpt-eval run --seeds 1",
        "controllers": ["no_adapt", "grip_law", "slip_servo", "expert"],
        "objects": "test",
        "seeds": 1,
        "suite_seeds": 1,
        "pour_rate_g_s": 20.0,
        "pour_start_s": 1.0,
        "jobs": 2,
        "cpu_count": 2,
        "load_average": "1.0",
        "runs": 8,
        "sim_s": 60.0,
        "wall_s": 12.0,
        "models": {
            k: {"sha256": "0" * 64, "placeholder": placeholder, "data_hash": "none"}
            for k in ("initial_grasp", "stability", "adaptation")
        },
        "placeholder_models": placeholder,
        "servo": {"slip_threshold": 0.02, "hold_gain_units": 8.0},
        "servo_source": "test",
        "tuning": None,
    }


def _data(placeholder: bool = False) -> dict[str, Any]:
    runs = [
        _run("no_adapt", "wine_bottle", 120.0),
        _run("grip_law", "wine_bottle", 230.0),
        _run("slip_servo", "wine_bottle", 220.0),
        _run("expert", "wine_bottle", 240.0),
        _suite("no_adapt", "pull_ramp_1w", False, 5.0),
        _suite("grip_law", "pull_ramp_1w", True, 1.5),
        _suite("slip_servo", "pull_ramp_1w", True, 3.0),
        _suite("expert", "pull_ramp_4w", False, 1.2, below=False),
    ]
    t = [0.0, 0.5, 1.0, 1.5]
    typical = {
        "object": "wine_bottle",
        "seed": 0,
        "friction": 0.6,
        "series": {
            "grip_law": {
                "t_s": t,
                "normal_n": [0, 2, 3, 4],
                "load_n": [0, 1, 1.5, 2],
                "command": [1000, 700, 690, 680],
                "opening": [1000, 702, 692, 682],
                "mass_g": [130, 130, 150, 170],
                "t_hold_s": 0.5,
                "drop_t_s": None,
            }
        },
    }
    return build_report_data(runs, _meta(placeholder), typical)


def test_report_files_from_a_small_result_set(tmp_path: Path) -> None:
    data = _data()
    paths = write_report(data, tmp_path)
    names = {p.name for p in paths}
    assert {"report.md", "results.json", "table1_bars.png", "typical_run.png", "suite.png"} <= names
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert p.stat().st_size < 300_000
    md = (tmp_path / "report.md").read_text()
    assert "| wine_bottle | 149 | 214 | 1.44 |" in md  # the paper's numbers beside ours
    assert "PLACEHOLDER" not in md
    acc = {a["id"]: a for a in data["acceptance"]}
    assert acc["gain"]["met"] is True  # 230 / 120 = 1.92 >= 1.44
    assert acc["limit"]["met"] is True  # 230 / 240 = 96 %
    assert acc["suite_drops"]["met"] is True  # the expert's drop is above the limit
    assert acc["vs_slip_servo"]["met"] is True  # more held, lower force ratio
    assert "**MET**" in md and "1.92" in md
    js = json.loads((tmp_path / "results.json").read_text())
    assert len(js["runs"]) == 8 and js["table1"][0]["object"] == "wine_bottle"


def test_unmet_lines_say_by_how_much(tmp_path: Path) -> None:
    data = _data()
    data["runs"][1]["held_g"] = 150.0  # grip law: gain 1.25 < 1.44, 62 % of the limit
    data = build_report_data(data["runs"], data["meta"], data["typical"])
    acc = {a["id"]: a for a in data["acceptance"]}
    assert acc["gain"]["met"] is False and "1.25" in acc["gain"]["detail"]
    assert acc["limit"]["met"] is False and "28 points short" in acc["limit"]["detail"]
    assert (
        acc["vs_slip_servo"]["met"] is False and "does NOT match" in acc["vs_slip_servo"]["detail"]
    )


def test_placeholder_models_are_labelled(tmp_path: Path) -> None:
    write_report(_data(placeholder=True), tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "PLACEHOLDER MODELS" in md


def test_report_subcommand_rerenders_from_json(tmp_path: Path) -> None:
    write_report(_data(), tmp_path)
    (tmp_path / "report.md").unlink()
    assert cli.main(["report", "--results", str(tmp_path / "results.json")]) == 0
    assert (tmp_path / "report.md").exists()
