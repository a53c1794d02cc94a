"""The CI soak: tools/soak_hw.py for 60 s in a process of its own (so that its memory figure is
its own): every injected fault ridden through or ending in the configured behaviour, no
traceback, flat memory. The README gives a 30-minute run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agpt.core import MODELS_DIR

TOOL = Path(__file__).resolve().parents[2] / "tools" / "soak_hw.py"


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.soak
def test_soak_60s(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    assert MODELS_DIR.exists()
    out = tmp_path / "soak.json"
    proc = subprocess.run(
        # The tool's budgets are this shared box's (other jobs stall threads for 100-300 ms);
        # the README's 30-minute run uses the same.
        [sys.executable, str(TOOL), "--seconds", "60", "--quiet", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    report = f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert out.exists(), report
    r = json.loads(out.read_text())
    assert r["tracebacks"] == 0 and "Traceback" not in proc.stderr, report
    assert r["rss_mib"]["flat"], report
    # Every fault kind was injected at least once in the minute, and ended as it should.
    for fault, results in r["per_fault"].items():
        assert results, f"{fault} not run\n{report}"
        assert set(results) <= {"ridden through", "configured behaviour"}, report
    assert r["ok"] and proc.returncode == 0, report
