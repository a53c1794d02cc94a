"""What an installed wheel relies on, checked in the checkout (the install itself, a wheel in a
fresh venv run from a temporary directory, is tools/check_wheel.sh, run by tools/run_tests.sh):
the models are found as package data or in the checkout, the wheel maps models/ into the
package, and every command's default output is relative to the working directory."""

from __future__ import annotations

import tomllib
from importlib.resources import files
from pathlib import Path

from agpt.core import MODELS_DIR
from agpt.eval import cli as eval_cli

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("initial_grasp", "stability", "adaptation")


def test_the_shipped_models_are_found() -> None:
    for name in MODELS:
        assert (MODELS_DIR / f"{name}.safetensors").is_file()
    packaged = Path(str(files("agpt") / "models"))
    expected = packaged if packaged.is_dir() else ROOT / "models"
    assert expected == MODELS_DIR


def test_the_wheel_carries_models_as_package_data() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["scikit-build"]
    assert cfg["wheel"]["packages"] == {"agpt": "agpt", "agpt/models": "models"}
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert any(d.startswith("ray") for d in extras["scale"])


def _relative(value: object) -> bool:
    return not Path(str(value)).is_absolute()


def test_default_outputs_are_under_the_working_directory() -> None:
    from agpt.cli.controller import _parser

    ap = eval_cli.make_parser()
    assert _relative(ap.parse_args(["run"]).out)
    assert _relative(ap.parse_args(["tune"]).servo)
    assert _relative(ap.parse_args(["report"]).results)
    assert _relative(_parser().parse_args([]).out)
    # the shipped tuning file is read by default, never written
    assert Path(ap.parse_args(["run"]).servo).name == "slip_servo_tuned.json"
    assert ap.parse_args(["tune"]).servo != ap.parse_args(["run"]).servo
