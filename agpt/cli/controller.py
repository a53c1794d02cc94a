"""agpt-controller: run a grasp with the tactile adaptive controller.

With no arguments: a full simulated episode (the wine bottle, water poured in from 1 s after the
lift) on the shipped models, a summary on the terminal and a PNG of the episode.

    agpt-controller                                  # simulator, defaults
    agpt-controller --object milk_bottle --no-adapt  # the hold-only baseline
    agpt-controller --config my.toml                 # [controller] table: see docs/controller.md
    agpt-controller --backend hw --gripper-port /dev/ttyUSB0 --tactile-port /dev/ttyACM0
    agpt-controller --self-check                     # load the models, time the core
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from agpt.command_line import add_logging_args, add_profile_arg, command_logging, make_parser
from agpt.control.config import ConfigError, ControllerConfig, load_config
from agpt.core import MODELS_DIR, ModelError
from agpt.hardware.errors import HardwareError

if TYPE_CHECKING:
    from agpt.control.loop import Controller
    from agpt.control.runlog_io import RunLogWriter
    from agpt.control.viz import DisturbanceSpan, LiveView

log = logging.getLogger("agpt.cli.controller")  # not __name__: "__main__" under python -m

#: The simulator run places the object at this time unless told otherwise (the whole cycle).
SIM_RELEASE_AT_S = 11.0
#: The simulated run's default pull, in weights of the empty object: 2 are the wine bottle's
#: 2.5 N, which its grip meets by adapting (1.5 weights it carries without).
DEFAULT_PULL_WEIGHTS = 2.0


def _release_at(args: argparse.Namespace) -> float | None:
    """When the simulated run places the object: the option, its default, or never (0)."""
    if args.release_at is None:
        return SIM_RELEASE_AT_S
    return args.release_at or None


def _parser() -> argparse.ArgumentParser:
    p = make_parser(
        "agpt-controller",
        "Tactile adaptive grasping (he-AGPT) on the simulator or an EG2-class gripper",
        epilog=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    p.add_argument(
        "--backend",
        choices=("sim", "hw"),
        default="sim",
        help="sim: the MuJoCo simulator; hw: the gripper and tactile board on serial ports",
    )
    p.add_argument("--models", type=Path, default=MODELS_DIR, help="directory of the model files")
    p.add_argument(
        "--config", type=Path, help="TOML file with a [controller] table (docs/controller.md)"
    )
    p.add_argument("--no-adapt", action="store_true", help="hold only: no adaptation (baseline)")
    p.add_argument(
        "--grip",
        choices=("law", "learned"),
        help="law: the hand-written grip law; learned: the learned grip (models/"
        "learned_grip.safetensors inside its safety shell, docs/controller.md); default: "
        "the config's grip_mode (the law)",
    )
    p.add_argument(
        "--takeover",
        action="store_true",
        help="with --grip learned: the operator takes the grip over from the terminal (f / s "
        "firmer / softer, h hand back, x slipped, q quit); the takeovers are marks in the run "
        "log for agpt-dataset build (agpt.demo.takeover; agpt-teleop --policy)",
    )
    # The defaults show the whole cycle on the simulator: the wine bottle is filled (4.4 s at
    # 25 g/s) and placed: approach, initial grasp, lift, hold, adapt, hold, release, "placed".
    p.add_argument("--duration", type=float, default=16.0, help="episode length in seconds")
    p.add_argument(
        "--release-at",
        type=float,
        help=f"request the place at this time (s; simulator default {SIM_RELEASE_AT_S:g} s, "
        "hardware: hold to the end; 0 = hold to the end)",
    )
    p.add_argument("--out", type=Path, default=Path("runs"), help="directory for the log and PNG")
    p.add_argument("--no-png", action="store_true", help="do not write the PNG summary")
    p.add_argument("--viz", action="store_true", help="live view with rerun (the viz extra)")
    p.add_argument("--self-check", action="store_true", help="load the models and time the core")
    sim = p.add_argument_group("simulator")
    sim.add_argument("--object", default="wine_bottle", help="object name in the catalog")
    sim.add_argument("--objects", default="test", help="'test', 'train' or a catalog TOML file")
    sim.add_argument("--pour", type=float, default=25.0, help="pour rate g/s (0: no pouring)")
    # By default a person also pulls on the object while it fills (the paper's disturbances: a
    # pull and water poured in), so that the default run shows hold -> adapt -> hold. In weights
    # of the empty object, so that a light or thin-walled object gets a pull it can carry.
    sim.add_argument(
        "--pull",
        type=float,
        default=None,
        help="also pull down with this force (N; ramped over 1 s from 1 s after the first hold, "
        f"for 3 s; default {DEFAULT_PULL_WEIGHTS:g}x the empty object's weight, 0 = none)",
    )
    sim.add_argument("--seed", type=int, default=0, help="the simulated world's seed")
    sim.add_argument(
        "--speed-factor",
        type=float,
        default=1.0,
        help="with --takeover: simulated seconds per wall second (a person reacts in wall time)",
    )
    hw = p.add_argument_group("hardware")
    hw.add_argument("--gripper-port", help="serial port of the EG2 gripper (RS-485 adapter)")
    hw.add_argument("--tactile-port", help="serial port of the tactile board")
    add_profile_arg(hw, "eg2-4c2", "gripper profile")
    hw.add_argument(
        "--max-force-n",
        type=float,
        help="grip force of set-point 1000 (N), as measured on this unit (default: the profile's)",
    )
    # Driver timing and ride-through budgets: the [hardware] table of --config, these override it
    # (defaults: agpt.hardware.link.LinkConfig, sized for 16 ms USB latency timers).
    from agpt.hardware.link import LinkConfig

    lk = LinkConfig()
    hw.add_argument(
        "--gripper-timeout-ms",
        type=float,
        help=f"reply timeout per try (default: {lk.attempt_timeout_ms:g})",
    )
    hw.add_argument(
        "--gripper-retries",
        type=int,
        help=f"retries after a timeout/CRC error (default: {lk.retries})",
    )
    hw.add_argument(
        "--gripper-budget-ms",
        type=float,
        help=f"wall-time cap per call (default: {lk.call_budget_ms:g})",
    )
    hw.add_argument(
        "--miss-budget-ticks",
        type=int,
        help=f"ticks without a good read: FAULT (default: {lk.miss_budget_ticks})",
    )
    hw.add_argument(
        "--stale-ms",
        type=float,
        help=f"gripper state this old: FAULT (default: {lk.stale_ms:g})",
    )
    hw.add_argument("--gripper-baud", type=int, default=115200, help="gripper serial baud rate")
    hw.add_argument("--tactile-baud", type=int, default=921600, help="tactile board baud rate")
    hw.add_argument("--slave-id", type=int, default=1, help="the gripper's bus address (slave id)")
    hw.add_argument("--object-width-mm", type=float, help="object width, for the pre-grasp opening")
    hw.add_argument(
        "--arm-port", help="arm link (agpt.hardware.arm_link): the controller moves the arm"
    )
    add_logging_args(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    with command_logging("agpt-controller", args):
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    if args.self_check:
        from agpt.cli.selfcheck import run

        try:
            return run(args.models)
        except ModelError as exc:
            log.error("error: %s", exc)
            return 2
    try:
        cfg = load_config(args.config) if args.config else ControllerConfig()
        if args.no_adapt:
            cfg = cfg.replace(adapt=False)
        if args.grip is not None:
            cfg = cfg.replace(grip_mode="policy" if args.grip == "learned" else "force")
        if args.takeover and cfg.grip_mode != "policy":
            raise ValueError("--takeover corrects the learned grip: give --grip learned too")
        from agpt.control.episode import LEARNED_GRIP_FILE, load_engine

        # The learned grip's policy file, also for a config that asks for grip_mode "policy".
        engine = load_engine(args.models, LEARNED_GRIP_FILE if cfg.grip_mode == "policy" else "")
        if args.backend == "sim":
            return _run_sim(args, cfg, engine)
        return _run_hw(args, cfg, engine)
    except (ConfigError, ModelError, HardwareError, ValueError, RuntimeError) as exc:
        log.error("error: %s", exc)
        return 2


def _install_sigint(ctrl: object) -> None:
    """Ctrl-C ends the episode at the end of the current tick (gripper left safe, log closed)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        setattr(ctrl, "_interrupted", True)  # noqa: B010

    signal.signal(signal.SIGINT, handler)


def _finish(
    ctrl: object,
    summary: object,
    args: argparse.Namespace,
    name: str,
    log_path: Path,
    disturbances: Sequence[DisturbanceSpan] = (),
) -> int:
    from agpt.control.loop import Controller
    from agpt.control.report import write_outputs
    from agpt.control.summary import EpisodeSummary

    assert isinstance(ctrl, Controller) and isinstance(summary, EpisodeSummary)
    print(summary.format())
    paths = write_outputs(
        ctrl,
        summary,
        args.out,
        name,
        png=not args.no_png,
        log_path=log_path,
        disturbances=disturbances,
    )
    for p in paths:
        print(f"wrote {p}")
    return 0 if summary.outcome != "fault" else 1


def _run_sim(args: argparse.Namespace, cfg: ControllerConfig, engine: object) -> int:
    from agpt.control.episode import SimEpisode, make_sim
    from agpt.control.loop import Controller
    from agpt.core import TickEngine
    from agpt.sim.disturbances import Pour, Push

    assert isinstance(engine, TickEngine)
    disturbances: list[Pour | Push] = []
    if args.pour > 0:
        disturbances.append(Pour(start_s=1.0, duration_s=60.0, rate_g_s=args.pour, jitter=0.1))
    pull_n = args.pull
    if pull_n is None:  # the simulated person's pull, not something the controller is told
        from agpt.sim.catalog import GRAVITY_M_S2, find_object

        mass_g = find_object(args.objects, args.object).mass_g
        pull_n = DEFAULT_PULL_WEIGHTS * mass_g / 1000.0 * GRAVITY_M_S2
    if pull_n > 0:
        disturbances.append(
            Push("pull", start_s=1.0, duration_s=3.0, force_n=pull_n, profile="ramp", rise_s=1.0)
        )
    episode = SimEpisode(
        args.object,
        args.objects,
        list(disturbances),
        args.seed,
        args.duration,
        _release_at(args),
    )
    world, backend = make_sim(episode)
    ctrl = Controller(
        backend,
        engine,
        cfg,
        object_width_mm=world.object.width_mm,
        max_ticks=int(args.duration * cfg.rate_hz) + 16,
    )
    _install_sigint(ctrl)
    viz = _viz(args, ctrl)
    mode = ("learned" if cfg.grip_mode == "policy" else "adapt") if cfg.adapt else "hold"
    name = f"sim_{args.object}_{mode}_seed{args.seed}"
    if args.takeover:  # a person's corrections: never over an earlier session's
        import time

        name += time.strftime("_%Y%m%d_%H%M%S")
    from agpt.control.runlog_io import RunLogWriter

    # The log is written while the episode runs (a crash loses at most half a second).
    writer = RunLogWriter(ctrl, args.out / name, object_name=args.object, seed=args.seed)
    with writer, _takeover(args, ctrl, writer) as stop:
        summary = ctrl.run(args.duration, release_at_s=_release_at(args), stop=stop)
    if viz is not None:
        viz.close()
    from agpt.control.viz import disturbance_spans, first_hold_s

    spans = disturbance_spans(disturbances, first_hold_s(summary))
    return _finish(ctrl, summary, args, name, writer.path, spans)


def _run_hw(args: argparse.Namespace, cfg: ControllerConfig, engine: object) -> int:
    import dataclasses
    import time

    from agpt.control.backend import FixedArm, HardwareBackend
    from agpt.control.loop import Controller
    from agpt.control.states import State
    from agpt.core import TickEngine
    from agpt.hardware.arm_link import ArmLink
    from agpt.hardware.eg2 import EG2Config
    from agpt.hardware.factory import open_gripper
    from agpt.hardware.link import GripperLink, load_link_config
    from agpt.hardware.profiles import PROFILES
    from agpt.hardware.tactile import SerialTactileSensor

    assert isinstance(engine, TickEngine)
    if not args.gripper_port or not args.tactile_port:
        raise ValueError("--backend hw needs --gripper-port and --tactile-port (see agpt-ports)")
    profile = PROFILES[args.profile]  # argparse's choices are the registry's names
    if args.max_force_n is not None:
        profile = dataclasses.replace(profile, max_force_n=args.max_force_n)
    link = load_link_config(
        args.config,
        attempt_timeout_ms=args.gripper_timeout_ms,
        retries=args.gripper_retries,
        call_budget_ms=args.gripper_budget_ms,
        miss_budget_ticks=args.miss_budget_ticks,
        stale_ms=args.stale_ms,
    )
    driver = EG2Config.from_ms(link.attempt_timeout_ms, link.retries, link.call_budget_ms)
    log.info(
        "gripper: %s, profile %s (%g mm stroke, %g N at force 1000), slave %d, %d baud",
        args.gripper_port,
        profile.name,
        profile.stroke_mm,
        profile.max_force_n,
        args.slave_id,
        args.gripper_baud,
    )
    log.info("tactile board: %s, %d baud", args.tactile_port, args.tactile_baud)
    log.info("arm: %s", f"link on {args.arm_port}" if args.arm_port else "none (fixed)")
    log.debug("link: %s", link)
    # The profile picks the driver: Modbus RTU (eg2-4c2) or the EG2-4B1's framed protocol.
    gripper = open_gripper(
        args.gripper_port,
        profile,
        slave_id=args.slave_id,
        baudrate=args.gripper_baud,
        config=driver,
        connect=False,
    )
    tactile = SerialTactileSensor(args.tactile_port, baudrate=args.tactile_baud)
    backend = HardwareBackend(
        GripperLink(gripper, link, tick_s=cfg.period_s) if link.io_thread else gripper,
        tactile,
        FixedArm() if args.arm_port is None else ArmLink(args.arm_port, stale_ms=link.stale_ms),
    )
    ctrl = Controller(
        backend,
        engine,
        cfg,
        object_width_mm=args.object_width_mm,
        max_ticks=int(args.duration * cfg.rate_hz) + 16,
    )
    _install_sigint(ctrl)
    name = time.strftime("hw_%Y%m%d_%H%M%S")
    from agpt.control.runlog_io import RunLogWriter

    def stop(c: Controller) -> bool:
        # A port that went away does not come back within the run: end it at the fault.
        gone = c.state is State.FAULT and backend.disconnected is not None
        return gone or bool(getattr(c, "_interrupted", False))

    log.info("run log: %s", args.out / name)
    try:
        with RunLogWriter(ctrl, args.out / name, source="hw") as writer:
            try:
                with _takeover(args, ctrl, writer) as operator_stop:
                    summary = ctrl.run(
                        args.duration,
                        release_at_s=None
                        if not args.release_at
                        else backend.now_s() + args.release_at,
                        stop=lambda c: stop(c) or operator_stop(c),
                    )
            finally:
                backend.close()  # the last safe command goes out here, if the port allows
            summary.link = backend.link_stats()
            writer.recorder.meta["info"]["link"] = summary.link
    finally:
        backend.close()
    rc = _finish(ctrl, summary, args, name, writer.path)
    err = backend.disconnected
    if err is not None:
        log.error(
            "%s port %s went away (%s); FAULT, on_fault=%s, last command: %s; log and summary "
            "written",
            err.device,
            err.port,
            err,
            cfg.on_fault,
            backend.last_command,
        )
        return 3
    return rc


@contextlib.contextmanager
def _takeover(
    args: argparse.Namespace, ctrl: Controller, writer: RunLogWriter
) -> Iterator[Callable[[Controller], bool]]:
    """With ``--takeover``: the operator's keys on the learned grip while the run goes on
    (agpt.demo.takeover), its marks into the episode's meta.json entry. Yields the run's stop
    test (Ctrl-C, and ``q`` with a takeover)."""

    def interrupted(c: Controller) -> bool:
        return bool(getattr(c, "_interrupted", False))

    if not args.takeover:
        yield interrupted
        return
    import os
    import sys

    from agpt.demo.takeover import Takeover
    from agpt.demo.teleop_keys import cbreak_terminal

    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        raise ValueError("--takeover reads the operator's keys from a terminal: stdin is not one")
    with cbreak_terminal(fd):
        pace = args.speed_factor if args.backend == "sim" else None
        op = Takeover(ctrl, fd, sys.stdout, writer.path, pace=pace)
        ctrl.on_tick.append(op.on_tick)
        op.start()
        try:
            yield lambda c: interrupted(c) or op.stop_requested(c)
        finally:
            marks = op.stop()
            ctrl.on_tick.remove(op.on_tick)
            writer.episode_info["marks"] = [m.as_json() for m in marks]
            print(f"takeovers: {op.takeovers}, marks: {len(marks)}")


def _viz(args: argparse.Namespace, ctrl: Controller) -> LiveView | None:
    if not args.viz:
        return None
    from agpt.control.viz import LiveView

    view = LiveView()
    ctrl.on_tick.append(view.update)
    return view


if __name__ == "__main__":
    raise SystemExit(main())
