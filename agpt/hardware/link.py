"""The gripper's I/O on a thread of its own, and the ride-through rules for a noisy link.

:class:`GripperLink` wraps any :class:`~agpt.hardware.base.Gripper` driver (the EG2 over Modbus
RTU) behind the same contract, so that the control loop never waits for the bus:

* an I/O thread reads the state block once per control period and writes the newest command as
  soon as there is one (a command that arrives while the bus is busy waits for the current
  transaction, at most one call budget). The reads are phased to the control loop: each one
  starts a round trip (measured) plus a guard before the tick it is for, so the tick gets a
  state one round trip old (a few ms) rather than anything up to a period more, and the bus is
  free for the tick's command. The guard adapts to the host: a read that ends after its tick
  (the thread woke late) widens it by ``GUARD_STEP_S``, every one on time narrows it by a
  fiftieth of that, down to ``READ_GUARD_S`` (about 2 % of the reads late; a read delayed by a
  write is not counted: the bus, not the host, made it late);
* ``read_state()`` returns the newest good state without blocking; ``command()`` hands the
  newest command to the thread and returns at once (newest wins: a command replaced by a newer
  one before the thread got to it is counted in ``stats.superseded``, never dropped silently);
* a failed read keeps the last good state and counts a miss; a failed write stays pending and is
  written again on the thread's next cycle (``stats.write_retries``), unless a newer command has
  replaced it;
* the controller faults only when the link is really gone: more than ``miss_budget_ticks``
  consecutive control ticks whose newest read had failed, or a state older than ``stale_ms``
  (:class:`StaleState`), or at once when the port fails at the OS level
  (:class:`~agpt.hardware.errors.DeviceDisconnected`).

The defaults are sized for real USB-RS-485 adapters, whose FTDI chips hold received bytes for
their 16 ms latency timer: a state read takes up to about 20 ms there, so the driver gets 40 ms
attempts with two retries (one failed call: up to 120 ms) and the state may be 300 ms old before
the controller gives up (200 ms of silence on the bus is ridden through). See docs/hardware.md,
"Robustness".
"""

from __future__ import annotations

import collections
import threading
import time
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from agpt.hardware.base import Gripper, GripperCommand, GripperState
from agpt.hardware.errors import DeviceDisconnected, HardwareError

#: A phased read is due at least this long before its tick on top of its measured round trip.
READ_GUARD_S = 0.0008
#: ... and the guard widens by this for every read that ended after its tick.
GUARD_STEP_S = 0.0005


class StaleState(HardwareError):
    """The gripper's newest good state is older than the budget allows (the link is down)."""


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """Ride-through budgets and the driver timing of the hardware path (``[hardware]`` table of
    the controller's TOML file; every field optional)."""

    #: Consecutive control ticks whose newest gripper read had failed, before FAULT.
    miss_budget_ticks: int = 48
    #: Age of the newest good gripper state (ms) before FAULT, whatever the miss count.
    stale_ms: float = 300.0
    #: Driver timing (EG2Config): one attempt, retries after a timeout/CRC error, call ceiling.
    attempt_timeout_ms: float = 40.0
    retries: int = 2
    call_budget_ms: float = 130.0
    #: Run the gripper I/O on its own thread (False: one blocking read per tick, the old path).
    io_thread: bool = True
    #: The control ticks are phase-locked to the tactile frames, this fraction of a period after
    #: the earliest a frame arrives (agpt.control.backend.TactileSync); 0: free-running ticks.
    tactile_phase: float = 0.7

    def __post_init__(self) -> None:
        if self.miss_budget_ticks < 0 or self.retries < 0:
            raise ValueError("LinkConfig: miss_budget_ticks and retries must be >= 0")
        for name in ("stale_ms", "attempt_timeout_ms", "call_budget_ms"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LinkConfig.{name} must be > 0")
        if not 0.0 <= self.tactile_phase < 1.0:
            raise ValueError("LinkConfig.tactile_phase must be in [0, 1) (0: no phase lock)")


def load_link_config(path: str | Path | None, **overrides: Any) -> LinkConfig:
    """The ``[hardware]`` table of a TOML file (absent: the defaults), then ``overrides`` that
    are not None (command-line options)."""
    values: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            table = tomllib.loads(p.read_text(encoding="utf-8")).get("hardware", {})
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{p}: cannot read the [hardware] table: {exc}") from exc
        known = {f.name: f for f in fields(LinkConfig)}
        for key, value in table.items():
            if key not in known:
                raise ValueError(f"{p}: unknown field 'hardware.{key}' (known: {', '.join(known)})")
            default: Any = known[key].default
            if isinstance(default, bool):
                ok = isinstance(value, bool)
            elif isinstance(default, int):
                ok = isinstance(value, int) and not isinstance(value, bool)
            else:
                ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok:
                raise ValueError(f"{p}: field 'hardware.{key}': wrong type {value!r}")
            values[key] = type(default)(value)
    values.update({k: v for k, v in overrides.items() if v is not None})
    return LinkConfig(**values)


@dataclass(slots=True)
class LinkStats:
    """What the link rode through (counts since connect)."""

    reads: int = 0  # successful state reads
    misses: int = 0  # failed state reads (the last good state was kept)
    miss_ticks: int = 0  # control ticks whose newest read had failed
    max_miss_run_ticks: int = 0  # longest run of such ticks
    writes: int = 0  # commands written
    write_failures: int = 0  # failed command writes (each retried on the next cycle)
    write_retries: int = 0  # writes of a command that had failed before
    superseded: int = 0  # commands replaced by a newer one before their turn
    driver_retries: int = 0  # retries inside driver calls (timeouts, CRC errors)
    worst_gap_ms: float = 0.0  # longest time between two good state reads
    max_age_ms: float = 0.0  # oldest state a control tick was given
    cycles: int = 0  # I/O thread cycles
    last_error: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(slots=True)
class _Pending:
    command: GripperCommand | None = None
    failed: bool = False  # the pending command's last write failed
    ops: list[str] = field(default_factory=list)  # "stop", "clear_error"


class GripperLink(Gripper):
    """A Gripper driver behind an I/O thread, with the ride-through rules (module docstring).

    ``tick_s`` is the control period (a read per period). ``clock`` is the time base of the
    staleness check (the driver's ``GripperState.t_s`` must use the same, monotonic by default).
    """

    def __init__(
        self,
        driver: Gripper,
        config: LinkConfig | None = None,
        *,
        tick_s: float = 1.0 / 160.0,
        clock: Any = time.monotonic,
    ) -> None:
        self.driver = driver
        self.config = config or LinkConfig()
        self.tick_s = tick_s
        self.max_force_n = driver.max_force_n
        self.stroke_mm = driver.stroke_mm
        self.stats = LinkStats()
        self._clock = clock
        self._cond = threading.Condition()
        self._pending = _Pending()
        self._state: GripperState | None = None
        self._state_t = 0.0  # clock() of the newest good read
        self._read_failed = False  # the newest read failed
        self._in_flight = False  # the thread is writing a command
        self._reads_seen = 0  # stats.reads at the previous read_state() call
        self._tick_t: float | None = None  # time.monotonic() of the newest read_state() call
        self._rtt_s = 0.004  # a state read's round trip (moving average of the good ones)
        self._age_s = 0.0  # the last read_state()'s state age at the device (s)
        self._guard_s = READ_GUARD_S  # adapted (see the module docstring)
        self._read_for: float | None = None  # the tick the scheduled read is for
        self._miss_run = 0
        self.error: DeviceDisconnected | None = None
        #: Every command handed over, newest last (bounded): (time.monotonic(), command,
        #: True = written to the device, False = replaced by a newer one before its turn).
        self.command_log: collections.deque[tuple[float, GripperCommand, bool]] = collections.deque(
            maxlen=20_000
        )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle --

    @property
    def port_name(self) -> str:
        return str(getattr(self.driver, "port_name", getattr(self.driver, "port", "?")))

    def connect(self) -> None:
        if self._thread is not None:
            return
        self.driver.connect()
        first = getattr(self.driver, "last_state", None)
        if not isinstance(first, GripperState):
            first = self.driver.read_state()
        self._state, self._state_t = first, self._clock()
        self.error = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gripper-io", daemon=True)
        self._thread.start()

    def disconnect(self) -> None:
        """Stop the thread (after the command in flight), then the driver's own disconnect
        (which sends stop when the port still works)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=5.0)
        self.driver.disconnect()

    def flush(self, timeout_s: float = 0.5) -> bool:
        """Wait until the pending command (and stop / clear) went out; False if it did not."""
        if self.error is not None:
            return False
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._pending.command is not None or self._pending.ops or self._in_flight:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.error is not None or self._thread is None:
                    return False
                self._cond.wait(remaining)
        return True

    # -- the control loop's side (non-blocking) --

    def read_state(self) -> GripperState:
        """The newest good state; raises when the link is gone (see the module docstring)."""
        if self.error is not None:
            raise self.error
        self._tick_t = time.monotonic()  # the loop's tick: the thread phases its reads to it
        st = self.stats
        state = self._state
        assert state is not None, "GripperLink.read_state() before connect()"
        if st.reads != self._reads_seen:
            self._reads_seen = st.reads
            self._miss_run = 0
        elif self._read_failed:
            self._miss_run += 1
            st.miss_ticks += 1
            if self._miss_run > st.max_miss_run_ticks:
                st.max_miss_run_ticks = self._miss_run
        age_ms = (self._clock() - self._state_t) * 1000.0
        # The device sampled the state about half a round trip before its reply was complete.
        self._age_s = age_ms / 1000.0 + 0.5 * self._rtt_s
        if age_ms > st.max_age_ms:
            st.max_age_ms = age_ms
        cfg = self.config
        if self._miss_run > cfg.miss_budget_ticks:
            raise StaleState(
                f"gripper link: {self._miss_run} ticks in a row without a good read "
                f"(budget {cfg.miss_budget_ticks}; last error: {st.last_error})"
            )
        if age_ms > cfg.stale_ms:
            raise StaleState(
                f"gripper state stale: {age_ms:.0f} ms old (limit {cfg.stale_ms:.0f} ms"
                + (f"; last error: {st.last_error})" if st.last_error else ")")
            )
        return state

    def state_age_s(self) -> float:
        """The last :meth:`read_state`'s state age at the device: the time since its read
        completed plus half the read's round trip."""
        return self._age_s

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        if self.error is not None:
            raise self.error
        cmd = GripperCommand(int(opening), int(speed), int(force))
        with self._cond:
            p = self._pending
            if p.command is not None:
                self.stats.superseded += 1
                self.command_log.append((time.monotonic(), p.command, False))
            p.command, p.failed = cmd, False
            self._cond.notify_all()
        return cmd

    def stop(self) -> None:
        self._op("stop")

    def clear_error(self) -> None:
        self._op("clear_error")

    def _op(self, name: str) -> None:
        if self.error is not None:
            raise self.error
        with self._cond:
            if name not in self._pending.ops:
                self._pending.ops.append(name)
            self._cond.notify_all()

    @property
    def last_command(self) -> GripperCommand | None:
        return getattr(self.driver, "last_command", None)

    # -- the I/O thread --

    def _next_read(self, previous: float, now: float) -> float:
        """When the next state read starts: a round trip before the next control tick whose
        read has not started yet (the ticks predicted from the loop's newest read_state()
        call); once per period from the previous one while no loop is ticking."""
        tick, period = self._tick_t, self.tick_s
        if tick is None or now - tick > 4.0 * period:
            self._read_for = None
            return max(previous + period, now)
        # A read longer than a period (the EG2-4B1's two requests, a 16 ms latency timer) starts
        # before the previous tick: back to back, each ending just before a tick.
        lead = min(self._rtt_s + self._guard_s, 2.0 * period)
        k = int((now + lead - tick) // period) + 1
        self._read_for = tick + k * period
        return self._read_for - lead

    def _adapt_guard(self, done: float, delayed_by_write: bool) -> None:
        """A phased read ended at ``done``: widen the guard if that was after its tick."""
        target = self._read_for
        if target is None or delayed_by_write:
            return
        if done > target:
            self._guard_s = min(self._guard_s + GUARD_STEP_S, 0.4 * self.tick_s)
        else:
            self._guard_s = max(self._guard_s - GUARD_STEP_S / 50.0, READ_GUARD_S)

    def _run(self) -> None:
        drv = self.driver
        st = self.stats
        next_read = time.monotonic()
        counters = getattr(drv, "counters", None)
        try:
            while not self._stop.is_set():
                st.cycles += 1
                with self._cond:
                    p = self._pending
                    ops, p.ops = p.ops, []
                    cmd, p.command = p.command, None  # in flight: a newer one waits its turn
                    was_failed, p.failed = p.failed, False
                    self._in_flight = cmd is not None
                for name in ops:
                    try:
                        getattr(drv, name)()
                    except DeviceDisconnected:
                        raise
                    except HardwareError as exc:
                        st.last_error = f"{name}: {exc}"
                        with self._cond:  # try again next cycle
                            if name not in self._pending.ops:
                                self._pending.ops.append(name)
                if cmd is not None:
                    try:
                        drv.command(cmd.opening, cmd.speed, cmd.force)
                    except DeviceDisconnected:
                        raise
                    except HardwareError as exc:
                        st.write_failures += 1
                        st.last_error = f"command: {exc}"
                        with self._cond:
                            self._in_flight = False
                            if self._pending.command is None:  # write it again next tick
                                self._pending.command, self._pending.failed = cmd, True
                            else:  # a newer command arrived meanwhile: it goes instead
                                st.superseded += 1
                                self.command_log.append((time.monotonic(), cmd, False))
                    else:
                        st.writes += 1
                        if was_failed:
                            st.write_retries += 1
                        self.command_log.append((time.monotonic(), cmd, True))
                        with self._cond:
                            self._in_flight = False
                            self._cond.notify_all()
                now = time.monotonic()
                if now >= next_read:
                    try:
                        state = drv.read_state()
                    except DeviceDisconnected:
                        raise
                    except HardwareError as exc:
                        st.misses += 1
                        st.last_error = f"read: {exc}"
                        self._read_failed = True
                    else:
                        t = self._clock()
                        gap_ms = (t - self._state_t) * 1000.0
                        if gap_ms > st.worst_gap_ms:
                            st.worst_gap_ms = gap_ms
                        self._state, self._state_t = state, t
                        self._read_failed = False
                        st.reads += 1
                        rtt = min(time.monotonic() - now, self.tick_s)
                        self._rtt_s += 0.05 * (rtt - self._rtt_s)
                    done = time.monotonic()
                    self._adapt_guard(done, cmd is not None or bool(ops))
                    next_read = self._next_read(next_read, done)
                    if counters is not None:
                        st.driver_retries = int(counters.get("retries", 0))
                with self._cond:
                    p = self._pending
                    if (p.command is not None and not p.failed) or p.ops or self._stop.is_set():
                        continue  # a new command (or an op) is waiting: write it at once
                    wait = next_read - time.monotonic()
                    if p.failed:
                        wait = min(wait, self.tick_s)  # a failed write: again next tick
                    if wait > 0:
                        self._cond.wait(wait)
        except DeviceDisconnected as exc:
            self.error = exc
            st.last_error = str(exc)
        except Exception as exc:  # a driver bug must not kill the thread silently
            self.error = DeviceDisconnected(
                f"gripper I/O thread failed: {type(exc).__name__}: {exc}", self.port_name, "gripper"
            )
            st.last_error = str(self.error)
        finally:
            with self._cond:
                self._cond.notify_all()
