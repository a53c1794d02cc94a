"""A teleoperated demonstration recorded through the emulated hardware path (the simulator behind
ptys, ``agpt-teleop --gripper-port ... --tactile-port ... --arm-port ...`` driven by keys typed
into a pseudo-terminal, as tests/demo/test_lab_workflow.py does) exports as a LeRobot dataset
with the device profile it was recorded with, and the export builds the sets the log builds."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

pytest.importorskip("mujoco")

from agpt.cli.dataset import main as dataset_main
from agpt.data.reader import read_log
from agpt.demo.datasets import SETS

pytestmark = [pytest.mark.sim, pytest.mark.slow]

#: Driver timing for the emulated link on a loaded 2-core box (as tests/hardware uses).
LINK = ["--gripper-timeout-ms", "250", "--gripper-retries", "1", "--gripper-budget-ms", "600"]
PULL_DELAY_S, PULL_S = 0.4, 1.0


class _Screen:
    """A command on a pseudo-terminal: what the operator sees and types."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.master, slave = os.openpty()
        self.proc = subprocess.Popen(
            args, stdin=slave, stdout=slave, stderr=slave, close_fds=True, cwd=cwd
        )
        os.close(slave)
        self.text = b""

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            r, _, _ = select.select([self.master], [], [], min(0.05, left))
            if r:
                try:
                    self.text += os.read(self.master, 65536)
                except OSError:
                    return

    def wait_for(self, needle: str, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while needle.encode() not in self.text and time.monotonic() < end:
            if self.proc.poll() is not None:
                self.pump(0.1)
                break
            self.pump(0.05)
        assert needle.encode() in self.text, self.text.decode(errors="replace")[-3000:]

    def keys(self, keys: str, pause_s: float = 0.0) -> None:
        for k in keys:
            os.write(self.master, k.encode())
            self.pump(pause_s)


@pytest.fixture(scope="module")
def teleop_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One demonstration: close, the grasp holds (g), lift (u), a pull marked d ... d with a
    firmer grip (f) in between."""
    from agpt.rigs.sim_rig import RigConfig, SimRig

    tmp = tmp_path_factory.mktemp("teleop")
    out = tmp / "logs" / "spice_jar-1"
    rig = SimRig(
        RigConfig(
            object_name="spice_jar",
            objects="train",
            arm="link",
            approach_mm=0.0,
            pull_n=1.5,
            pull_delay_s=PULL_DELAY_S,
            pull_duration_s=PULL_S,
            pull_rise_s=0.5,
        )
    ).start()
    try:
        assert rig.arm_port is not None
        term = _Screen(
            [
                sys.executable, "-m", "agpt.cli.teleop",
                "--gripper-port", rig.gripper_port, "--tactile-port", rig.tactile_port,
                "--arm-port", rig.arm_port, "--profile", "eg2-4c2",
                "--max-force-n", f"{rig.host_profile.max_force_n:g}",
                "--object", "spice_jar", "--out", str(out), "--duration", "30", *LINK,
            ],
            tmp,
        )  # fmt: skip
        try:
            term.wait_for("[q]uit", 30.0)
            term.pump(0.3)
            term.keys("++++c")
            term.wait_for("mark: contact", 15.0)
            term.pump(0.8)
            term.keys("g", 0.2)
            term.keys("uuu")
            term.wait_for("mark: lifted", 15.0)
            deadline = time.monotonic() + 15.0
            while rig.lifted_at_s is None and time.monotonic() < deadline:
                term.pump(0.02)
            assert rig.lifted_at_s is not None, rig.events
            while time.monotonic() < rig.lifted_at_s + PULL_DELAY_S:
                term.pump(0.01)
            term.keys("d", 0.3)
            term.keys("f", 0.3)
            while time.monotonic() < rig.lifted_at_s + PULL_DELAY_S + PULL_S:
                term.pump(0.01)
            term.keys("d", 0.5)
            term.keys("q")
            term.wait_for("recorded", 20.0)
            assert term.proc.wait(timeout=20) == 0, term.text.decode(errors="replace")[-3000:]
        finally:
            if term.proc.poll() is None:
                term.proc.kill()
            os.close(term.master)
    finally:
        rig.close()
    return out


def test_teleop_demo_on_the_hardware_path_exports_and_builds(
    teleop_log: Path, tmp_path: Path
) -> None:
    meta = json.loads((teleop_log / "meta.json").read_text())
    assert meta["source"] == "hw" and meta["info"]["profile"] == "eg2-4c2"
    (episode,) = meta["episodes"]
    kinds = [m["kind"] for m in episode["marks"]]
    assert {"contact", "stable", "lifted", "disturb_start", "disturb_end"} <= set(kinds), kinds
    ex = tmp_path / "export"
    assert dataset_main(["export", "--format", "lerobot", "--logs", str(teleop_log.parent),
                         "--out", str(ex), "--quiet"]) == 0  # fmt: skip
    info = json.loads((ex / "meta" / "info.json").read_text())
    assert info["robot_type"] == "eg2-4c2" and info["total_episodes"] == 1
    assert info["total_frames"] == episode["frames"]
    gripper = info["agpt"]["grippers"]["eg2-4c2"]
    assert gripper["max_force_n"] == 20.0 and gripper["protocol"] == "modbus-rtu"
    assert info["agpt"]["source"] == "hw"
    # The arm came over the arm link: its height is known and is part of the state.
    assert info["features"]["observation.state"]["names"] == ["opening", "force", "arm_z_m"]
    data = pq.read_table(ex / "data" / "chunk-000" / "file-000.parquet")
    z = np.asarray(data.column("observation.state").to_pylist())[:, 2]
    assert z.max() - z.min() > 0.025  # lifted 30 mm
    stable = next(m for m in episode["marks"] if m["kind"] == "stable")
    assert data.column("mark.stable")[stable["frame"]].as_py() is True
    assert data.column("label.segment")[stable["frame"]].as_py() == "grasp"
    # The export builds, and gives the sets the log gives.
    assert dataset_main(["build", "--logs", str(ex), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert dataset_main(["build", "--logs", str(teleop_log), "--out", str(tmp_path / "b"),
                         "--quiet"]) == 0  # fmt: skip
    for name in (*SETS, "episodes"):
        a, b = read_log(tmp_path / "a" / name).table, read_log(tmp_path / "b" / name).table
        assert a.schema.remove_metadata() == b.schema.remove_metadata(), name
        assert a.num_rows == b.num_rows and (a.num_rows > 0 or name == "stability"), name
        for col in a.column_names:
            x, y = a.column(col).combine_chunks(), b.column(col).combine_chunks()
            if pa.types.is_floating(x.type):
                assert np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True), (name, col)
            else:
                assert x.equals(y), (name, col)
    card = json.loads((tmp_path / "a" / "dataset_card.json").read_text())
    assert card["episode_outcomes"] == {"grasp": 1} and card["counts"]["adaptation"] > 0
