"""The lab's workflow end to end on the emulated hardware path (docs/lab_workflow.md).

The simulator sits behind ptys (SimRig: an EG2 Modbus slave, a tactile board, an arm link). A
scripted key sequence, typed into a pseudo-terminal, drives ``agpt-teleop --gripper-port ...
--tactile-port ... --arm-port ...`` -- the unmodified hardware path -- through demonstrations of
two training objects: close, the grasp holds (g), lift (u), a person pulls (the rig) while the
operator marks it (d ... d) and corrects the grip (f); and a grasp too light that slips out on
the lift (the sensors suggest the drop, the operator confirms it: y). Then ``agpt-dataset build``
on those logs, ``agpt-train`` on the sets (few epochs) and ``agpt-controller --backend hw`` with
the models on a fresh rig. No simulator truth reaches a label on this path.

Outcomes are asserted, never timings; every wait is on what the screen or the rig shows, with
generous timeouts (the 2-core box is shared).
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("torch")

pytestmark = [pytest.mark.sim, pytest.mark.slow, pytest.mark.train]

OBJECTS = ("spice_jar", "jam_jar")  # training objects, rigid: nothing to crush
PULL_N = 1.5
PULL_DELAY_S = 0.6
PULL_S = 1.6
#: Driver timing for the emulated link on a loaded 2-core box (as tests/hardware uses).
LINK = ["--gripper-timeout-ms", "250", "--gripper-retries", "1", "--gripper-budget-ms", "600"]


class Terminal:
    """A command on a pseudo-terminal: what a person at a keyboard sees and types."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.master, slave = os.openpty()
        self.proc = subprocess.Popen(
            args, stdin=slave, stdout=slave, stderr=slave, close_fds=True, cwd=cwd
        )
        os.close(slave)
        self.screen = b""

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            r, _, _ = select.select([self.master], [], [], max(0.0, min(0.05, left)))
            if r:
                try:
                    self.screen += os.read(self.master, 65536)
                except OSError:
                    return
            if left <= 0:
                return

    def wait_for(self, text: str, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while text.encode() not in self.screen and time.monotonic() < end:
            if self.proc.poll() is not None:
                self.pump(0.1)
                break
            self.pump(0.05)
        assert text.encode() in self.screen, f"{text!r} not shown:\n{self.text()[-3000:]}"

    def keys(self, keys: str, pause_s: float = 0.0) -> None:
        for k in keys:
            os.write(self.master, k.encode())
            self.pump(pause_s)

    def text(self) -> str:
        return self.screen.decode(errors="replace").replace("\x1b[K", "")

    def close(self) -> int:
        try:
            self.wait_for("recorded", 20.0)
            return self.proc.wait(timeout=20)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            os.close(self.master)


def demonstrate(kind: str, obj: str, out: Path, tmp: Path) -> dict[str, Any]:
    """One demonstration of ``kind`` ("pull": grasp, hold, pull with corrections; "drop": a
    light grasp that slips out on the lift) on a fresh rig; returns what the test checks."""
    from agpt.rigs.sim_rig import RigConfig, SimRig

    rig = SimRig(
        RigConfig(
            object_name=obj,
            objects="train",
            arm="link",  # agpt-teleop moves the arm (u / j) over the arm link
            approach_mm=0.0,
            pull_n=PULL_N if kind == "pull" else 0.0,
            pull_delay_s=PULL_DELAY_S,
            pull_duration_s=PULL_S,
            pull_rise_s=0.8,
        )
    ).start()
    try:
        assert rig.arm_port is not None
        term = Terminal(
            [
                sys.executable, "-m", "agpt.cli.teleop",
                "--gripper-port", rig.gripper_port, "--tactile-port", rig.tactile_port,
                "--arm-port", rig.arm_port, "--profile", "eg2-4c2",
                "--max-force-n", f"{rig.host_profile.max_force_n:g}",
                "--object", obj, "--out", str(out), "--duration", "40", *LINK,
            ],
            tmp,
        )  # fmt: skip
        term.wait_for("[q]uit", 30.0)
        term.pump(0.3)
        if kind == "drop":
            term.keys("ssssss")  # force limit 10 units: too light for the lift
        term.keys("++++c")  # faster, close
        term.wait_for("mark: contact", 15.0)
        if kind == "pull":
            term.pump(0.8)  # squeeze
            term.keys("g", 0.2)  # the grasp holds
            term.keys("uuu")  # lift 30 mm
            term.wait_for("mark: lifted", 15.0)
            deadline = time.monotonic() + 15.0
            while rig.lifted_at_s is None and time.monotonic() < deadline:
                term.pump(0.02)
            assert rig.lifted_at_s is not None, rig.events
            while time.monotonic() < rig.lifted_at_s + PULL_DELAY_S:
                term.pump(0.01)
            term.keys("d", 0.4)  # the pull starts ...
            term.keys("f", 0.3)  # ... the operator grips harder, twice
            term.keys("f", 0.3)
            while time.monotonic() < rig.lifted_at_s + PULL_DELAY_S + PULL_S:
                term.pump(0.01)
            term.keys("d", 0.6)  # ... and it ends
        else:
            term.keys("uuuuuuuu")  # lift 80 mm: the light grasp loses it
            term.wait_for("suggestion: drop", 20.0)
            term.keys("y", 0.3)  # confirmed
        term.keys("q")
        rc = term.close()
        assert rc == 0, term.text()[-3000:]
        return {"screen": term.text(), "dropped_truth": bool(rig.truth().dropped)}
    finally:
        rig.close()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("lab")
    logs = tmp / "logs"
    runs: dict[str, dict[str, Any]] = {}
    for obj in OBJECTS:
        for kind in ("pull", "drop"):
            name = f"{obj}-{kind}"
            runs[name] = demonstrate(kind, obj, logs / name, tmp)
    yield {"tmp": tmp, "logs": logs, "runs": runs}


def _meta(path: Path) -> dict[str, Any]:
    return json.loads((path / "meta.json").read_text())


def test_demonstrations_are_marked_with_their_ticks(lab: dict[str, Any]) -> None:
    for name, run in lab["runs"].items():
        meta = _meta(lab["logs"] / name)
        assert meta["source"] == "hw" and meta["status"] == "complete"
        assert meta["object"] == name.split("-")[0]
        assert meta["info"]["max_force_n"] == 20.0  # --max-force-n: the rig's force scale
        (ep,) = meta["episodes"]
        kinds = [m["kind"] for m in ep["marks"]]
        sources = {m["source"] for m in ep["marks"]}
        assert sources <= {"key", "sensor", "suggestion"}, ep["marks"]  # never truth here
        if name.endswith("pull"):
            assert kinds[:2] == ["contact", "stable"], kinds
            assert {"lifted", "disturb_start", "disturb_end"} <= set(kinds), kinds
            assert "slipped" not in kinds
        else:
            assert "slipped" in kinds and "stable" not in kinds, kinds
            (sug,) = [s for s in ep["suggestions"] if s["kind"] == "slipped"]
            assert sug["outcome"] == "accepted"
        frames = [m["frame"] for m in ep["marks"]]
        assert all(0 <= f < ep["frames"] for f in frames)
        # The status line showed the marks; each mark was also printed with its tick.
        screen = run["screen"]
        assert "marks: contact@" in screen and "mark: contact at t=" in screen
        if name.endswith("pull"):
            assert "holds@" in screen and "DISTURBING" in screen
        # The sidecar has the same marks (a crash would have kept them).
        last = (lab["logs"] / name / "marks.jsonl").read_text().splitlines()[-1]
        assert json.loads(last)["marks"] == ep["marks"]


@pytest.fixture(scope="module")
def built(lab: dict[str, Any]) -> dict[str, Any]:
    out = lab["tmp"] / "data"
    proc = subprocess.run(
        [sys.executable, "-m", "agpt.cli.dataset", "build", "--logs", str(lab["logs"]),
         "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return {"out": out, "stdout": proc.stdout}


def test_build_gives_the_expected_labels(lab: dict[str, Any], built: dict[str, Any]) -> None:
    from agpt.data.dataset import SETS, load_set
    from agpt.data.reader import read_log

    out = built["out"]
    card = json.loads((out / "dataset_card.json").read_text())
    assert card["episode_outcomes"] == {"drop": 2, "grasp": 2}
    assert set(card["per_object"]) == set(OBJECTS)
    assert "too small to train" in built["stdout"]  # four demonstrations are not a dataset
    episodes = read_log(out / "episodes")
    info = {e["episode_index"]: e for e in episodes.meta["episodes"]}
    for name in (*SETS, "episodes"):
        log = read_log(out / name)
        assert log.table.num_rows > 0, name
        # The hardware path: no simulator truth in the sets, so none in any label.
        assert not [c for c in log.table.column_names if c.startswith("sim.")], name
    assert {e["source"] for e in info.values()} == {"hw"}
    assert all(m["source"] != "truth" for e in info.values() for m in e["marks"])

    ig = load_set(out, "initial_grasp").table
    st = load_set(out, "stability").table
    ad = load_set(out, "adaptation").table
    assert ig.num_rows == 2 * 10 and ad.num_rows == 2 * 14
    assert st.num_rows == 2 * (3 + 4 + 15)
    for e, ep in info.items():
        marks = {m["kind"]: m["frame"] for m in reversed(ep["marks"])}  # the first of a kind
        table = episodes.episode(e)
        opening = table.column("observation.opening").to_numpy()
        seg = np.array(table.column("label.segment").to_pylist())
        if "stable" in marks:  # a held demonstration: grasp, hold, adapt
            rows = ig.filter(ig.column("episode_index").to_numpy() == e)
            assert rows.num_rows == 10
            # The target is the opening at the "grasp holds" mark.
            assert set(rows.column("label.target_opening").to_pylist()) == {
                int(opening[marks["stable"]])
            }
            f = rows.column("frame_index").to_numpy()
            contacts = [m["frame"] for m in ep["marks"] if m["kind"] == "contact"]
            assert f.min() == max(c for c in contacts if c <= marks["stable"])
            assert f.max() == marks["stable"]
            srows = st.filter(st.column("episode_index").to_numpy() == e)
            assert set(srows.column("label.stable").to_pylist()) == {1}
            arows = ad.filter(ad.column("episode_index").to_numpy() == e)
            fa = arows.column("frame_index").to_numpy()
            assert fa.min() == marks["disturb_start"] and fa.max() <= marks["disturb_end"] + 48
            assert np.isfinite(arows.column("label.dforce_n").to_numpy()).all()
            # The corrections (f, f) are in the adapt segment: a firmer force limit went out.
            force = table.column("action.force").to_numpy()
            a, b = marks["disturb_start"], marks["disturb_end"]
            assert force[b] > force[a]
            assert (seg[marks["lifted"] : a] == "hold").all() and (seg[a : b + 1] == "adapt").all()
        else:  # the drop: contact .. the confirmed drop, every point unstable
            srows = st.filter(st.column("episode_index").to_numpy() == e)
            assert srows.num_rows == 15
            assert set(srows.column("label.stable").to_pylist()) == {0}
            contacts = [m["frame"] for m in ep["marks"] if m["kind"] == "contact"]
            start = max(c for c in contacts if c <= marks["slipped"])
            assert (seg[start : marks["slipped"] + 1] == "drop").all()
            assert (seg[:start] == "").all()


def test_train_and_run_the_lab_models_on_hardware(
    lab: dict[str, Any], built: dict[str, Any]
) -> None:
    from agpt.rigs.sim_rig import RigConfig, SimRig

    tmp = lab["tmp"]
    models = tmp / "models"
    train = subprocess.run(
        [
            sys.executable, "-m", "agpt.cli.train", "--data", str(built["out"]),
            "--out", str(models), "--report", str(tmp / "report"),
            "--set", "val_objects=1", "--set", "grasp.epochs=5", "--set", "adaptation.epochs=3",
        ],
        capture_output=True, text=True, timeout=600, cwd=tmp,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr + train.stdout[-2000:]
    for name in ("initial_grasp", "stability", "adaptation"):
        assert (models / f"{name}.safetensors").is_file(), train.stdout[-2000:]

    # The controller lifts over the arm link: the rig's own arm program lifts only once the
    # pads squeeze 1 N, and the lab models' grasp of the 110 g jar sits about there, so the run
    # was "no_load" (never lifted) or "holding" at random.
    rig = SimRig(RigConfig(object_name=OBJECTS[0], objects="train", arm="link")).start()
    try:
        cfg = tmp / "ctrl.toml"
        # The lab models, trained for seconds on a few demonstrations, grasp the 110 g jar at
        # about what it needs (0.98 N); in one CI run the jar slid past the drop distance in the
        # lift. A floor over the need keeps the run about the pipeline, not their margin.
        cfg.write_text("[controller]\nwatchdog_ms = 300.0\ngrip_min_n = 1.5\n")
        proc = subprocess.run(
            [
                sys.executable, "-m", "agpt.cli.controller", "--backend", "hw",
                "--models", str(models),
                "--gripper-port", rig.gripper_port, "--tactile-port", rig.tactile_port,
                "--arm-port", str(rig.arm_port),
                "--profile", "eg2-4c2", "--max-force-n", f"{rig.host_profile.max_force_n:g}",
                *LINK, "--stale-ms", "700",
                "--object-width-mm", f"{rig.object_width_mm:g}", "--duration", "5",
                "--config", str(cfg), "--out", str(tmp / "runs"), "--no-png",
            ],
            capture_output=True, text=True, timeout=120, cwd=tmp,
        )  # fmt: skip
        report = f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
        assert proc.returncode == 0, report
        assert "outcome: holding" in proc.stdout, report
        assert "-> initial_grasp -> lift -> hold" in proc.stdout, report
        assert rig.truth().grasped and not rig.truth().dropped, report
        assert rig.error is None
    finally:
        rig.close()
