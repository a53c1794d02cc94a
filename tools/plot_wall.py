"""Force against squeeze of the simulated walls (docs/simulator.md, "Walls").

    python tools/plot_wall.py --out docs/wall_curves.png

Plots, for every test object with a crush force, the grip force against the squeeze across the
grip (wall and both pad skins) from :class:`agpt.sim.model.WallCurve`, the curve MuJoCo's pad
springs follow frame by frame.
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from agpt.sim.catalog import resolve_objects
from agpt.sim.model import PhysicsConfig, WallCurve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="test")
    ap.add_argument("--out", default="wall_curves.png")
    args = ap.parse_args()
    cfg = PhysicsConfig()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, obj in resolve_objects(args.objects).items():
        if obj.crush_force_n is None:
            continue
        curve = WallCurve(obj, cfg)
        squeeze = [2.0 * p for p in curve.pad_mm]
        (line,) = ax.plot(squeeze, curve.force_n, label=f"{name} (limit {obj.crush_force_n} N)")
        k = 1.0 / (1.0 / obj.wall_stiffness_n_per_mm + 1.0 / cfg.skin_stiffness_n_per_mm)
        ax.plot([0, obj.crush_force_n / k], [0, obj.crush_force_n], ":", color=line.get_color())
        ax.plot([2.0 * curve.wall_peak_pad_mm()], [obj.crush_force_n], "x", color=line.get_color())
    ax.set_xlim(0, 6)
    ax.set_xlabel("squeeze across the grip past contact (mm)")
    ax.set_ylabel("grip force (N)")
    ax.set_title("Thin walls: linear start (dotted), softening, limit load (x), dent")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
