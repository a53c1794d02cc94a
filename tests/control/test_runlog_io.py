"""The controller's run-log writer: nothing first-time happens inside the run (a first flush
that imported pandas stalled the hardware path's tactile reader past the watchdog)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

FIRST_FLUSH = """
import sys
from agpt.control.config import ControllerConfig
from agpt.control.episode import SimEpisode, load_engine, make_sim
from agpt.control.loop import Controller
from agpt.control.runlog_io import RunLogWriter

world, backend = make_sim(SimEpisode("wine_bottle", duration_s=1.0))
ctrl = Controller(backend, load_engine(), ControllerConfig(),
                  object_width_mm=world.object.width_mm, max_ticks=400)
writer = RunLogWriter(ctrl, sys.argv[1], flush_s=1e9)  # flushed by hand below
ctrl.run(0.5)
before = set(sys.modules)
writer.write_pending()  # the first flush, as the writer thread makes it during a run
assert writer.recorder.rows > 0, "nothing was flushed"
print(" ".join(sorted(set(sys.modules) - before)))
writer.close()
"""


def test_the_first_flush_imports_nothing(tmp_path: Path) -> None:
    # A fresh interpreter: in the test process every module is imported already.
    proc = subprocess.run(
        [sys.executable, "-c", FIRST_FLUSH, str(tmp_path / "run")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "", f"imported by the first flush: {proc.stdout.strip()}"
