"""End to end on the hardware path: the controller with the real drivers (EG2Gripper over Modbus
RTU, SerialTactileSensor) against the MuJoCo simulator behind emulated devices on ptys (SimRig),
and injected faults leading to the configured fault behaviour, visible in the run log.

Every run asserts outcomes (states reached, what went over the wire, what the sim did), never
exact timings. Timeouts are generous: the 2-core CI box is shared, and a thread can wait tens of
milliseconds for a core (see E2E_DRIVER and E2E_CONFIG).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agpt.hardware.eg2 import EG2Config, EG2Gripper
from agpt.hardware.emulated.faults import FaultConfig, FaultInjector
from agpt.hardware.link import GripperLink, LinkConfig
from agpt.hardware.tactile import SerialTactileSensor

# The controller and the rig are imported inside the fixtures / tests that need them, so that the
# fault-injector unit test below runs without the simulator.

#: Driver timing for the emulated link on a loaded CI box: long attempts, the shipped retry count.
#: (The shipped default, 15 ms per attempt and a 30 ms budget, is sized for a dedicated lab PC; a
#: pty round trip here is ~4 ms but occasionally 50-100 ms when the box is busy.)
E2E_DRIVER = EG2Config(attempt_timeout_s=0.25, retries=1, call_budget_s=0.6, connect_budget_s=3.0)
#: Watchdog well above any scheduling stall seen here, still short enough for quick fault tests.
WATCHDOG_MS = 300.0
#: Upper bound on one whole run (the runs stop much earlier, when their condition is met).
RUN_TIMEOUT_S = 20.0

GRASP_SEQUENCE = ["idle", "approach", "closing", "initial_grasp", "lift", "hold"]


# -------------------------------------------------------------------------------------------------
# Fixtures and helpers
# -------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def engine() -> Any:
    from agpt.control.episode import load_engine

    return load_engine()


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Any]]:
    """Factory for started rigs; every rig is closed (threads joined, ptys closed) afterwards."""
    pytest.importorskip("mujoco")
    from agpt.rigs.sim_rig import RigConfig, SimRig

    rigs: list[SimRig] = []

    def factory(gripper_faults: FaultConfig | None = None, **changes: Any) -> SimRig:
        rig = SimRig(RigConfig(**changes), gripper_faults=gripper_faults)
        rigs.append(rig)
        return rig.start()

    try:
        yield factory
    finally:
        for rig in rigs:
            rig.close()
        for rig in rigs:
            assert not rig.running


#: The gripper-state staleness limit for tests that are not about the link budget: other jobs on
#: this 2-core box stall threads for 100-650 ms (the CI soak uses the same figure).
SHARED_BOX_STALE_MS = 700.0
#: The tactile watchdog for tests that are about neither stream's budget (the gripper link's
#: budget, the same pour): a 340 ms stall under the full suite at load 5 faulted them.
SHARED_BOX_WATCHDOG_MS = 1000.0


def controller_config(**changes: Any) -> Any:
    """The shipped configuration with the CI watchdog. With adaptation by default: the
    demonstrated grasp holds 1.1-1.4x the empty minimum, and without the lift's extra grip and
    the slip reaction a wine bottle lifted over the link slid out (50 mm) on a quiet machine."""
    from agpt.control.config import ControllerConfig

    changes.setdefault("adapt", True)
    changes.setdefault("watchdog_ms", WATCHDOG_MS)
    return ControllerConfig(**changes)


class Run:
    """One grasp on the rig, with the devices built as ``agpt.cli.controller._run_hw`` builds
    them (EG2Gripper at 115200 baud, slave 1; SerialTactileSensor at 921600; FixedArm)."""

    def __init__(
        self,
        rig: Any,
        engine: Any,
        cfg: Any,
        *,
        until: Callable[[Any], bool],
        inject: Callable[[], None] | None = None,
        inject_when: Callable[[Any], bool] | None = None,
        driver: EG2Config = E2E_DRIVER,
        link: LinkConfig | None = None,
        release: Callable[[Any], bool] | None = None,
    ) -> None:
        """``link``: the gripper behind the I/O thread (GripperLink) with these budgets, as the
        CLI runs it; an arm-link rig gets an ArmLink. ``release``: request the place when true."""
        from agpt.control.backend import FixedArm, HardwareBackend
        from agpt.control.loop import Controller
        from agpt.hardware.arm_link import ArmLink

        self.rig = rig
        self.gripper = EG2Gripper(
            rig.gripper_port,
            slave_id=1,
            baudrate=115200,
            profile=rig.host_profile,  # eg2-4c2 with the sim's 20 N scale (see sim_rig docs)
            config=driver,
        )
        self.tactile = SerialTactileSensor(rig.tactile_port, baudrate=921600)
        self.link: GripperLink | None = None
        gripper: Any = self.gripper
        if link is not None:
            gripper = self.link = GripperLink(self.gripper, link)
        # As the product builds it (control.backend.make_hw_backend): the link's staleness limit.
        arm_stale_ms = link.stale_ms if link is not None else LinkConfig().stale_ms
        arm: Any = (
            FixedArm() if rig.arm_port is None else ArmLink(rig.arm_port, stale_ms=arm_stale_ms)
        )
        self.backend = backend = HardwareBackend(gripper, self.tactile, arm)
        self.ctrl = ctrl = Controller(
            backend,
            engine,
            cfg,
            object_width_mm=rig.object_width_mm,
            max_ticks=int(RUN_TIMEOUT_S * cfg.rate_hz) + 16,
        )
        self.inject_tick: int | None = None
        self.inject_t_s: float | None = None
        if inject is not None:
            assert inject_when is not None

            def maybe_inject(c: Any) -> None:
                if self.inject_tick is None and inject_when(c):
                    inject()
                    self.inject_tick = c.tick_index  # effective from the next tick on
                    self.inject_t_s = time.monotonic()

            ctrl.on_tick.append(maybe_inject)
        if release is not None:

            def maybe_release(c: Any) -> None:
                if release(c):
                    c.request_release()

            ctrl.on_tick.append(maybe_release)
        self.t_start = time.monotonic()
        try:
            self.summary = ctrl.run(RUN_TIMEOUT_S, stop=until)
        finally:
            backend.close()
        self.wall_s = time.monotonic() - self.t_start
        self.cols = ctrl.log.columns()
        self.link_stats = self.tactile.link_stats()

    # -- the run log --

    def states(self) -> list[str]:
        """``fsm.state`` column decoded, consecutive repeats collapsed."""
        from agpt.control.states import STATE_CODES

        names = {code: s.value for s, code in STATE_CODES.items()}
        out: list[str] = []
        for code in self.cols["fsm.state"]:
            name = names[int(code)]
            if not out or out[-1] != name:
                out.append(name)
        return out

    def first_tick(self, state: str) -> int:
        from agpt.control.states import STATE_CODES, State

        hits = np.flatnonzero(self.cols["fsm.state"] == STATE_CODES[State(state)])
        assert hits.size, f"{state} never reached: {self.states()}"
        return int(hits[0])

    def sent_commands(self) -> list[tuple[int, int, int]]:
        c = self.cols
        rows = np.flatnonzero(c["action.sent"] == 1)
        return [
            (int(c["action.opening"][k]), int(c["action.speed"][k]), int(c["action.force"][k]))
            for k in rows
        ]


def collapse(seq: list[Any]) -> list[Any]:
    """Consecutive duplicates removed (a retried write the slave executed twice is one command)."""
    return [x for i, x in enumerate(seq) if i == 0 or seq[i - 1] != x]


def is_subsequence(part: list[Any], whole: list[Any]) -> bool:
    """``part`` appears in ``whole`` in order (not necessarily contiguously)."""
    it = iter(whole)
    return all(any(x == y for y in it) for x in part)


def holding() -> Callable[[Any], bool]:
    from agpt.control.states import State

    return lambda c: c.state in (State.HOLD, State.ADAPT)


def lifted_and_holding(rig: Any) -> Callable[[Any], bool]:
    from agpt.control.states import State

    return lambda c: rig.phase == "lifted" and c.state in (State.HOLD, State.ADAPT)


def lifted_for(rig: Any, seconds: float) -> Callable[[Any], bool]:
    """The controller holds and the rig's arm has been up for ``seconds`` (states, not time
    alone: on a busy box the loop may still be settling the grasp when the rig lifts)."""
    from agpt.control.states import State

    def stop(c: Any) -> bool:
        up = rig.lifted_at_s
        return (
            up is not None
            and time.monotonic() - up >= seconds
            and c.state in (State.HOLD, State.ADAPT)
        )

    return stop


def in_fault_for(seconds: float) -> Callable[[Any], bool]:
    from agpt.control.states import State

    def stop(c: Any) -> bool:
        if c.state is not State.FAULT:
            return False
        entered = c.fsm.history[-1].tick
        return bool(c.tick_index - entered >= c.cfg.ticks(seconds))

    return stop


def assert_no_motion_after(run: Run, t_fault: float) -> None:
    """Nothing but the disconnect's stop reached the gripper after the fault."""
    rig = run.rig
    p = rig.config.profile
    late = [w for w in list(rig.slave.write_log) if w.t_s >= t_fault]
    assert all(w.address == p.stop_register for w in late), late
    assert all(t < t_fault for t, _ in rig.setpoint_writes())
    assert not [d for d in list(rig.device_calls) if d.kind == "command" and d.t_s >= t_fault]


# -------------------------------------------------------------------------------------------------
# The fault injector's periodic bursts (no simulator needed)
# -------------------------------------------------------------------------------------------------


def test_crc_bursts_are_periodic_and_bounded() -> None:
    inj = FaultInjector(FaultConfig(crc_burst_len=2, crc_burst_period=5))
    msg = bytes(range(8))
    bad = [inj.process(msg) != (0.0, msg) for _ in range(20)]
    assert bad == [True, True, False, False, False] * 4
    assert inj.counts["crc"] == 8
    with pytest.raises(ValueError):
        FaultConfig(crc_burst_len=3, crc_burst_period=3)


# -------------------------------------------------------------------------------------------------
# The whole grasp
# -------------------------------------------------------------------------------------------------


@pytest.mark.sim
@pytest.mark.slow
def test_grasp_end_to_end(make_rig: Callable[..., Any], engine: Any) -> None:
    rig = make_rig(pour_g_s=25.0, pour_delay_s=0.2)
    z0 = rig.truth().object_pos_m[2]
    # With adaptation: the demonstrated grasp holds 1.1-1.4x the empty minimum, so water poured
    # in needs the grip to follow it.
    run = Run(rig, engine, controller_config(adapt=True), until=lifted_for(rig, 0.8))
    s = run.summary

    # The grasp sequence, in the summary and in the run log.
    assert s.outcome == "holding", s.format()
    assert s.fault_reason == ""
    seen = [s.transitions[0].source.value, *[t.dest.value for t in s.transitions]]
    assert seen[: len(GRASP_SEQUENCE)] == GRASP_SEQUENCE, s.format()
    assert set(seen[len(GRASP_SEQUENCE) :]) <= {"hold", "adapt"}, s.format()
    assert run.states()[: len(GRASP_SEQUENCE)] == GRASP_SEQUENCE

    # The run log has the ticks, with real data from both devices.
    c = run.cols
    assert s.ticks == run.ctrl.log.n > 100
    assert np.all(np.diff(c["timestamp"]) > 0)
    assert np.all(c["observation.error_code"] == 0)
    seq = c["observation.tactile_seq"].astype(np.int64)
    assert np.all(np.diff(seq) >= 0) and seq[-1] - seq[0] > 0.8 * s.ticks
    assert c["observation.opening"][0] >= 990  # the sim's fingers start open
    assert c["observation.opening"].min() < rig.world.gripper.mm_to_opening(rig.object_width_mm)
    hold = run.first_tick("hold")
    pads = c["observation.tactile"].astype(np.float64).sum(axis=1)
    assert pads[hold:].mean() > pads[:16].mean() + 500  # the pads feel the squeeze
    assert c["observation.force_n"][hold:].max() > 1.0
    assert run.link_stats.parser.crc_errors == 0 and run.link_stats.parser.frames >= 0.8 * s.ticks

    # Every command went over Modbus: the slave executed exactly the commands the log says were
    # sent, in order, and each reached the simulated gripper.
    sent = collapse(run.sent_commands())
    assert len(sent) >= 4  # approach, closing, initial grasp, ...
    on_wire = collapse([(w.opening, w.speed, w.force) for _, w in rig.setpoint_writes()])
    assert on_wire == sent
    at_device = collapse(
        [
            (d.command.opening, d.command.speed, d.command.force)
            for d in list(rig.device_calls)
            if d.kind == "command" and d.accepted and d.command is not None
        ]
    )
    assert at_device == sent
    p = rig.config.profile
    assert {(3, a) for a in range(p.state_start, p.state_start + p.state_count)} <= set(
        rig.slave.accesses
    )
    assert rig.slave.stats.crc_errors == 0 and rig.slave.stats.exceptions == 0
    # The disconnect's stop is the last write.
    assert rig.slave.write_log[-1].address == p.stop_register

    # The rig played the arm: lifted once the squeeze was steady, then poured.
    names = [e.name for e in rig.events]
    assert names[:4] == ["start", "lift", "lifted", "pour"], rig.events
    assert 45.0 < rig.lift_height_mm() < 55.0
    truth = rig.truth()
    assert truth.grasped and not truth.dropped
    assert truth.object_pos_m[2] - z0 > 0.040  # the object went up with the arm
    assert truth.water_g > 1.0
    assert rig.error is None


@pytest.mark.sim
@pytest.mark.slow
def test_adaptation_commands_stream_over_modbus(make_rig: Callable[..., Any], engine: Any) -> None:
    """With adaptation on, ADAPT sends a rate-limited correction nearly every tick: a Modbus
    write on top of the state read, at 160 Hz. (The placeholder policy's corrections are not
    meaningful; the object may even be let go. Only the path is checked.)"""
    from agpt.control.states import State

    rig = make_rig()
    hold_tick: list[int] = []

    def until(c: Any) -> bool:
        if c.state in (State.HOLD, State.ADAPT) and not hold_tick:
            hold_tick.append(c.tick_index)
        return bool(hold_tick) and c.tick_index - hold_tick[0] >= 160

    run = Run(rig, engine, controller_config(adapt=True), until=until)
    s = run.summary
    assert run.states()[:6] == GRASP_SEQUENCE, s.format()
    assert s.outcome in ("holding", "dropped"), s.format()  # never a fault
    sent = collapse(run.sent_commands())
    assert collapse([(w.opening, w.speed, w.force) for _, w in rig.setpoint_writes()]) == sent
    if "adapt" in run.states():
        # In ADAPT a command goes over Modbus exactly when the clamped set-point changed.
        k = run.first_tick("adapt")
        cmd = run.cols["action.opening"][k - 1 :]
        changed = np.diff(cmd) != 0
        assert np.array_equal(
            run.cols["action.sent"][k:][changed] == 1, np.ones(changed.sum(), bool)
        )


@pytest.mark.sim
@pytest.mark.slow
def test_cli_against_the_rig(make_rig: Callable[..., Any], tmp_path: Path) -> None:
    rig = make_rig()
    cfg = tmp_path / "ctrl.toml"
    cfg.write_text(f"[controller]\nwatchdog_ms = {WATCHDOG_MS}\n")
    out = tmp_path / "runs"
    args = [
        "--backend", "hw",
        "--gripper-port", rig.gripper_port,
        "--tactile-port", rig.tactile_port,
        "--profile", "eg2-4c2",
        # The emulated link on a shared 2-core CI box: generous driver timing.
        "--gripper-timeout-ms", "250", "--gripper-retries", "1", "--gripper-budget-ms", "600",
        "--max-force-n", f"{rig.host_profile.max_force_n:g}",
        "--object-width-mm", f"{rig.object_width_mm:g}",
        "--duration", "5",
        "--no-adapt",
        "--config", str(cfg),
        "--out", str(out),
    ]  # fmt: skip
    proc = subprocess.run(
        [sys.executable, "-m", "agpt.cli.controller", *args],
        capture_output=True,
        text=True,
        timeout=90,
        cwd=tmp_path,
    )
    report = f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert proc.returncode == 0, report
    assert "outcome: holding" in proc.stdout, report
    assert "transitions: " + " -> ".join(GRASP_SEQUENCE) in proc.stdout, report
    assert "fault:" not in proc.stdout, report
    runs = sorted(out.glob("hw_*.summary.json"))
    assert len(runs) == 1, report
    stem = runs[0].name.removesuffix(".summary.json")
    for name in (stem, f"{stem}.summary.json", f"{stem}.png"):
        assert (out / name).exists(), report
        assert f"wrote {out / name}" in proc.stdout
    summary = json.loads(runs[0].read_text())
    assert summary["outcome"] == "holding"
    assert [t["to"] for t in summary["transitions"]][:5] == GRASP_SEQUENCE[1:]

    import pyarrow.parquet as pq

    table = pq.read_table(out / stem / "data.parquet")
    assert table.num_rows == summary["ticks"] > 100
    log = table.select(["action.sent", "action.opening", "action.speed", "action.force"])
    rows = zip(*(log.column(i).to_pylist() for i in range(4)), strict=True)
    sent = collapse([(o, v, f) for flag, o, v, f in rows if flag == 1])
    assert len(sent) >= 4
    # The CLI runs the gripper I/O on its own thread, newest command first: every command on the
    # wire is one the log says was sent, in order, and the last one sent reached the device; the
    # ones replaced by a newer one before their turn are counted, not lost silently.
    on_wire = collapse([(w.opening, w.speed, w.force) for _, w in rig.setpoint_writes()])
    assert is_subsequence(on_wire, sent) and on_wire[-1] == sent[-1]
    link = summary["link"]["gripper"]
    assert link["writes"] >= len(on_wire) and link["misses"] == 0
    assert summary["link"]["last_command"] == "stop sent"
    # Every read and write the link counted reached the device (how many reads the I/O thread
    # fits into a tick depends on the machine's load: at load 7 here, one every other tick).
    assert link["reads"] > 0
    assert rig.slave.stats.requests >= link["reads"] + link["writes"]
    assert rig.slave.write_log[-1].address == rig.config.profile.stop_register
    assert rig.error is None


# -------------------------------------------------------------------------------------------------
# Injected faults -> the configured fault behaviour, visible in the run log
# -------------------------------------------------------------------------------------------------


@pytest.mark.sim
@pytest.mark.slow
def test_tactile_silence_faults_and_holds(make_rig: Callable[..., Any], engine: Any) -> None:
    rig = make_rig()
    z0 = rig.truth().object_pos_m[2]
    cfg = controller_config()
    assert cfg.on_fault == "hold"  # the shipped default
    run = Run(
        rig,
        engine,
        cfg,
        until=in_fault_for(0.5),
        inject=rig.silence_tactile,
        inject_when=lifted_and_holding(rig),
    )
    s = run.summary
    assert run.inject_tick is not None, s.format()
    assert s.outcome == "fault", s.format()
    assert "tactile stream stale" in s.fault_reason, s.fault_reason
    assert s.transitions[-1].dest.value == "fault" and s.transitions[-1].detail == s.fault_reason

    # In the run log: FAULT from the detection on, not before the watchdog could have fired, the
    # tactile sequence frozen, and nothing sent to the gripper.
    c = run.cols
    k = run.first_tick("fault")
    assert k > run.inject_tick
    assert run.states()[-1] == "fault" and run.states()[:6] == GRASP_SEQUENCE
    assert run.inject_t_s is not None
    t_fault = float(c["timestamp"][k])
    # The watchdog waited for the stream to go stale (the bound allows for the last frame before
    # the silence having been late itself).
    assert t_fault - run.inject_t_s >= 0.5 * WATCHDOG_MS / 1000.0
    assert np.all(c["action.sent"][k:] == 0)
    assert np.unique(c["observation.tactile_seq"][k:]).size == 1
    assert rig.tactile_faults.counts["silence"] > 0
    assert_no_motion_after(run, t_fault)

    # The object stays held, in the air.
    time.sleep(0.3)
    truth = rig.truth()
    assert truth.grasped and not truth.dropped
    assert truth.object_pos_m[2] - z0 > 0.040


@pytest.mark.sim
@pytest.mark.slow
def test_device_fault_code_faults_with_the_code(make_rig: Callable[..., Any], engine: Any) -> None:
    rig = make_rig()
    run = Run(
        rig,
        engine,
        controller_config(watchdog_ms=SHARED_BOX_WATCHDOG_MS),
        until=in_fault_for(0.3),
        inject=lambda: rig.inject_device_fault(3),
        inject_when=holding(),
    )
    s = run.summary
    assert s.outcome == "fault", s.format()
    assert "fault code 3" in s.fault_reason, s.fault_reason
    c = run.cols
    k = run.first_tick("fault")
    assert run.inject_tick is not None and k > run.inject_tick
    assert np.all(c["observation.error_code"][: run.inject_tick + 1] == 0)
    assert np.all(c["observation.error_code"][k:] == 3)
    assert np.all(c["action.sent"][k:] == 0)
    assert_no_motion_after(run, float(c["timestamp"][k]))
    assert rig.truth().grasped


@pytest.mark.sim
@pytest.mark.slow
def test_on_fault_open_opens_the_gripper(make_rig: Callable[..., Any], engine: Any) -> None:
    rig = make_rig()
    run = Run(
        rig,
        engine,
        controller_config(on_fault="open"),
        until=in_fault_for(0.8),
        inject=rig.silence_tactile,
        inject_when=lifted_and_holding(rig),
    )
    s = run.summary
    assert s.outcome == "fault" and "tactile stream stale" in s.fault_reason, s.format()
    c = run.cols
    k = run.first_tick("fault")
    # The fault tick sends "open" and the log shows the fingers opening.
    assert c["action.sent"][k] == 1 and c["action.opening"][k] == 1000
    opening = c["observation.opening"]
    assert opening[k:].max() > opening[k] + 100
    # It went over the wire and reached the simulated gripper.
    t_fault = float(c["timestamp"][k])
    assert collapse([w.opening for t, w in rig.setpoint_writes() if t >= t_fault]) == [1000]
    assert collapse(
        [
            d.command.opening
            for d in list(rig.device_calls)
            if d.kind == "command" and d.t_s >= t_fault and d.command is not None
        ]
    ) == [1000]
    # The object is let go.
    assert rig.wait_for(lambda r: not r.truth().grasped, timeout_s=5.0)


@pytest.mark.sim
@pytest.mark.slow
def test_crc_bursts_are_survived_by_the_retries(make_rig: Callable[..., Any], engine: Any) -> None:
    # One bad reply in every three, from the first request on; the driver's single retry (the
    # shipped retry count) absorbs each one.
    rig = make_rig(gripper_faults=FaultConfig(crc_burst_len=1, crc_burst_period=3))
    run = Run(
        rig,
        engine,
        controller_config(watchdog_ms=SHARED_BOX_WATCHDOG_MS),
        until=lifted_for(rig, 0.3),
    )
    s = run.summary
    assert s.outcome == "holding" and s.fault_reason == "", s.format()
    assert run.states()[:6] == GRASP_SEQUENCE
    n_bad = rig.gripper_faults.counts["crc"]
    counters = run.gripper.counters
    assert n_bad > 20
    assert counters["framing_errors"] > 0.5 * n_bad  # the rest: a timeout came first (busy box)
    assert counters["retries"] >= counters["framing_errors"]
    sent = collapse(run.sent_commands())
    assert collapse([(w.opening, w.speed, w.force) for _, w in rig.setpoint_writes()]) == sent


@pytest.mark.sim
@pytest.mark.slow
def test_persistent_crc_errors_fault_naming_the_driver_error(
    make_rig: Callable[..., Any], engine: Any
) -> None:
    rig = make_rig()
    run = Run(
        rig,
        engine,
        controller_config(watchdog_ms=SHARED_BOX_WATCHDOG_MS),
        until=in_fault_for(0.3),
        inject=lambda: rig.configure_gripper_link(crc_corrupt_p=1.0),
        inject_when=holding(),
    )
    s = run.summary
    assert s.outcome == "fault", s.format()
    assert s.fault_reason.startswith(("gripper read failed", "gripper command failed"))
    assert "bad reply from slave 1" in s.fault_reason  # FramingError, not a timeout
    assert "after 2 attempt(s)" in s.fault_reason  # bounded: 1 + retries
    assert run.gripper.counters["framing_errors"] >= 2
    c = run.cols
    k = run.first_tick("fault")
    assert np.all(c["action.sent"][k:] == 0)
    assert rig.truth().grasped


# -------------------------------------------------------------------------------------------------
# agpt-emulate
# -------------------------------------------------------------------------------------------------


@pytest.mark.sim
def test_emulate_main_prints_ports_and_stops(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("mujoco")
    from agpt.cli.emulate import main

    links = tmp_path / "links"
    rc = main(["--duration", "0.6", "--status-every", "0.2", "--links", str(links)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert out.count("/dev/pts/") >= 4  # both ports, both link targets
    assert f"--gripper-port {links / 'gripper'} --tactile-port {links / 'tactile'}" in out
    assert "--profile eg2-4c2" in out and "stopped after" in out
    assert not (links / "gripper").exists()  # removed on exit
    assert main(["--object", "no_such_object", "--duration", "0"]) == 2


# -------------------------------------------------------------------------------------------------
# Robustness: vanished ports, a noisy link, silences, and the same pour on both paths
# -------------------------------------------------------------------------------------------------


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize("which", ["gripper", "tactile"])
def test_vanished_port_faults_cleanly_through_the_cli(
    make_rig: Callable[..., Any], tmp_path: Path, which: str
) -> None:
    """The adapter is pulled mid-hold: FAULT, the log and the summary written, one line naming
    the port, exit code 3, no traceback."""
    rig = make_rig()
    port = rig.gripper_port if which == "gripper" else rig.tactile_port
    cfg = tmp_path / "ctrl.toml"
    cfg.write_text(f"[controller]\nwatchdog_ms = {WATCHDOG_MS}\n")
    out = tmp_path / "runs"
    args = [
        "--backend", "hw",
        "--gripper-port", rig.gripper_port, "--tactile-port", rig.tactile_port,
        "--profile", "eg2-4c2", "--max-force-n", f"{rig.host_profile.max_force_n:g}",
        "--object-width-mm", f"{rig.object_width_mm:g}",
        "--duration", "30", "--no-adapt", "--no-png", "--config", str(cfg), "--out", str(out),
    ]  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-m", "agpt.cli.controller", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        # The controller holds the lifted object: the rig's arm has been up for a while.
        assert rig.wait_for(
            lambda r: r.lifted_at_s is not None and time.monotonic() - r.lifted_at_s > 1.0,
            timeout_s=60.0,
        )
        rig.vanish_port(which)
        t_vanish = time.monotonic()
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    report = f"stdout:\n{stdout}\nstderr:\n{stderr}"
    assert proc.returncode == 3, report
    assert "Traceback" not in stdout + stderr, report
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"agpt-controller: {which} port {port}"), report
    assert "outcome: fault" in stdout, report
    summaries = list(out.glob("hw_*.summary.json"))
    assert len(summaries) == 1, report
    summary = json.loads(summaries[0].read_text())
    assert summary["outcome"] == "fault"
    assert port in summary["fault_reason"] and which in summary["fault_reason"]
    assert summary["transitions"][-1]["to"] == "fault"
    assert summary["link"]["disconnected"]["port"] == port
    stem = summaries[0].name.removesuffix(".summary.json")
    meta = json.loads((out / stem / "meta.json").read_text())
    assert meta["status"] == "complete"
    assert meta["info"]["link"]["disconnected"]["device"] == which
    if which == "tactile":
        # The gripper port still works: the last safe command (the stop) went out.
        assert summary["link"]["last_command"] == "stop sent"
        assert rig.slave.write_log[-1].address == rig.config.profile.stop_register
    else:
        assert summary["link"]["last_command"].startswith("none")
    # on_fault = hold: no new set-point after the port went (the FAULT tick froze the command).
    fault_wall = t_vanish + 0.5  # the fault comes within the tactile watchdog / at once
    assert not [t for t, _ in rig.setpoint_writes() if t > fault_wall]
    assert rig.error is None


@pytest.mark.sim
@pytest.mark.slow
def test_noisy_link_grasp_and_place_without_fault(
    make_rig: Callable[..., Any], engine: Any
) -> None:
    """3 % of the Modbus replies corrupted, the shipped link budgets and driver timing, the arm
    moved by the controller over the arm link: grasp, lift, hold, place, no FAULT."""
    from agpt.control.states import State

    rig = make_rig(gripper_faults=FaultConfig(crc_corrupt_p=0.03), arm="link")
    held: list[int] = []

    def release(c: Any) -> bool:
        if c.state is State.HOLD and not held:
            held.append(c.tick_index)
        return bool(held) and c.tick_index - held[0] >= c.cfg.ticks(1.0)

    run = Run(
        rig,
        engine,
        # With adaptation: the demonstrated grasp holds 1.1-1.4x the minimum, and the lift's
        # extra grip and the slip reaction are part of the shipped controller. The shared-box
        # watchdog too: this test is about the gripper's corrupted replies (a CI run once had
        # the tactile stream 301 ms stale before the grasp: a start-up garbage collection, since
        # moved before the ports open).
        controller_config(adapt=True, watchdog_ms=SHARED_BOX_WATCHDOG_MS),
        until=lambda c: False,  # ends when placed (IDLE again)
        release=release,
        # The shared-box staleness budget (as the CI soak): this test is about corrupted
        # replies, and other jobs on a 2-core box stall the emulator's thread for 300 ms+.
        link=LinkConfig(stale_ms=SHARED_BOX_STALE_MS),
        driver=EG2Config(attempt_timeout_s=0.040, retries=2, call_budget_s=0.130),
    )
    s = run.summary
    assert s.outcome == "placed", s.format()
    assert s.fault_reason == "" and "fault" not in run.states(), s.format()
    states = run.states()
    assert states[: len(GRASP_SEQUENCE)] == GRASP_SEQUENCE, s.format()
    assert states[-2:] == ["release", "idle"], s.format()
    assert set(states[len(GRASP_SEQUENCE) : -2]) <= {"hold", "adapt"}, s.format()
    assert rig.gripper_faults.counts["crc"] >= 5  # 3 % of several hundred replies
    assert run.link is not None and run.link.error is None
    gl = s.link["gripper"]
    assert gl["driver_retries"] >= 0.5 * rig.gripper_faults.counts["crc"]
    # The arm went down, up 50 mm and down again, as the controller commanded it.
    assert rig.arm_server is not None and rig.arm_server.stats.targets == 3
    assert [e.name for e in rig.events][:4] == ["start", "arm", "arm", "lift"]
    truth = rig.truth()
    assert not truth.grasped and not truth.dropped  # put down, not dropped
    # Every command on the wire is one the log says was handed over, in order; the last one
    # handed over reached the device.
    assert run.link is not None
    handed = collapse(run.sent_commands())
    written = collapse([(c.opening, c.speed, c.force) for _, c, ok in run.link.command_log if ok])
    on_wire = collapse([(w.opening, w.speed, w.force) for _, w in rig.setpoint_writes()])
    assert on_wire == written and is_subsequence(written, handed)
    assert written[-1] == handed[-1]


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize(("silenced", "faults"), [(3, False), (12, True)])
def test_gripper_silence_within_the_budget_is_ridden_through(
    make_rig: Callable[..., Any], engine: Any, silenced: int, faults: bool
) -> None:
    """Replies swallowed, counted in attempts: 3 = one failed driver call (about 120 ms at the
    shipped 40 ms attempts) is ridden through; 12 = four failed calls (480 ms or more) is longer
    than the 300 ms staleness limit and faults."""
    from agpt.control.states import State

    def attempt() -> tuple[Any, Any]:
        rig = make_rig()
        gone: list[int] = []

        def until(c: Any) -> bool:
            if c.state is State.FAULT:
                return c.tick_index - c.fsm.history[-1].tick >= c.cfg.ticks(0.3)
            if rig.gripper_faults.counts["silence"] >= silenced and not gone:
                gone.append(c.tick_index)
            return bool(gone) and c.tick_index - gone[0] >= c.cfg.ticks(1.0)

        run = Run(
            rig,
            engine,
            controller_config(watchdog_ms=SHARED_BOX_WATCHDOG_MS),  # the gripper's budget only
            until=until,
            inject=lambda: rig.gripper_faults.silence_next(silenced),
            inject_when=lifted_and_holding(rig),
            link=LinkConfig(),
            driver=EG2Config(attempt_timeout_s=0.040, retries=2, call_budget_s=0.130),
        )
        return rig, run

    # A run that ended before the silence could be injected (a stall of this shared box before
    # the lift) tested nothing: it is run again, at most twice.
    for _ in range(3):
        rig, run = attempt()
        if run.inject_tick is not None:
            break
    s = run.summary
    # Injected once the rig's arm is up and the controller holds (it ended first: say how).
    assert run.inject_tick is not None, (s.format(), [e.name for e in rig.events])
    assert rig.gripper_faults.counts["silence"] == silenced, s.format()
    gl = s.link["gripper"]
    assert gl["misses"] + gl["write_failures"] >= 1
    if faults:
        assert s.outcome == "fault", s.format()
        assert "gripper read failed: gripper" in s.fault_reason, s.fault_reason
        assert "stale" in s.fault_reason or "ticks in a row" in s.fault_reason
    else:
        assert s.outcome == "holding", s.format()
        assert gl["worst_gap_ms"] < LinkConfig().stale_ms
    assert rig.truth().grasped


#: The same pour on both paths: (object, seeds). The wine bottle is rigid and held full; the milk
#: bottle is compliant (a crush limit the grip law must find), slips as water flows in and drops
#: part-way, near the physical limit of its friction and crush force.
SAME_POUR = [("wine_bottle", (0,)), ("milk_bottle", (0, 1, 2))]


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize(("object_name", "seeds"), SAME_POUR)
def test_same_pour_on_the_hardware_and_the_simulator_path(
    make_rig: Callable[..., Any], engine: Any, object_name: str, seeds: tuple[int, ...]
) -> None:
    """Per seed: 25 g/s from 1 s after the lift, 12 s, the shipped controller with adaptation,
    the arm moved over the arm link as on the simulator; the same outcome as on the simulator
    path, and the held mass (the emulator's truth) within 10 % of it over the seeds.

    The reference is the simulator path itself, whose gripper state is of the tick's instant;
    the link's is about a Modbus round trip old, which the loop makes up for while the fingers
    close (docs/controller.md, "One tick"). The simulator path with its state as old as the
    link's (compare.LINK_STATUS_AGE_FRAMES) is printed beside it (-s)."""
    from agpt.control.config import ControllerConfig
    from agpt.control.episode import SimEpisode
    from agpt.rigs.compare import LINK_STATUS_AGE_FRAMES, simulator_run
    from agpt.sim.disturbances import Pour

    cfg = ControllerConfig(watchdog_ms=SHARED_BOX_WATCHDOG_MS)  # the same pour, not the budgets
    n_ticks = int(12.0 * cfg.rate_hz)
    sim_mass, aged_mass, hw_mass, report = [], [], [], []
    for seed in seeds:
        episode = SimEpisode(
            object_name,
            "test",
            [Pour(start_s=1.0, duration_s=60.0, rate_g_s=25.0, jitter=0.1)],
            seed=seed,
            duration_s=12.0,
        )
        sim = simulator_run(episode, cfg, engine)
        aged = simulator_run(episode, cfg, engine, LINK_STATUS_AGE_FRAMES)
        rig = make_rig(
            object_name=object_name,
            arm="link",
            pour_g_s=25.0,
            pour_delay_s=1.0,
            pour_duration_s=60.0,
            seed=seed,
        )
        run = Run(
            rig,
            engine,
            cfg,
            until=lambda c: c.tick_index >= n_ticks,
            link=LinkConfig(stale_ms=SHARED_BOX_STALE_MS),  # the same pour, not the link budget
            driver=EG2Config(attempt_timeout_s=0.040, retries=2, call_budget_s=0.130),
        )
        rig.close()  # its physics thread would load the box during the next run
        hw = run.summary
        truth = rig.truth()
        # On hardware the summary cannot see a slide-out the pads still touch; the emulator's
        # truth can (the simulator path's summary reads the same truth).
        hw_outcome = "dropped" if truth.dropped else hw.outcome
        report.append(
            f"seed {seed}: simulator path {sim.outcome} {sim.max_mass_held_g} g (state of the "
            f"link's age: {aged.outcome} {aged.max_mass_held_g} g); hardware path {hw_outcome} "
            f"{rig.max_mass_held_g} g"
        )
        assert hw_outcome == sim.outcome == aged.outcome, (report, sim.format(), hw.format())
        assert None not in (sim.max_mass_held_g, aged.max_mass_held_g, rig.max_mass_held_g)
        sim_mass.append(sim.max_mass_held_g)
        aged_mass.append(aged.max_mass_held_g)
        hw_mass.append(rig.max_mass_held_g)
        # The arm moved as on the simulator: approach, lift, and the pour started at the lift.
        names = [e.name for e in rig.events]
        assert names[:5] == ["start", "arm", "arm", "lift", "lifted"] and "pour" in names
    sim_mean, aged_mean, hw_mean = (float(np.mean(v)) for v in (sim_mass, aged_mass, hw_mass))
    report.append(
        f"mean: simulator path {sim_mean:.1f} g ({aged_mean:.1f} g with the link's state age), "
        f"hardware path {hw_mean:.1f} g ({100 * (hw_mean / sim_mean - 1):+.1f} %, "
        f"{100 * (hw_mean / aged_mean - 1):+.1f} %)"
    )
    print("\n".join([f"same pour, {object_name}:", *report]))  # shown with pytest -s
    assert abs(hw_mean - sim_mean) <= 0.10 * sim_mean, report
