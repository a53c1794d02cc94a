#!/usr/bin/env python3
"""The pads' contact while a held object slides (docs/simulator.md, "Known limits").

Holds a test object at a constant force limit, lifts it, pulls it down past what friction
carries (a ramp to ``--pull-n``) and reports, from the first 0.1 mm of slip until the drop
(or ``--until-s``): the frames in which neither pad touches the object, and the pads' normal
force against the force limit. A real force-limited finger pressing a sliding object keeps its
normal force; the simulated contact chatters::

    python tools/sliding_contact.py                  # perfume, 1.2 N, a 2 N pull
    python tools/sliding_contact.py --object ink --force 100 --pull-n 5
    python tools/sliding_contact.py --physics servo_kv_n_s_per_m=200   # a PhysicsConfig field
    python tools/sliding_contact.py --trace 30       # then every physics step of the slide

``--trace N`` prints the first N physics steps from the slip's start: the contacts MuJoCo
found, the deepest and shallowest penetration among them, the pads' spring deflection and
speed, and the object's height. It shows the mechanism: under a steady pad push the
penetration shrinks while the object slides, the contacts vanish, the pad springs in, and the
cycle repeats about every 5 steps.
"""

from __future__ import annotations

import argparse
import dataclasses

import mujoco
import numpy as np

from agpt.profiles import EG2_SIM
from agpt.sim.catalog import resolve_objects
from agpt.sim.disturbances import Push
from agpt.sim.model import PhysicsConfig
from agpt.sim.world import SimWorld


def physics(pairs: list[str]) -> PhysicsConfig:
    """A PhysicsConfig with ``NAME=VALUE`` fields changed (each converted to the field's type)."""
    base = PhysicsConfig()
    changes: dict[str, object] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not hasattr(base, name):
            raise SystemExit(
                f"--physics {pair!r}: expected NAME=VALUE with NAME a PhysicsConfig field"
            )
        changes[name] = type(getattr(base, name))(value)
    return dataclasses.replace(base, **changes)


def trace(w: SimWorld, steps: int) -> None:
    """Every physics step: contacts, penetration (mm, negative = overlap), pad springs."""
    m, d = w.model, w.data
    pads = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"pad{i}") for i in range(2)]
    qadr = [int(m.jnt_qposadr[j]) for j in pads]
    vadr = [int(m.jnt_dofadr[j]) for j in pads]
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    print("t_s      contacts  deepest  shallowest  pad0 mm  pad1 mm  pad0 mm/s  object z mm")
    for _ in range(steps):
        w.step_until(w.t_s + w.dt_s)
        dist = d.contact.dist[: d.ncon] * 1000.0
        deep, shallow = (f"{dist.min():7.4f}", f"{dist.max():7.4f}") if d.ncon else ("      -",) * 2
        print(
            f"{w.t_s:.4f}  {d.ncon:8d}  {deep}  {shallow:>10s}  {d.qpos[qadr[0]] * 1000:7.3f}"
            f"  {d.qpos[qadr[1]] * 1000:7.3f}  {d.qvel[vadr[0]] * 1000:9.1f}"
            f"  {d.xpos[body][2] * 1000:11.2f}"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="perfume", help="a test object")
    ap.add_argument("--force", type=int, default=60, help="force limit, device units")
    ap.add_argument("--pull-n", type=float, default=2.0, help="downward pull at the ramp's top")
    ap.add_argument("--until-s", type=float, default=2.2)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument(
        "--physics", action="append", default=[], metavar="NAME=VALUE", help="repeatable"
    )
    ap.add_argument("--trace", type=int, default=0, metavar="N", help="N physics steps, printed")
    args = ap.parse_args()
    obj = resolve_objects("test")[args.object]
    pull = Push(
        kind="pull",
        start_s=1.4,
        duration_s=1.0,
        force_n=args.pull_n,
        profile="ramp",
        rise_s=0.5,
        direction=(0.0, 0.0, -1.0),
    )
    w = SimWorld(obj, seed=args.seed, disturbances=[pull], physics=physics(args.physics))
    w.connect()
    w.gripper.command(0, 1000, args.force)
    w.step_until(0.6)
    w.arm.move_to(w.grasp_pose((0.0, 0.0, 40.0)), 0.1)
    w.step_until(1.3)
    normal: list[float] = []
    lost = 0
    t_slip = None
    tr = w.truth()
    while w.t_s < args.until_s and not tr.dropped:
        w.tick()
        tr = w.truth()
        if t_slip is None and tr.slip_mm > 0.1:
            t_slip = w.t_s
            if args.trace:
                trace(w, args.trace)
                return 0
        if t_slip is not None:
            n0, n1 = tr.normal_force_n
            normal.append(0.5 * (n0 + n1))
            lost += int(not any(tr.pad_contact))
    limit_n = EG2_SIM.force_to_n(args.force)
    print(f"{args.object}: force limit {limit_n:.2f} N, pull to {args.pull_n:.1f} N")
    if t_slip is None:
        print("  no slip (raise --pull-n)")
        return 0
    a = np.asarray(normal)
    end = f"dropped at {tr.drop_t_s:.3f} s" if tr.dropped else f"held to {w.t_s:.2f} s"
    print(f"  slides from {t_slip:.3f} s, {end}, {tr.slip_mm:.1f} mm")
    print(f"  frames sliding {a.size}, with neither pad in contact {lost}")
    print(f"  pad normal force while sliding: mean {a.mean():.2f} N, sd {a.std():.2f} N, ", end="")
    print(f"max {a.max():.2f} N (limit {limit_n:.2f} N)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
