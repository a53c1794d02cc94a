"""What every command follows (agpt.command_line): --version, help on every option with its
default, --profile from the profile registry, agpt-eval's commands, "did you mean" for a
mistyped config field, and diagnostics through logging (-v, -q, --log-file) on stderr."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import agpt
from agpt.command_line import package_version
from agpt.core import MODELS_DIR
from agpt.hardware.profiles import PROFILES
from agpt.suggest import close_names, did_you_mean

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS: dict[str, str] = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
#: Every command, installed or run as a module: its main and its parser.
MAINS = {**SCRIPTS, "python -m agpt.cli.compare": "agpt.cli.compare:main"}


def _parsers() -> dict[str, Callable[[], argparse.ArgumentParser]]:
    from agpt.cli import compare, controller, dataset, emulate, export, ports, replay, teleop, train
    from agpt.eval import cli as eval_cli

    return {
        "agpt-controller": controller._parser,
        "agpt-export-weights": export._parser,
        "agpt-ports": ports._parser,
        "agpt-train": train._parser,
        "agpt-teleop": teleop._parser,
        "agpt-dataset": dataset._parser,
        "agpt-emulate": emulate._parser,
        "agpt-eval": eval_cli.make_parser,
        "agpt-replay": lambda: replay._parser(MODELS_DIR),
        "python -m agpt.cli.compare": compare._parser,
    }


def _main(target: str) -> Callable[[list[str]], int]:
    module, func = target.split(":")
    main: Callable[[list[str]], int] = getattr(importlib.import_module(module), func)
    return main


def _actions(p: argparse.ArgumentParser, where: str = "") -> Iterator[tuple[str, argparse.Action]]:
    """Every option of a parser and of its commands' parsers."""
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _actions(sub, f"{where}{name} ")
        else:
            yield where, a


def test_the_version_is_the_packages() -> None:
    assert package_version() == agpt.__version__


@pytest.mark.parametrize("prog", sorted(MAINS))
def test_every_command_answers_version(prog: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _main(MAINS[prog])(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"{prog} {agpt.__version__}"


def test_every_command_has_a_parser_here() -> None:
    assert set(MAINS) == set(_parsers())


@pytest.mark.parametrize("prog", sorted(MAINS))
def test_every_option_has_help_and_shows_its_default(prog: str) -> None:
    parser = _parsers()[prog]()
    flat = "".join(parser.format_help().split())
    subs = {
        name: "".join(sub.format_help().split())
        for a in parser._actions
        if isinstance(a, argparse._SubParsersAction)
        for name, sub in a.choices.items()
    }
    for where, a in _actions(parser):
        name = f"{prog} {where}{'/'.join(a.option_strings) or a.dest}"
        assert a.help, f"{name} has no help"
        if a.nargs == 0 or a.default in (None, "", [], argparse.SUPPRESS):
            continue
        text = subs[where.strip()] if where else flat
        assert "".join(str(a.default).split()) in text, f"{name}: default {a.default!r} not shown"


@pytest.mark.parametrize("prog", ["agpt-controller", "agpt-emulate", "agpt-teleop"])
def test_profile_choices_are_the_registry(prog: str) -> None:
    (profile,) = [a for _, a in _actions(_parsers()[prog]()) if "--profile" in a.option_strings]
    assert list(profile.choices or []) == sorted(PROFILES)
    with pytest.raises(SystemExit):
        _parsers()[prog]().parse_args(["--profile", "eg2-4c3", "--out", "x"])


def test_agpt_eval_alone_prints_its_commands_and_starts_nothing(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "agpt.eval"], capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode == 2
    for command in ("run", "tune", "report"):
        assert f"\n    {command} " in proc.stdout, proc.stdout
    assert list(tmp_path.iterdir()) == []  # no report/, no evaluation


def test_agpt_eval_wants_the_command_first(capsys: pytest.CaptureFixture[str]) -> None:
    from agpt.eval import cli

    assert cli.main(["--seeds", "1"]) == 2
    err = capsys.readouterr().err
    assert "agpt-eval run --seeds 1" in err and "run, tune, report" in err


def test_did_you_mean() -> None:
    known = ["lift_probe_rate", "probe_margin", "watchdog_ms"]
    assert close_names("lift_prob_rate", known) == ["lift_probe_rate"]
    assert did_you_mean("watchdog", known) == "did you mean 'watchdog_ms'?"
    assert did_you_mean("zzz", known) == "known: lift_probe_rate, probe_margin, watchdog_ms"
    assert did_you_mean("zzz", known, list_all_if_none=False) == ""


def test_a_mistyped_config_field_gets_a_suggestion(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from agpt.cli.controller import main
    from agpt.eval.cli import EvalError, parse_overrides

    # The closest first (the learned grip's policy_probe_rate is the second).
    with pytest.raises(EvalError, match=r"unknown field 'controller.lift_prob_rate'; did you mean "
                       r"'lift_probe_rate' or"):  # fmt: skip
        parse_overrides(["lift_prob_rate=1.5"])
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controller]\nwatchdog = 80\n")
    assert main(["--config", str(cfg), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "unknown field 'controller.watchdog'; did you mean 'watchdog_ms'?" in err
    assert "rate_hz" not in err  # not the list of every field


def test_hardware_diagnostics_go_through_logging(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """-v shows what the run opens, --log-file keeps it with levels, -qq silences stderr; the
    error is one line either way, and stdout carries no diagnostics."""
    from agpt.cli.controller import main

    args = [
        "--backend", "hw", "--gripper-port", str(tmp_path / "no-gripper"),
        "--tactile-port", str(tmp_path / "no-board"), "--out", str(tmp_path / "runs"),
    ]  # fmt: skip
    log_file = tmp_path / "logs" / "hw.log"
    assert main([*args, "-v", "--log-file", str(log_file)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert lines[0].startswith(f"agpt-controller: gripper: {tmp_path / 'no-gripper'}, profile")
    assert lines[-1].startswith("agpt-controller: error: ") and "no-gripper" in lines[-1]
    text = log_file.read_text()
    assert " INFO " in text and " ERROR " in text and "agpt.cli.controller" in text

    assert main(args) == 2  # the default level: warnings and errors only
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("agpt-controller: error: ")

    assert main([*args, "-qq"]) == 2
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    ("module", "args", "first"),
    [
        ("agpt.cli.controller", ["--backend", "hw", "-v"], "agpt-controller: gripper: "),
        ("agpt.cli.emulate", ["--object", "no_such_object"], "agpt-emulate: error: "),
    ],
)
def test_diagnostics_reach_stderr_under_python_m(
    tmp_path: Path, module: str, args: list[str], first: str
) -> None:
    """Run as ``python -m`` (how the tests and the docs start them) the module is ``__main__``:
    its diagnostics still go through the agpt loggers, with the command's prefix."""
    if module == "agpt.cli.controller":
        args = [
            *args, "--gripper-port", str(tmp_path / "no-gripper"),
            "--tactile-port", str(tmp_path / "no-board"), "--out", str(tmp_path / "runs"),
        ]  # fmt: skip
    proc = subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines()[0].startswith(first), proc.stderr
