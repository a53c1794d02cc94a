"""agpt-controller on the simulator: outputs written, Ctrl-C ends cleanly with a closed log."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agpt.data.reader import read_log

pytest.importorskip("mujoco")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "agpt.cli.controller", *args]


def test_sim_run_writes_log_summary_png(tmp_path: Path) -> None:
    proc = subprocess.run(
        _cli("--duration", "3", "--out", str(tmp_path), "--object", "tea_can"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "outcome:" in proc.stdout and "per-tick compute" in proc.stdout
    name = "sim_tea_can_adapt_seed0"
    log = read_log(tmp_path / name)
    assert (
        log.complete
        and log.table.num_rows
        == json.loads((tmp_path / f"{name}.summary.json").read_text())["ticks"]
    )
    assert (tmp_path / f"{name}.png").stat().st_size > 10_000


def test_the_default_run_shows_the_whole_cycle(tmp_path: Path) -> None:
    """agpt-controller with no arguments (but where to write): the wine bottle filled while a
    person pulls on it, then placed; the pull is what asks for ADAPT, and it hands back."""
    proc = subprocess.run(
        _cli("--out", str(tmp_path), "--no-png"), capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert "outcome: placed" in proc.stdout, proc.stdout
    assert (
        "transitions: idle -> approach -> closing -> initial_grasp -> lift -> hold -> adapt -> "
        "hold -> release -> idle" in proc.stdout
    ), proc.stdout


def test_ctrl_c_ends_cleanly(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        _cli("--duration", "600", "--out", str(tmp_path), "--no-png"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(6.0)  # well into the episode (imports, model load, a few simulated seconds)
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode in (0, 1), err
    assert "Traceback" not in err
    log = read_log(tmp_path / "sim_wine_bottle_adapt_seed0")
    assert log.complete  # the recorder was closed, not killed
    assert 0 < log.table.num_rows < 600 * 160
