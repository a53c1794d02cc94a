"""agpt-emulate is the device it says it is: the controller command it prints, run as printed,
lifts and pours the milk bottle (the gripper's force scale and the arm link are in it), and the
command pairs of docs/hardware.md, run as written, do what the text says. A run that never sees
the load come on says so instead of "holding".

Real processes on ptys, as a user runs them. Each controller run gets this shared 2-core box's
budgets on top (a 1 s watchdog, long driver attempts: other jobs stall threads for 100-650 ms
here) and a short --duration; the device arguments are the printed or documented ones.
"""

from __future__ import annotations

import json
import queue
import re
import shlex
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

pytestmark = [pytest.mark.sim, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
HARDWARE_MD = REPO / "docs" / "hardware.md"
BIN = Path(sys.executable).parent
#: The budgets of this shared box (tests/hardware/test_e2e_sim_rig.py explains the figures).
SHARED_BOX_TOML = """\
[controller]
watchdog_ms = 1000.0

[hardware]
attempt_timeout_ms = 250.0
retries = 1
call_budget_ms = 600.0
stale_ms = 700.0
"""


def _command(name: str) -> str:
    """The installed console script next to this interpreter (what a user's shell finds)."""
    path = BIN / name
    return str(path) if path.exists() else name


class Emulator:
    """agpt-emulate as a process: its banner (up to the controller command it printed), then
    whatever it says until it is stopped."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [_command("agpt-emulate"), *args, "--status-every", "0.5"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=cwd,
        )
        self._lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        self.banner: list[str] = []
        self.command = ""
        while True:
            line = self._lines.get(timeout=120)
            if line is None:
                raise AssertionError("agpt-emulate ended early:\n" + "".join(self.banner))
            self.banner.append(line)
            if line.strip().startswith("agpt-controller --backend hw"):
                self.command = line.strip()
            if line.strip() == "Ctrl-C to stop.":
                break
        assert self.command, "agpt-emulate printed no controller command:\n" + "".join(self.banner)

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def stop(self) -> str:
        """SIGTERM (a clean stop, as Ctrl-C); everything it said after the banner."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        out = []
        while True:
            line = self._lines.get(timeout=30)
            if line is None:
                return "".join(out)
            out.append(line)


def run_controller(command: str, tmp_path: Path, duration_s: float) -> tuple[Any, str]:
    """``command`` (an agpt-controller line) as written, with this box's budgets and a short
    duration; the process and a report for assertion messages."""
    words = shlex.split(command)
    assert words[0] == "agpt-controller", command
    if "--duration" in words:
        i = words.index("--duration")
        del words[i : i + 2]
    cfg = tmp_path / "shared_box.toml"
    cfg.write_text(SHARED_BOX_TOML)
    args = [*words[1:], "--config", str(cfg), "--duration", f"{duration_s:g}"]
    proc = subprocess.run(
        [_command("agpt-controller"), *args],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
    )
    return proc, f"command: {command}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"


def heaviest_held_g(emulator_said: str) -> float:
    m = re.search(r"heaviest mass held ([0-9.]+) g", emulator_said)
    return float(m.group(1)) if m else 0.0


def object_mass_g(name: str) -> float:
    from agpt.sim.catalog import find_object

    return float(find_object("test", name).mass_g)


def test_the_printed_command_lifts_and_pours_the_milk_bottle(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    links = tmp_path / "L"
    emu = Emulator(["--links", str(links), "--object", "milk_bottle", "--pour", "15"], tmp_path)
    try:
        line = emu.command
        assert f"--arm-port {links / 'arm'}" in line and "--max-force-n 20" in line, line
        assert any("force scale: 20 N" in b for b in emu.banner), emu.banner
        proc, report = run_controller(line, tmp_path, duration_s=9.0)
    finally:
        said = emu.stop()
    report += f"\nemulator:\n{''.join(emu.banner)}{said}"
    assert proc.returncode == 0, report
    assert "lift -> hold" in proc.stdout and "outcome: fault" not in proc.stdout, report
    # Lifted (the controller moved the arm over the link) and poured into while carried.
    lifts = [float(m) for m in re.findall(r"lift +([0-9.]+) mm", said)]
    assert lifts and max(lifts) >= 15.0, report
    assert re.search(r"water +[1-9][0-9.]* g +carried", said), report
    assert heaviest_held_g(said) > object_mass_g("milk_bottle") + 10.0, report
    assert "modbus" in said and "framed" not in said


def test_a_run_that_never_sees_the_load_does_not_say_holding(tmp_path: Path) -> None:
    """The lab's arm program (no arm link) lifts once both pads squeeze 1 N; a controller on
    the plain profile's 40 N placeholder grips the milk bottle with half the force it means
    (0.5-0.6 N), so the arm never lifts: the outcome says the load never came on."""
    pytest.importorskip("mujoco")
    links = tmp_path / "L"
    emu = Emulator(["--links", str(links), "--object", "milk_bottle", "--arm", "program"], tmp_path)
    try:
        line = emu.command.replace("--max-force-n 20", "--max-force-n 40")
        assert "--arm-port" not in line and "--max-force-n 40" in line, line
        proc, report = run_controller(line, tmp_path, duration_s=6.0)
    finally:
        said = emu.stop()
    report += f"\nemulator:\n{said}"
    assert "lifting" not in said, report  # the rig's arm program never started the lift
    assert proc.returncode == 0, report
    assert "outcome: no_load" in proc.stdout, report
    assert "outcome: holding" not in proc.stdout, report
    assert "pads never felt the object's weight" in proc.stdout, report
    summary = json.loads(next((tmp_path / "runs").glob("hw_*.summary.json")).read_text())
    assert summary["outcome"] == "no_load"


def doc_command_pairs() -> list[tuple[str, str]]:
    """Every fenced block of docs/hardware.md with an agpt-emulate line and an agpt-controller
    line (continuations joined, comments dropped)."""
    blocks: list[list[str]] = []
    inside = False
    for line in HARDWARE_MD.read_text().splitlines():
        if line.startswith("```"):
            inside = not inside
            if inside:
                blocks.append([])
        elif inside:
            blocks[-1].append(line)
    pairs = []
    for block in blocks:
        lines = "\n".join(block).replace("\\\n", " ").splitlines()
        cmds = [re.sub(r"\s+#.*$", "", ln).strip() for ln in lines]
        emu = [c for c in cmds if c.startswith("agpt-emulate ")]
        ctl = [c for c in cmds if c.startswith("agpt-controller ")]
        if emu and ctl:
            pairs.append((emu[0], ctl[0]))
    return pairs


PAIRS = doc_command_pairs()


def test_docs_have_command_pairs() -> None:
    assert len(PAIRS) >= 3, PAIRS
    # Both protocols. Not hold-only (--no-adapt): on the hardware path the initial grasp alone
    # carries the wine bottle only sometimes (docs/hardware.md, §5).
    assert any("eg2-4b1" in c for _, c in PAIRS) and any("eg2-4c2" in c for _, c in PAIRS)


@pytest.mark.parametrize("pair", PAIRS, ids=[f"pair{i}" for i in range(len(PAIRS))])
def test_docs_hardware_commands_do_what_they_say(pair: tuple[str, str], tmp_path: Path) -> None:
    """Run as written (the links directory moved into the test's own, a short duration): the
    object is grasped, lifted over the arm link and carried to the end of the run."""
    pytest.importorskip("mujoco")
    emulate, controller = (c.replace("/tmp/agpt", str(tmp_path / "agpt")) for c in pair)
    emu = Emulator(shlex.split(emulate)[1:], tmp_path)
    try:
        # The documented controller line is the printed one, device for device.
        printed = set(shlex.split(emu.command)) - {"--slave-id", "1"}
        written = set(shlex.split(controller))
        assert printed <= written, f"printed: {emu.command}\ndocumented: {controller}"
        proc, report = run_controller(controller, tmp_path, duration_s=7.0)
    finally:
        said = emu.stop()
    report += f"\nemulator:\n{said}"
    assert proc.returncode == 0, report
    assert "outcome: holding" in proc.stdout, report
    assert "lift -> hold" in proc.stdout, report
    assert re.search(r"lift +[1-9][0-9.]* mm .* carried", said), report
    name = re.search(r"--object (\S+)", emulate)
    assert name is not None, emulate
    assert heaviest_held_g(said) >= object_mass_g(name.group(1)), report


def test_a_hardware_path_run_replays_with_identical_commands(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The printed command's run (the gripper behind its I/O thread, the tactile reader, the
    arm link; placed at 4 s) replays from its log alone: the states age, the frames' receive
    times and the backend's clock are in it, the gripper's force scale in meta.json."""
    pytest.importorskip("mujoco")
    from agpt.cli import replay

    emu = Emulator(["--links", str(tmp_path / "L"), "--object", "wine_bottle"], tmp_path)
    try:
        proc, report = run_controller(emu.command + " --release-at 4", tmp_path, duration_s=8.0)
    finally:
        said = emu.stop()
    report += f"\nemulator:\n{said}"
    assert proc.returncode == 0, report
    assert "outcome: placed" in proc.stdout, report
    (log,) = [p for p in (tmp_path / "runs").glob("hw_*") if p.is_dir()]
    meta = json.loads((log / "meta.json").read_text())
    rec = meta["controller"]
    assert rec["gripper"] == {"profile": "eg2-4c2", "max_force_n": 20.0, "stroke_mm": 70.0}
    assert rec["object_width_mm"] == 48.0 and rec["release_tick"] is not None
    assert meta["episodes"][0]["frames"] == meta["counts"]["frames"] > 300
    capsys.readouterr()
    assert replay.main([str(log)]) == 0, capsys.readouterr().out
    out = capsys.readouterr().out
    assert "commands differ from the recorded run: 0" in out and "outcome: placed" in out, out
