"""The report's figures: Table I bars, a typical run's grip-force trace, the suite per case."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from agpt.eval.controllers import COLOURS as _COLOURS
from agpt.eval.controllers import CONTROLLERS, LABELS


# -- plots -------------------------------------------------------------------------------------
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(plt: Any, fig: Any, ax: Any, title: str, data: dict[str, Any], path: Path) -> Path:
    """Title the figure (marked when the models are placeholders), write it, close it."""
    if data["meta"].get("placeholder_models"):
        title += " — PLACEHOLDER MODELS"
    ax.set_title(title)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_table1(data: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    rows = data["table1"]
    ctrls = [c for c in CONTROLLERS if c in data["meta"]["controllers"]]
    n = len(rows)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.5 * n + 2), 4.2), layout="constrained")
    width = 0.8 / (len(ctrls) + 1)
    x = np.arange(n)
    for i, c in enumerate(ctrls):
        means = [r["controllers"].get(c, {}).get("held_mean_g") or 0.0 for r in rows]
        sds = [r["controllers"].get(c, {}).get("held_sd_g") or 0.0 for r in rows]
        ax.bar(
            x + (i - len(ctrls) / 2) * width,
            means,
            width,
            yerr=sds,
            label=LABELS[c],
            color=_COLOURS[c],
            capsize=2,
        )
    paper_w = [r["paper_with_g"] for r in rows]
    paper_wo = [r["paper_without_g"] for r in rows]
    xs = x + (len(ctrls) / 2) * width
    if any(p is not None for p in paper_w):
        for values, marker, color, label in (
            (paper_w, "^", "k", "paper, with adaptation"),
            (paper_wo, "v", "0.5", "paper, without"),
        ):
            ys = [p if p is not None else np.nan for p in values]
            ax.scatter(xs, ys, marker=marker, color=color, zorder=3, label=label)
    for i, r in enumerate(rows):
        if r["limit_g"]:
            ax.hlines(
                r["limit_g"],
                i - 0.45,
                i + 0.45,
                colors="r",
                linestyles="--",
                lw=1,
                label="physical limit" if i == 0 else None,
            )
    ax.set_xticks(x, [r["object"] for r in rows], rotation=20)
    ax.set_ylabel("heaviest mass held (g)")
    ax.legend(fontsize=7, ncol=2)
    return _finish(plt, fig, ax, "Table I protocol: pour until drop or full", data, path)


def plot_typical(data: dict[str, Any], path: Path) -> Path | None:
    """Grip force, opening and mass over time for every controller on one object (time from
    the first hold, where the pour's clock starts)."""
    typ = data.get("typical")
    if not typ or not typ.get("series"):
        return None
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, layout="constrained")
    lo, hi = math.inf, -math.inf
    for c, s in typ["series"].items():
        if not s.get("t_s"):
            continue
        t0 = s.get("t_hold_s") or 0.0
        t = np.asarray(s["t_s"]) - t0
        show = t >= -1.5
        col = _COLOURS.get(c, "k")
        axes[0].plot(
            t[show], np.asarray(s["normal_n"])[show], color=col, lw=1.2, label=LABELS.get(c, c)
        )
        need = np.asarray(s["load_n"]) / (2.0 * typ["friction"])
        axes[0].plot(t[show], need[show], color=col, lw=0.7, ls=":")
        cmd = np.asarray(s["command"])
        axes[1].step(t[show], cmd[show], where="post", color=col, lw=1.0)
        axes[1].plot(t[show], np.asarray(s["opening"])[show], color=col, lw=0.6, alpha=0.6)
        after = t >= 0.0
        if after.any():
            lo = min(lo, float(cmd[after].min()), float(np.asarray(s["opening"])[after].min()))
            hi = max(hi, float(cmd[after].max()), float(np.asarray(s["opening"])[after].max()))
        axes[2].plot(t[show], np.asarray(s["mass_g"])[show], color=col, lw=1.2)
        if s.get("drop_t_s") is not None:
            axes[2].axvline(s["drop_t_s"] - t0, color=col, lw=0.8, ls="--")
    if math.isfinite(lo) and math.isfinite(hi):
        axes[1].set_ylim(lo - 20.0, hi + 20.0)
    for ax in axes:
        ax.axvline(0.0, color="0.6", lw=0.6)
    axes[0].set_ylabel("grip force (N)\n(dotted: minimum)")
    axes[1].set_ylabel("opening (units)\n(step: command)")
    axes[2].set_ylabel("true mass (g)\n(dashed: drop)")
    axes[2].set_xlabel(
        "time from the first hold (s); the pour starts "
        f"{data['meta'].get('pour_start_s', 1.0):g} s later"
    )
    axes[0].legend(fontsize=7)
    title = f"{typ['object']}, seed {typ['seed']}: pour at {data['meta']['pour_rate_g_s']:g} g/s"
    return _finish(plt, fig, axes[0], title, data, path)


def plot_suite(data: dict[str, Any], path: Path) -> Path | None:
    suite = data.get("suite")
    if not suite:
        return None
    plt = _plt()
    ctrls = [c for c in CONTROLLERS if c in data["meta"]["controllers"]]
    cases = list(suite["per_case"])
    fig, axes = plt.subplots(
        2, 1, figsize=(max(7.0, 0.9 * len(cases) + 2), 6.5), layout="constrained", sharex=True
    )
    x = np.arange(len(cases))
    width = 0.8 / max(1, len(ctrls))
    for i, c in enumerate(ctrls):
        succ = []
        ratio = []
        for case in cases:
            v = suite["per_case"][case].get(c)
            succ.append(v["success"] / v["runs"] if v and v["runs"] else 0.0)
            ratio.append((v or {}).get("mean_force_ratio") or 0.0)
        off = (i - (len(ctrls) - 1) / 2) * width
        axes[0].bar(x + off, succ, width, color=_COLOURS[c], label=LABELS[c])
        axes[1].bar(x + off, ratio, width, color=_COLOURS[c])
    axes[0].set_ylabel("runs without a drop")
    axes[0].set_ylim(0, 1.05)
    axes[1].set_ylabel("grip force / minimum")
    axes[1].axhline(1.0, color="r", lw=0.8, ls="--")
    axes[1].set_yscale("log")
    axes[1].set_xticks(x, cases, rotation=30, ha="right")
    axes[0].legend(fontsize=7, ncol=2)
    return _finish(plt, fig, axes[0], "Disturbance suite", data, path)
