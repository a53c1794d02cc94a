"""The same pour over the simulator path and over the hardware path, with the timing of each.

For each seed: the simulator path (:func:`agpt.control.episode.run_sim_episode`, lock-step), then
the hardware path as ``agpt-controller --backend hw`` builds it (the EG2 driver behind its I/O
thread, the tactile reader, the arm link; the shipped controller) against the simulator behind
the emulated ports (:class:`~agpt.rigs.sim_rig.SimRig`, arm moved by the
controller), the same object, seed and pour. It gives the outcome and the heaviest mass held
(simulator truth on both), and what the hardware path's controller saw against the simulator
path's model of the same devices:

* the tactile frame's age at the tick (sample to tick; the simulator path: one frame, 6.25 ms),
  and how often a tick got the same frame as the tick before or skipped one (simulator: never);
* the gripper state's age at the tick (the read's start to the tick; simulator: 0, the state of
  the tick's instant), and how often it was older than a period;
* a command's way to the device (the tick to the simulated gripper, sim time; it then takes
  the gripper's own ``command_latency_s``, as on the simulator path).

The command is :mod:`agpt.cli.compare`. The hardware runs are real time: run them on a quiet
machine.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class PathTiming:
    """The hardware path's timing over one run (ms unless named otherwise)."""

    tactile_age_median: float = float("nan")
    tactile_age_p95: float = float("nan")
    tactile_repeat_pct: float = float("nan")
    tactile_skip_pct: float = float("nan")
    state_age_median: float = float("nan")
    state_age_p90: float = float("nan")
    state_older_than_period_pct: float = float("nan")
    command_to_device_median: float = float("nan")
    command_to_device_p95: float = float("nan")
    device_command_latency: float = float("nan")
    loop_hz: float = float("nan")
    overruns: int = 0
    ticks: int = 0


@dataclass
class SeedResult:
    seed: int
    sim_outcome: str
    sim_mass_g: float | None
    hw_outcome: str
    hw_mass_g: float | None
    timing: PathTiming = field(default_factory=PathTiming)
    load: float = 0.0

    @property
    def mass_diff_pct(self) -> float:
        if not self.sim_mass_g or self.hw_mass_g is None:
            return float("nan")
        return 100.0 * (self.hw_mass_g - self.sim_mass_g) / self.sim_mass_g


def _hardware_run(
    object_name: str,
    seed: int,
    pour_g_s: float,
    duration_s: float,
    cfg: Any,
    engine: Any,
    link: Any,
) -> tuple[str, float | None, PathTiming]:
    from agpt.control.backend import HardwareBackend
    from agpt.control.loop import Controller
    from agpt.hardware.arm_link import ArmLink
    from agpt.hardware.eg2 import EG2Config, EG2Gripper
    from agpt.hardware.link import GripperLink
    from agpt.hardware.profiles import ModbusGripperProfile
    from agpt.hardware.tactile import SerialTactileSensor
    from agpt.rigs.sim_rig import RigConfig, SimRig

    rig = SimRig(
        RigConfig(
            object_name=object_name,
            arm="link",
            pour_g_s=pour_g_s,
            pour_delay_s=1.0,
            pour_duration_s=60.0,
            seed=seed,
        )
    ).start()
    profile = rig.host_profile
    assert isinstance(profile, ModbusGripperProfile)
    driver = EG2Gripper(
        rig.gripper_port,
        profile=profile,
        config=EG2Config(
            attempt_timeout_s=link.attempt_timeout_ms / 1000.0,
            retries=link.retries,
            call_budget_s=link.call_budget_ms / 1000.0,
            connect_budget_s=2.0,
        ),
    )
    # Which read gave each tick its state: the driver's reads are timed from their start.
    read_start: dict[int, float] = {}
    kept: list[Any] = []  # the states stay alive, so that their ids stay unique
    driver_read = driver.read_state

    def timed_read() -> Any:
        t0 = time.monotonic()
        state = driver_read()
        read_start[id(state)] = t0
        kept.append(state)
        return state

    driver.read_state = timed_read  # type: ignore[method-assign]
    gripper = GripperLink(driver, link, tick_s=cfg.period_s)
    ages: list[float] = []
    link_read = gripper.read_state

    def tick_read() -> Any:
        state = link_read()
        t0 = read_start.get(id(state))
        if t0 is not None:
            ages.append(time.monotonic() - t0)
        return state

    gripper.read_state = tick_read  # type: ignore[method-assign]
    assert rig.arm_port is not None
    arm = ArmLink(rig.arm_port, stale_ms=link.stale_ms)
    backend = HardwareBackend(gripper, SerialTactileSensor(rig.tactile_port), arm)
    n_ticks = int(duration_s * cfg.rate_hz)
    ctrl = Controller(
        backend, engine, cfg, object_width_mm=rig.object_width_mm, max_ticks=n_ticks + 16
    )
    try:
        summary = ctrl.run(duration_s + 10.0, stop=lambda c: c.tick_index >= n_ticks)
    finally:
        backend.close()
        rig.close()
    truth = rig.truth()
    outcome = "dropped" if truth.dropped else summary.outcome
    c = ctrl.log.columns()
    ts = np.asarray(c["timestamp"])
    tick_sim = np.array([rig.sim_time_at(t) for t in ts])
    t = PathTiming(overruns=summary.overruns, ticks=summary.ticks)
    if ts.size > 1:
        t.loop_hz = (ts.size - 1) / float(ts[-1] - ts[0])
        tactile_age = tick_sim - np.asarray(c["observation.tactile_t_us"]) / 1e6
        t.tactile_age_median = 1e3 * float(np.median(tactile_age))
        t.tactile_age_p95 = 1e3 * float(np.percentile(tactile_age, 95))
        seq = np.asarray(c["observation.tactile_seq"], dtype=np.int64)
        steps = np.bitwise_and(seq[1:] - seq[:-1], 0xFFFF)
        t.tactile_repeat_pct = 100.0 * float(np.mean(steps == 0))
        t.tactile_skip_pct = 100.0 * float(np.mean(steps > 1))
    if ages:
        a = np.asarray(ages)
        t.state_age_median = 1e3 * float(np.median(a))
        t.state_age_p90 = 1e3 * float(np.percentile(a, 90))
        t.state_older_than_period_pct = 100.0 * float(np.mean(a > cfg.period_s))
    sent = np.flatnonzero(np.asarray(c["action.sent"]) == 1)
    calls = [d for d in list(rig.device_calls) if d.kind == "command"]
    lat, j = [], 0
    for k in sent:
        while j < len(calls) and calls[j].t_s < ts[k]:
            j += 1
        if j < len(calls):
            lat.append(calls[j].sim_t_s - tick_sim[k])
    if lat:
        t.command_to_device_median = 1e3 * float(np.median(lat))
        t.command_to_device_p95 = 1e3 * float(np.percentile(lat, 95))
    t.device_command_latency = 1e3 * rig.world.gripper.config.command_latency_s
    return outcome, rig.max_mass_held_g, t


#: The hardware path's gripper state at the tick, in frames: 4.6-4.7 ms (median; this emulator,
#: phased reads) of the 6.25 ms frame.
LINK_STATUS_AGE_FRAMES = 0.75


class _AgedGripper:
    """The simulator path's gripper with its state ``frames`` old (0..1 of a frame: the opening
    and force between the last two ticks' readings, as a Modbus read that long before the tick
    would give them). A diagnostic: the simulator path's own state is of the tick's instant."""

    def __init__(self, inner: Any, frames: float, frame_s: float) -> None:
        self._inner = inner
        self._frames = frames
        self._frame_s = frame_s
        self._previous: Any = None
        self.max_force_n = inner.max_force_n
        self.stroke_mm = inner.stroke_mm

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def state_age_s(self) -> float:
        return self._frames * self._frame_s

    def read_state(self) -> Any:
        from dataclasses import replace

        now = self._inner.read_state()
        before = self._previous if self._previous is not None else now
        self._previous = now
        f = self._frames
        force = round(f * before.force + (1.0 - f) * now.force)
        return replace(
            now,
            opening=round(f * before.opening + (1.0 - f) * now.opening),
            force=force,
            force_n=force * self.max_force_n / 1000.0,
        )


def simulator_run(episode: Any, cfg: Any, engine: Any, status_age_frames: float = 0.0) -> Any:
    """One simulator-path episode (as run_sim_episode), its gripper state ``status_age_frames``
    old (0: the tick's instant, the simulator path's own); the EpisodeSummary."""
    from agpt.control.episode import make_sim
    from agpt.control.loop import Controller

    world, backend = make_sim(episode)
    if status_age_frames > 0.0:
        backend.gripper = _AgedGripper(  # type: ignore[assignment]
            world.gripper, status_age_frames, world.frame_dt_s
        )
    ctrl = Controller(
        backend,
        engine,
        cfg,
        object_width_mm=world.object.width_mm,
        max_ticks=int(episode.duration_s * cfg.rate_hz) + 16,
    )
    return ctrl.run(episode.duration_s)


def compare(
    object_name: str,
    seeds: Sequence[int],
    *,
    pour_g_s: float = 25.0,
    duration_s: float = 12.0,
    watchdog_ms: float = 300.0,
    stale_ms: float = 700.0,
    hardware: bool = True,
    sim_status_age_frames: float = 0.0,
) -> list[SeedResult]:
    """The same pour on both paths for each seed (budgets sized for a shared box: the
    comparison is about the grasp, not the link budget). ``hardware=False``: the simulator
    path only; ``sim_status_age_frames``: its gripper state that old (a diagnostic)."""
    from agpt.control.config import ControllerConfig
    from agpt.control.episode import SimEpisode, load_engine
    from agpt.hardware.link import LinkConfig
    from agpt.sim.disturbances import Pour

    engine = load_engine()
    cfg = ControllerConfig(watchdog_ms=watchdog_ms)
    link = LinkConfig(stale_ms=stale_ms)
    out = []
    for seed in seeds:
        episode = SimEpisode(
            object_name,
            "test",
            [Pour(start_s=1.0, duration_s=60.0, rate_g_s=pour_g_s, jitter=0.1)],
            seed=seed,
            duration_s=duration_s,
        )
        sim = simulator_run(episode, cfg, engine, sim_status_age_frames)
        hw_outcome, hw_mass, timing = "-", None, PathTiming()
        if hardware:
            hw_outcome, hw_mass, timing = _hardware_run(
                object_name, seed, pour_g_s, duration_s, cfg, engine, link
            )
        out.append(
            SeedResult(
                seed,
                sim.outcome,
                sim.max_mass_held_g,
                hw_outcome,
                hw_mass,
                timing,
                os.getloadavg()[0],
            )
        )
    return out
