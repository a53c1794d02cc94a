"""Keyboard teleoperation driven through a pseudo-terminal, as a person at a terminal would."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from agpt.data.reader import read_log


def _read_until(fd: int, needle: bytes, timeout_s: float) -> bytes:
    buf = b""
    deadline = time.monotonic() + timeout_s
    while needle not in buf and time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.05)
        if r:
            try:
                buf += os.read(fd, 4096)
            except OSError:
                break
    return buf


def test_keyboard_demo_through_a_pty(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "agpt.cli.teleop",
            "--sim",
            "spice_jar",
            "--out",
            str(out),
            "--duration",
            "20",
            "--speed-factor",
            "2",
        ],
        stdin=slave,
        stdout=slave,
        stderr=slave,
        close_fds=True,
    )
    os.close(slave)
    try:
        screen = _read_until(master, b"[q]uit", 30.0)
        assert b"[c]lose" in screen, screen
        for key, wait_s in ((b"+", 0.1), (b"c", 0.6), (b"h", 0.2), (b"f", 0.2), (b"q", 0.0)):
            os.write(master, key)
            screen += _read_until(master, b"\x00", wait_s)  # collect output while waiting
        screen += _read_until(master, b"recorded", 15.0)
        assert proc.wait(timeout=15) == 0, screen.decode(errors="replace")
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    text = screen.decode(errors="replace")
    assert "opening=" in text and "force_limit=" in text  # the status line
    log = read_log(out)
    assert log.complete and log.meta["source"] == "sim" and log.meta["object"] == "spice_jar"
    t = log.table
    assert t.num_rows > 50
    phases = t.column("phase").to_pylist()
    assert phases[0] == "idle" and "close" in phases and phases[-1] == "hold"
    sent = t.filter(t.column("action.sent"))
    # close at speed 400 (one '+'), hold, then hold again with a firmer force limit.
    assert sent.column("action.speed").to_pylist()[0] == 400
    assert sent.column("action.opening").to_pylist()[0] == 0
    assert sent.column("action.force").to_pylist()[-1] == 350
    assert t.column("sim.contact").to_numpy().max() == 1.0  # it closed on the jar
    assert t.column("frame_index").to_pylist() == list(range(t.num_rows))


def test_marks_undo_and_the_next_demonstration(tmp_path: Path) -> None:
    """Marking keys on the simulator: each mark logged with its tick, z undoes, t starts the
    next demonstration (a new episode); agpt-dataset build reads the marks."""
    import json

    from agpt.cli.dataset import main as dataset_main

    out = tmp_path / "demo"
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "agpt.cli.teleop", "--sim", "spice_jar", "--out", str(out),
         "--duration", "30", "--speed-factor", "2"],
        stdin=slave, stdout=slave, stderr=slave, close_fds=True,
    )  # fmt: skip
    os.close(slave)
    try:
        screen = _read_until(master, b"[q]uit", 30.0)
        os.write(master, b"++c")
        screen += _read_until(master, b"mark: contact", 20.0)
        assert b"mark: contact" in screen, screen
        screen += _read_until(master, b"\x00", 0.5)  # squeeze
        for key, wait_s in ((b"g", 0.3), (b"d", 0.3), (b"d", 0.2), (b"z", 0.2), (b"d", 0.3)):
            os.write(master, key)
            screen += _read_until(master, b"\x00", wait_s)
        os.write(master, b"t")  # still holding: refused (the next one calibrates on free pads)
        screen += _read_until(master, b"open the gripper, then t", 5.0)
        os.write(master, b"o")
        screen += _read_until(master, b"\x00", 1.5)
        os.write(master, b"t")
        screen += _read_until(master, b"demonstration 1", 10.0)
        screen += _read_until(master, b"\x00", 0.3)
        os.write(master, b"q")
        screen += _read_until(master, b"recorded", 15.0)
        assert proc.wait(timeout=15) == 0, screen.decode(errors="replace")
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    text = screen.decode(errors="replace")
    assert "undone: disturb_end" in text and "2 demonstration(s)" in text
    assert "the pads are loaded: open the gripper, then t" in text
    assert "marks: contact@" in text and "holds@" in text
    log = read_log(out)
    assert log.meta["info"]["max_force_n"] > 0
    e0, e1 = log.meta["episodes"]
    kinds = [m["kind"] for m in e0["marks"]]
    assert kinds == ["contact", "stable", "disturb_start", "disturb_end"], kinds
    frames = [m["frame"] for m in e0["marks"]]
    assert frames == sorted(frames) and frames[-1] < e0["frames"]
    assert e1["marks"] == [] and e1["frames"] > 0 and e1["object"] == "spice_jar"
    second = log.episode(1)
    assert second.column("frame_index").to_pylist()[0] == 0
    assert second.column("timestamp").to_pylist()[0] == 0.0
    sidecar = [json.loads(x) for x in (out / "marks.jsonl").read_text().splitlines()]
    assert [m["kind"] for m in sidecar[-1]["marks"]] == kinds and sidecar[-1]["episode_index"] == 0
    assert dataset_main(["build", "--logs", str(out), "--out", str(tmp_path / "ds")]) == 0
    card = json.loads((tmp_path / "ds" / "dataset_card.json").read_text())
    assert card["episode_outcomes"] == {"grasp": 1, "unmarked": 1}
    assert card["counts"]["initial_grasp"] == 10 and card["counts"]["adaptation"] == 14
