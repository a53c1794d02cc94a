"""``agpt-teleop``: keyboard demonstrations on the simulator or on the devices
(:class:`agpt.demo.teleop.KeyboardTeleop`; see that module for the keys and the marks)::

    agpt-teleop --sim spice_jar --out runs/demo1
    agpt-teleop --gripper-port /dev/ttyUSB0 --tactile-port /dev/ttyACM0 --object cup \
        --out runs/hw-demo1

With ``--policy`` the learned grip runs the whole cycle and the operator corrects it: the force
keys take the grip over, ``h`` hands it back (human-gated DAgger, :mod:`agpt.demo.takeover`).
That is ``agpt-controller --grip learned --takeover`` with these options (``--duration``: its
16 s by default); each run's log goes into a new directory under ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agpt.command_line import add_logging_args, add_profile_arg, command_logging, make_parser
from agpt.control.backend import FixedArm
from agpt.data.recorder import RunRecorder, sim_row
from agpt.demo.teleop import KeyboardTeleop
from agpt.hardware.base import (
    ArmPose,
)
from agpt.hardware.errors import HardwareError

log = logging.getLogger("agpt.cli.teleop")  # not __name__: "__main__" under python -m


def _paced(step: Callable[[], float], speed_factor: float) -> Callable[[], float]:
    """Wrap a simulator step so that sim time follows the wall clock (x ``speed_factor``)."""
    t_wall0 = time.monotonic()

    def advance() -> float:
        t = step()
        ahead = t / speed_factor - (time.monotonic() - t_wall0)
        if ahead > 0:
            time.sleep(ahead)
        return t

    return advance


def _hw_clock(rate_hz: float) -> Callable[[], float]:
    """Fixed-rate tick on hardware: sleep to the next deadline, return time since start."""
    t0 = time.monotonic()
    k = 0

    def advance() -> float:
        nonlocal k
        k += 1
        deadline = t0 + k / rate_hz
        now = time.monotonic()
        if deadline > now:
            time.sleep(deadline - now)
        return time.monotonic() - t0

    return advance


def _parser() -> argparse.ArgumentParser:
    p = make_parser(
        "agpt-teleop",
        "Keyboard demonstration: drive the gripper, mark the moments the datasets "
        "need (agpt.demo.teleop; then agpt-dataset build)",
    )
    p.add_argument("--out", type=Path, required=True, help="run log directory to create")
    p.add_argument("--object", help="name of the object demonstrated (the dataset's split)")
    p.add_argument("--sim", metavar="OBJECT", help="demonstrate on the simulator with OBJECT")
    p.add_argument("--objects", default="train", help="catalog for --sim ('train', 'test', file)")
    p.add_argument(
        "--grasp-height-mm", type=float, default=0.0, help="simulator: grasp height on the object"
    )
    p.add_argument("--seed", type=int, default=0, help="simulator: the world's seed")
    p.add_argument(
        "--speed-factor", type=float, default=1.0, help="simulator: sim time per wall second"
    )
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--overwrite", action="store_true", help="replace a run log already at --out")
    p.add_argument(
        "--policy",
        action="store_true",
        help="run the learned grip and correct it: f / s take the grip over, h hands it back "
        "(agpt.demo.takeover; agpt-controller --grip learned --takeover)",
    )
    p.add_argument("--models", type=Path, help="with --policy: the models directory")
    p.add_argument(
        "--config", type=Path, help="with --policy: the controller's TOML (docs/controller.md)"
    )
    hw = p.add_argument_group("hardware")
    hw.add_argument("--gripper-port", help="gripper serial port (RS-485 adapter)")
    hw.add_argument("--tactile-port", help="tactile board serial port")
    hw.add_argument("--arm-port", help="arm link (agpt.hardware.arm_link): u / j move the arm")
    add_profile_arg(hw, "eg2-4c2", "gripper profile")
    hw.add_argument(
        "--max-force-n",
        type=float,
        help="grip force of set-point 1000 (N), as measured on this unit (default: the profile's)",
    )
    hw.add_argument("--slave-id", type=int, default=1, help="the gripper's bus address (slave id)")
    hw.add_argument("--gripper-baud", type=int, default=115200, help="gripper serial baud rate")
    hw.add_argument("--tactile-baud", type=int, default=921600, help="tactile board baud rate")
    hw.add_argument("--gripper-timeout-ms", type=float, default=40.0, help="reply timeout")
    hw.add_argument("--gripper-retries", type=int, default=2, help="retries per call")
    hw.add_argument("--gripper-budget-ms", type=float, default=130.0, help="wall-time cap per call")
    hw.add_argument(
        "--object-width-mm", type=float, help="with --policy: the object's width (pre-grasp)"
    )
    add_logging_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    p = _parser()
    args = p.parse_args(argv)
    if bool(args.sim) == bool(args.gripper_port):
        p.error("give either --sim OBJECT or --gripper-port/--tactile-port")
    if args.policy:
        from agpt.cli import controller

        if args.grasp_height_mm or args.overwrite or (args.object and not args.sim):
            p.error(
                "--policy runs the controller's own cycle: no --grasp-height-mm, --overwrite "
                "(each run gets a new directory under --out) or --object (on hardware the run "
                "log names no object)"
            )

        return controller.main(_policy_argv(args))
    with command_logging("agpt-teleop", args):
        try:
            summary = _run_sim(p, args) if args.sim else _run_hw(p, args)
        except HardwareError as exc:
            sys.stdout.write("\n")  # below the status line
            log.error("error: %s (the log so far is kept in %s)", exc, args.out)
            return 2
    print(
        f"recorded {summary['rows']} ticks to {args.out}: {summary['demonstrations']} "
        f"demonstration(s), {summary['marks']} mark(s)"
    )
    return 0


def _policy_argv(args: argparse.Namespace) -> list[str]:
    """``agpt-controller`` options for ``--policy``: the learned grip with the takeover."""
    argv = ["--grip", "learned", "--takeover", "--out", str(args.out)]
    argv += ["-v"] * args.verbose + ["-q"] * args.quiet
    if args.log_file is not None:
        argv += ["--log-file", str(args.log_file)]
    for flag, path in (("--models", args.models), ("--config", args.config)):
        if path is not None:
            argv += [flag, str(path)]
    if args.duration is not None:
        argv += ["--duration", f"{args.duration:g}"]
    if args.sim:
        return [
            *argv, "--object", args.sim, "--objects", args.objects, "--seed", str(args.seed),
            "--speed-factor", f"{args.speed_factor:g}",
        ]  # fmt: skip
    argv += [
        "--backend", "hw", "--gripper-port", args.gripper_port,
        "--tactile-port", args.tactile_port or "", "--profile", args.profile,
        "--slave-id", str(args.slave_id), "--gripper-baud", str(args.gripper_baud),
        "--tactile-baud", str(args.tactile_baud),
        "--gripper-timeout-ms", f"{args.gripper_timeout_ms:g}",
        "--gripper-retries", str(args.gripper_retries),
        "--gripper-budget-ms", f"{args.gripper_budget_ms:g}",
    ]  # fmt: skip
    for flag, value in (
        ("--max-force-n", args.max_force_n),
        ("--arm-port", args.arm_port),
        ("--object-width-mm", args.object_width_mm),
    ):
        if value is not None:
            argv += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    return argv


def _run_sim(p: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    from agpt.sim.catalog import resolve_objects
    from agpt.sim.world import SimWorld

    catalog = resolve_objects(args.objects)
    if args.sim not in catalog:
        p.error(f"object {args.sim!r} not in {args.objects!r}: {', '.join(sorted(catalog))}")
    world = SimWorld(catalog[args.sim], seed=args.seed, grasp_height_mm=args.grasp_height_mm)
    world.connect()
    rec = RunRecorder(
        args.out,
        sim=True,
        source="sim",
        object_name=args.sim,
        seed=args.seed,
        info={
            "demonstrator": "keyboard",
            "catalog": args.objects,
            "max_force_n": world.gripper.max_force_n,
        },
        overwrite=args.overwrite,
    )

    def truth() -> dict[str, float]:
        return sim_row(world.truth())

    try:
        with rec:
            tele = KeyboardTeleop(
                world.gripper,
                world.tactile,
                world.arm,
                rec,
                advance=_paced(world.tick, args.speed_factor),
                truth=truth,
                object_name=args.sim,
            )
            return tele.run(args.duration)
    finally:
        world.disconnect()


def _run_hw(p: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    import dataclasses

    from agpt.hardware.eg2 import EG2Config
    from agpt.hardware.factory import open_gripper
    from agpt.hardware.profiles import PROFILES
    from agpt.hardware.tactile import SerialTactileSensor

    if not args.tactile_port:
        p.error("hardware needs --tactile-port too")
    profile = PROFILES[args.profile]  # argparse's choices are the registry's names
    if args.max_force_n is not None:
        profile = dataclasses.replace(profile, max_force_n=args.max_force_n)
    driver = EG2Config.from_ms(
        args.gripper_timeout_ms, args.gripper_retries, args.gripper_budget_ms
    )
    gripper = open_gripper(
        args.gripper_port, profile, slave_id=args.slave_id, baudrate=args.gripper_baud,
        config=driver, connect=False,
    )  # fmt: skip
    tactile = SerialTactileSensor(args.tactile_port, baudrate=args.tactile_baud)
    arm: ArmPose = FixedArm()
    opened: list[Any] = []
    try:
        gripper.connect()
        opened.append(gripper)
        log.info(
            "gripper on %s: profile %s, slave %d, %d baud, %g N at force 1000",
            args.gripper_port,
            profile.name,
            args.slave_id,
            args.gripper_baud,
            gripper.max_force_n,
        )
        tactile.connect()
        opened.append(tactile)
        log.info("tactile board on %s, %d baud", args.tactile_port, args.tactile_baud)
        if args.arm_port:
            from agpt.hardware.arm_link import ArmLink

            link = ArmLink(args.arm_port)
            link.connect()
            opened.append(link)
            arm = link
            log.info("arm link on %s", args.arm_port)
        rec = RunRecorder(
            args.out,
            source="hw",
            object_name=args.object,
            info={
                "demonstrator": "keyboard",
                "max_force_n": gripper.max_force_n,
                "profile": profile.name,
                "gripper_port": args.gripper_port,
                "tactile_port": args.tactile_port,
                "arm_port": args.arm_port,
            },
            overwrite=args.overwrite,
        )
        with rec:
            tele = KeyboardTeleop(
                gripper,
                tactile,
                arm,
                rec,
                advance=_hw_clock(160.0),
                object_name=args.object,
                hardware=True,
            )
            return tele.run(args.duration)
    finally:
        for dev in reversed(opened):
            with contextlib.suppress(Exception):
                dev.disconnect()


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        raise SystemExit(main())
