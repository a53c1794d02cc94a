"""The whole hardware path over the EG2-4B1's framed protocol: the controller with the real drivers
(EG2FrameGripper via open_gripper, SerialTactileSensor) against the MuJoCo simulator behind the
emulated EG2-4B1 (SimRig with profile eg2-4b1), compared with the same grasp over Modbus RTU; a
fault bit in the run state leading to the configured fault behaviour; and agpt-controller
--profile eg2-4b1 against agpt-emulate --profile eg2-4b1, both as processes.

Outcomes are asserted (states, what reached the device, what the simulator did), never timings.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agpt.hardware import open_gripper
from agpt.hardware.eg2 import EG2Config
from agpt.hardware.profiles import EG2_4B1, EG2_4C2, DeviceProfile
from agpt.hardware.tactile import SerialTactileSensor

pytestmark = [pytest.mark.sim, pytest.mark.slow]

#: Driver timing for the emulated link on a loaded 2-core box (as the Modbus e2e tests use). The
#: driver is called from the loop directly (no I/O thread), as the Modbus e2e tests do: the
#: subject is the transport; agpt-controller's own path is the CLI test below.
DRIVER = EG2Config(attempt_timeout_s=0.25, retries=1, call_budget_s=0.6, connect_budget_s=3.0)
WATCHDOG_MS = 300.0
RUN_TIMEOUT_S = 25.0
GRASP_SEQUENCE = ["idle", "approach", "closing", "initial_grasp", "lift", "hold"]
#: The comparison: the milk bottle, water poured from 0.2 s after the lift at 40 g/s, hold only,
#: until it drops (the rig lifts once each pad presses 0.5 N: the milk bottle's hold is ~0.8 N).
COMPARE = {
    "object_name": "milk_bottle",
    "pour_g_s": 40.0,
    "pour_delay_s": 0.2,
    "steady_force_n": 0.5,
}


@pytest.fixture(scope="module")
def engine() -> Any:
    from agpt.control.episode import load_engine

    return load_engine()


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Any]]:
    pytest.importorskip("mujoco")
    from agpt.rigs.sim_rig import RigConfig, SimRig

    rigs: list[SimRig] = []

    def factory(profile: DeviceProfile = EG2_4B1, **changes: Any) -> SimRig:
        rig = SimRig(RigConfig(profile=profile, **changes))
        rigs.append(rig)
        return rig.start()

    try:
        yield factory
    finally:
        for rig in rigs:
            rig.close()
        for rig in rigs:
            assert not rig.running


def controller_config(**changes: Any) -> Any:
    """Hold only (the shipped placeholder models' adaptation is not meaningful), the CI watchdog,
    and the opening-set-point hold where the configuration has a choice: the comparison is of the
    transport, the grip is set by the initial grasp's opening on both."""
    from agpt.control.config import ControllerConfig

    changes.setdefault("adapt", False)
    names = {f.name for f in dataclasses.fields(ControllerConfig)}
    if "grip_mode" in names:
        changes.setdefault("grip_mode", "opening")
    return ControllerConfig(watchdog_ms=WATCHDOG_MS, **changes)


class Run:
    """One grasp on the rig through open_gripper(profile), the driver called by the loop; tracks
    the heaviest mass held intact after the lift (simulator truth)."""

    def __init__(
        self,
        rig: Any,
        engine: Any,
        cfg: Any,
        until: Callable[[Any], bool],
        inject: Callable[[], None] | None = None,
        inject_when: Callable[[Any], bool] | None = None,
    ) -> None:
        from agpt.control.backend import FixedArm, HardwareBackend
        from agpt.control.loop import Controller

        self.rig = rig
        self.gripper = open_gripper(
            rig.gripper_port, rig.host_profile, config=DRIVER, connect=False
        )
        tactile = SerialTactileSensor(rig.tactile_port, baudrate=921600)
        backend = HardwareBackend(self.gripper, tactile, FixedArm())
        self.ctrl = ctrl = Controller(
            backend,
            engine,
            cfg,
            object_width_mm=rig.object_width_mm,
            max_ticks=int(RUN_TIMEOUT_S * cfg.rate_hz) + 16,
        )
        self.held_g = 0.0
        self.inject_tick: int | None = None

        def on_tick(c: Any) -> None:
            t = rig.truth()
            if rig.phase == "lifted" and t.grasped and not t.dropped:
                self.held_g = max(self.held_g, t.mass_g)
            if inject is not None and inject_when is not None and self.inject_tick is None:
                fire = inject_when(c)
                if fire:
                    inject()
                    self.inject_tick = c.tick_index

        ctrl.on_tick.append(on_tick)
        try:
            self.summary = ctrl.run(RUN_TIMEOUT_S, stop=until)
        finally:
            backend.close()
        self.cols = ctrl.log.columns()

    def states(self) -> list[str]:
        from agpt.control.states import STATE_CODES

        names = {code: s.value for s, code in STATE_CODES.items()}
        out: list[str] = []
        for code in self.cols["fsm.state"]:
            name = names[int(code)]
            if not out or out[-1] != name:
                out.append(name)
        return out

    def grasp_opening(self) -> int:
        """The opening INITIAL_GRASP sent (what sets the hold's squeeze)."""
        k = self.first_tick("initial_grasp")
        return int(self.cols["action.opening"][k])

    def first_tick(self, state: str) -> int:
        from agpt.control.states import STATE_CODES, State

        hits = np.flatnonzero(self.cols["fsm.state"] == STATE_CODES[State(state)])
        assert hits.size, f"{state} never reached: {self.states()}"
        return int(hits[0])


def dropped_or_lifted_for(rig: Any, seconds: float) -> Callable[[Any], bool]:
    def stop(c: Any) -> bool:
        up = rig.lifted_at_s
        return bool(rig.truth().dropped) or (up is not None and time.monotonic() - up >= seconds)

    return stop


def in_fault_for(seconds: float) -> Callable[[Any], bool]:
    from agpt.control.states import State

    def stop(c: Any) -> bool:
        if c.state is not State.FAULT:
            return False
        return bool(c.tick_index - c.fsm.history[-1].tick >= c.cfg.ticks(seconds))

    return stop


def test_same_grasp_over_both_protocols(make_rig: Callable[..., Any], engine: Any) -> None:
    """The same grasp over Modbus RTU and over the EG2-4B1 protocol: the same states and outcome
    every run, and the same held mass (within 10 %) for the same initial grasp.

    Both close on the object with the EG2-4B1's least force threshold (50; the shipped
    close_force 40 is raised to it on that protocol). Runs are real time, so which tick sees the
    contact varies, and with it the initial grasp's opening by a unit or two either way, on
    either protocol; one unit moves the milk bottle's hold by ~7-12 %, and two may leave it too
    loose to lift at all (0 g held). So the outcomes, the states and the held masses are compared
    per initial grasp opening, over interleaved pairs of runs until an opening has come up on
    both (at most 5 pairs)."""
    held: dict[str, dict[int, list[float]]] = {EG2_4C2.name: {}, EG2_4B1.name: {}}
    outcomes: dict[int, set[bool]] = {}
    states: dict[int, set[tuple[str, ...]]] = {}
    for _ in range(5):
        for profile in (EG2_4C2, EG2_4B1):
            rig = make_rig(profile, **COMPARE)
            cfg = controller_config(close_force=EG2_4B1.force_range[0])
            run = Run(rig, engine, cfg, until=dropped_or_lifted_for(rig, 8.0))
            assert run.states()[: len(GRASP_SEQUENCE)] == GRASP_SEQUENCE, run.summary.format()
            assert run.summary.fault_reason == "", (profile.name, run.summary.format())
            assert rig.setpoint_writes(), profile.name  # commands reached the device
            assert rig.error is None
            opening = run.grasp_opening()
            held[profile.name].setdefault(opening, []).append(run.held_g)
            outcomes.setdefault(opening, set()).add(rig.truth().dropped)
            states.setdefault(opening, set()).add(tuple(run.states()))
            if profile is EG2_4B1:
                counters = run.gripper.counters  # type: ignore[attr-defined]
                assert counters["refusals"] == 0, counters
            rig.close()
        common = sorted(set(held[EG2_4C2.name]) & set(held[EG2_4B1.name]))
        lifted = [o for o in common if min(held[EG2_4C2.name][o] + held[EG2_4B1.name][o]) > 0]
        if lifted and sum(len(v) for v in held[EG2_4C2.name].values()) >= 2:
            break
    figures = "held (g) by initial grasp opening: " + "; ".join(
        f"{name} " + ", ".join(f"{o}: {[round(x, 1) for x in v]}" for o, v in sorted(d.items()))
        for name, d in held.items()
    )
    print(figures)
    assert lifted, figures  # an opening that lifted the bottle came up on both protocols
    for o in common:
        # The same initial grasp: the same outcome and states on both protocols, every run
        # (one too loose to lift it, 0 g on both, counts too).
        assert len(outcomes[o]) == 1 and len(states[o]) == 1, (o, figures)
        m = float(np.mean(held[EG2_4C2.name][o]))
        b = float(np.mean(held[EG2_4B1.name][o]))
        # Within 10 % (the hardware-path comparison's own tolerance): real-time runs at the same
        # opening have held 55.3 / 58.4 g and 66.9 / 62.9 g on a quiet machine (5.7 %, 6.0 %).
        assert abs(b - m) <= 0.10 * m or max(m, b) == 0.0, figures


def test_fault_bit_drives_the_controller_into_fault(
    make_rig: Callable[..., Any], engine: Any
) -> None:
    from agpt.control.states import State

    for on_fault in ("hold", "open"):
        rig = make_rig(EG2_4B1)
        run = Run(
            rig,
            engine,
            controller_config(on_fault=on_fault),
            until=in_fault_for(0.3),
            inject=lambda rig=rig: rig.inject_device_fault(0x04),  # over current
            inject_when=lambda c: c.state in (State.HOLD, State.ADAPT),
        )
        s = run.summary
        assert s.outcome == "fault" and "fault code 4" in s.fault_reason, s.format()
        c = run.cols
        k = run.first_tick("fault")
        assert run.inject_tick is not None and k > run.inject_tick
        assert np.all(c["observation.error_code"][: run.inject_tick + 1] == 0)
        assert np.all(c["observation.error_code"][k:] == 4)  # the bit, as read_state() gave it
        t_fault = float(c["timestamp"][k])
        after = [cmd for cmd in list(rig.slave.command_log) if cmd.t_s >= t_fault]
        codes = EG2_4B1.commands
        if on_fault == "hold":
            assert np.all(c["action.sent"][k:] == 0)
            # Nothing but the disconnect's stop reached the device after the fault.
            assert [cmd.cmd for cmd in after] == [codes.stop], after
            assert rig.truth().grasped
        else:
            # The fault tick asks to open: the open request goes on the wire at once. The
            # emulated device refuses motion while a fault is latched (whether a unit opens is on
            # the device checklist), so the command fails as a typed error and is not marked sent.
            assert c["action.opening"][k] == 1000
            assert [(cmd.cmd, cmd.accepted) for cmd in after][:1] == [(codes.open, False)], after
            assert rig.slave.stats.refusals >= 1


def _emulate(args: list[str], tmp_path: Path) -> tuple[subprocess.Popen[str], str, str]:
    """agpt-emulate as a process; returns it, the controller command line it printed and the
    banner before it."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "agpt.cli.emulate", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    assert proc.stdout is not None
    lines = []
    for _ in range(200):  # the banner is a dozen lines; bounded by a count, not a clock
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.strip().startswith("agpt-controller --backend hw"):
            return proc, line.strip(), "".join(lines)
    proc.kill()
    raise AssertionError("agpt-emulate printed no controller command:\n" + "".join(lines))


def test_cli_against_agpt_emulate(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    links = tmp_path / "links"
    emulate, line, banner = _emulate(
        ["--profile", "eg2-4b1", "--object", "wine_bottle", "--links", str(links),
         "--status-every", "0", "--duration", "120"],
        tmp_path,
    )  # fmt: skip
    try:
        assert "EG2-4B1 framed, profile eg2-4b1" in banner, banner
        assert "--profile eg2-4b1" in line and f"--gripper-port {links / 'gripper'}" in line
        cfg = tmp_path / "ctrl.toml"
        cfg.write_text(f"[controller]\nwatchdog_ms = {WATCHDOG_MS}\n")
        out = tmp_path / "runs"
        # The shipped controller (the grip law from the lift on): hold-only, the initial grasp's
        # opening alone pressed the wine bottle with 1.1 N, at the rig's 1 N "squeezed" mark, and
        # one unit wider (which tick sees the contact varies) left the rig waiting to lift.
        args = [
            *line.split()[1:],
            "--gripper-timeout-ms", "250", "--gripper-retries", "1", "--gripper-budget-ms", "600",
            "--max-force-n", "20",
            "--duration", "5", "--config", str(cfg), "--out", str(out),
        ]  # fmt: skip
        proc = subprocess.run(
            [sys.executable, "-m", "agpt.cli.controller", *args],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
        )
        report = f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
        assert proc.returncode == 0, report
        assert "outcome: holding" in proc.stdout, report
        assert "transitions: " + " -> ".join(GRASP_SEQUENCE) in proc.stdout, report
        summary = json.loads(next(out.glob("hw_*.summary.json")).read_text())
        assert summary["outcome"] == "holding"
    finally:
        emulate.send_signal(signal.SIGTERM)
        try:
            rest, _ = emulate.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            emulate.kill()
            rest, _ = emulate.communicate()
    assert emulate.returncode == 0, rest
    # The emulator saw the framed protocol: requests, no bad sums; the object was lifted.
    assert "lift:" in rest and "bad-CRC requests" in rest, rest
    assert " 0 bad-CRC requests" in rest, rest
    assert not links.exists() or not any(links.iterdir())
    with contextlib.suppress(OSError):
        os.rmdir(links)
