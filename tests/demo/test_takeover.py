"""Human-gated DAgger: a person corrects the running learned grip through a terminal, and the
corrections come out of agpt-dataset build as adaptation labels (agpt.demo.takeover)."""

from __future__ import annotations

import dataclasses
import json
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from agpt.data.reader import read_log
from agpt.demo.labels import Mark, segments_from_marks


def test_a_takeover_is_a_segment_of_the_hold() -> None:
    marks = [
        Mark("contact", 10, "sensor"),
        Mark("stable", 40, "sensor"),
        Mark("lifted", 60, "sensor"),
        Mark("takeover", 100, "key", end_frame=150),
        Mark("takeover", 20, "key", end_frame=30),  # before the hold: not used
    ]
    seg = segments_from_marks(marks, 300, 1 / 160)
    assert ("takeover", 100, 150) in seg.spans and ("hold", 60, 299) in seg.spans
    assert any("'takeover' 20..30 outside the hold" in n for n in seg.notes)


def _read(fd: int, timeout_s: float, until: bytes = b"") -> bytes:
    buf = b""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (until and until in buf):
        r, _, _ = select.select([fd], [], [], 0.05)
        if r:
            try:
                chunk = os.read(fd, 4096)
            except OSError:
                break
            if not chunk:
                break
            buf += chunk
    return buf


def drive(argv: list[str], keys: list[tuple[bytes, bytes, float]], cwd: Path) -> str:
    """Run ``argv`` on a pty; for each (key, wait_for, then_s): wait until the screen shows
    ``wait_for``, press ``key``, keep reading ``then_s``. Returns the screen."""
    master, slave = os.openpty()
    proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, close_fds=True, cwd=cwd)
    os.close(slave)
    screen = b""
    try:
        for key, wait_for, then_s in keys:
            screen += _read(master, 60.0, wait_for)
            assert wait_for in screen, screen.decode(errors="replace")[-3000:]
            os.write(master, key)
            screen += _read(master, then_s)
        screen += _read(master, 90.0, b"takeovers:")
        screen += _read(master, 5.0)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    text = screen.decode(errors="replace")
    assert rc in (0, 1), text[-3000:]  # 1: the run ended in a fault (not expected here)
    return text


def check_takeover_log(run: Path, tmp_path: Path) -> Path:
    """The log's takeover mark covers ticks where the grip is the operator's, and the dataset
    built from the log has them as a takeover segment in the adaptation set."""
    log = read_log(run)
    (ep,) = log.meta["episodes"]
    kinds = [m["kind"] for m in ep["marks"]]
    assert kinds[:3] == ["contact", "stable", "lifted"], ep["marks"]
    (tk,) = [m for m in ep["marks"] if m["kind"] == "takeover"]
    assert tk["end_frame"] > tk["frame"]
    t = log.table
    force = t.column("action.force").to_numpy().astype(float)
    ask = t.column("shell.teacher_n").to_numpy()
    span = slice(tk["frame"], tk["end_frame"] + 1)
    # The mark starts on the first tick the operator's ask reached, and ends at the hand-back.
    assert np.isnan(ask[tk["frame"] - 1]) and np.isfinite(ask[span]).all()
    assert np.isnan(ask[tk["end_frame"] + 1])
    before = force[tk["frame"] - 1]
    # Two 'f's: the operator's set-point 1.25^2 over the grip at the first key (the shell
    # rises to it at its rate, in units rounded up).
    assert force[span].max() >= 1.4 * before, (before, tk)
    assert ask[span].max() == pytest.approx(ask[tk["frame"]] * 1.25)
    sidecar = (run / "marks.jsonl").read_text().splitlines()
    assert json.loads(sidecar[-1])["marks"] == ep["marks"]
    out = tmp_path / "set"
    build = subprocess.run(
        [sys.executable, "-m", "agpt.cli.dataset", "build", "--logs", str(run), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    episodes = read_log(out / "episodes").table
    seg = np.asarray(episodes.column("label.segment").to_pylist())
    assert (seg == "takeover").sum() == tk["end_frame"] - tk["frame"] + 1
    adaptation = read_log(out / "adaptation").table
    frames = set(adaptation.column("frame_index").to_pylist())
    assert frames & set(range(tk["frame"], tk["end_frame"] + 1))
    # What agpt-train dagger --corrections takes from the set: windows ending on takeover
    # ticks, the person's grip (N) as the label, over the anchor the policy read.
    from agpt.eval.dagger import correction_windows

    w, y, kind, keep, anchor = correction_windows(out, window_steps=16, every=1)
    n_taken = tk["end_frame"] - tk["frame"] + 1
    assert w.shape == (n_taken, 16, 4) and (kind == 1).all()
    np.testing.assert_allclose(y, ask[span])
    assert (anchor > 0.0).all() and np.isfinite(keep).all()
    return out


def test_teleop_policy_on_the_simulator(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    argv = [
        sys.executable, "-m", "agpt.cli.teleop", "--policy", "--sim", "spice_jar",
        "--out", str(out), "--duration", "9", "--speed-factor", "3",
    ]  # fmt: skip
    text = drive(
        argv,
        [(b"f", b" hold ", 0.3), (b"f", b"OPERATOR", 0.6), (b"h", b"OPERATOR", 0.3)],
        tmp_path,
    )
    assert "takeovers: 1" in text, text[-2000:]
    (run,) = out.glob("sim_spice_jar_learned_seed0_*/")  # each session its own directory
    data = check_takeover_log(run, tmp_path)
    # The corrections join a DAgger run's set (one round on one light object).
    from agpt.eval.dagger import DaggerConfig, correction_windows, run_dagger
    from agpt.executors import ProcessExecutor
    from tests.eval.test_dagger import ONE_OBJECT

    objects = tmp_path / "one.toml"
    objects.write_text(ONE_OBJECT)
    # every=1: every labelled tick a window (with every > 1 the sampling's phase follows the
    # group index, which the corrections shift).
    base = DaggerConfig(rounds=1, objects=str(objects), cases=("pull_ramp_1w",), epochs=1, every=1)
    sizes = []
    for cfg in (base, dataclasses.replace(base, corrections=(str(data),))):
        with ProcessExecutor(2, start_method="fork") as ex:
            work = tmp_path / f"work{len(sizes)}"
            summary = run_dagger(cfg, tmp_path / "models", work, executor=ex, quiet=True)
        sizes.append(summary["rounds"][0]["set_size"])
    taken = len(correction_windows(data, base.window_steps, 1)[1])
    assert sizes[1] == sizes[0] + taken and taken > 0, sizes


@pytest.mark.slow
def test_teleop_policy_on_the_emulated_hardware(tmp_path: Path) -> None:
    """The same through the real drivers: agpt-emulate's gripper (Modbus RTU), tactile board
    and arm link on ptys, agpt-teleop --policy with the device options it printed."""
    import shlex

    from tests.hardware.test_emulate_commands import SHARED_BOX_TOML, Emulator

    links = tmp_path / "L"
    emu = Emulator(["--links", str(links), "--object", "wine_bottle"], tmp_path)
    try:
        words = shlex.split(emu.command)
        printed = dict(zip(words[1::2], words[2::2], strict=False))
        cfg = tmp_path / "shared_box.toml"
        cfg.write_text(SHARED_BOX_TOML)
        out = tmp_path / "runs"
        argv = [sys.executable, "-m", "agpt.cli.teleop", "--policy", "--out", str(out)]
        for flag in (
            "--gripper-port", "--tactile-port", "--arm-port", "--profile", "--max-force-n",
            "--slave-id", "--object-width-mm",
        ):  # fmt: skip
            argv += [flag, printed[flag]]
        argv += [
            "--config", str(cfg), "--duration", "10", "--gripper-timeout-ms", "250",
            "--gripper-retries", "1", "--gripper-budget-ms", "600",
        ]  # fmt: skip
        text = drive(
            argv,
            [(b"f", b" hold ", 0.3), (b"f", b"OPERATOR", 0.8), (b"h", b"OPERATOR", 0.3)],
            tmp_path,
        )
    finally:
        said = emu.stop()
    assert "takeovers: 1" in text, text[-2000:] + said[-2000:]
    (run,) = [d for d in out.glob("hw_*") if d.is_dir()]
    check_takeover_log(run, tmp_path)
