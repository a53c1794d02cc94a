"""The dataset card in Markdown (the JSON card, written by the builder, has the same content)."""

from __future__ import annotations

from typing import Any

from agpt.data.dataset import SETS


def card_markdown(card: dict[str, Any]) -> str:
    """The dataset card as Markdown (the JSON card has the same content)."""
    c, p = card["counts"], card["paper_counts"]
    lines = [f"# Dataset card: {card['name']}", ""]
    if "protocol" in card:
        lines.append(
            f"agpt {card['software_version']}, protocol hash `{card['protocol_hash']}`, "
            f"seed {card['protocol']['seed']}, {card['protocol']['n_trials']} trials."
        )
    else:
        srcs = ", ".join(card.get("sources", []))
        lines.append(
            f"agpt {card['software_version']}, {len(card.get('inputs', []))} run logs "
            f"({srcs}), {card['episodes']} episodes, {card['frames']} ticks."
        )
    t = card["time"]
    built = f"Built in {t['wall_s']:.1f} s wall"
    if "simulated_s" in t:
        built += f" ({t['simulated_s']:.0f} s simulated, {t['workers']} workers)"
    lines += [
        built + ".",
        "",
        "| set | points | paper | deviation |",
        "|---|---:|---:|---:|",
    ]
    for s in SETS:
        lines.append(f"| {s} | {c[s]} | {p[s]} | {card['deviation_from_paper'][s]:+.1%} |")
    bal = card["label_balance"]["stability"]
    lines += [
        "",
        f"Stability labels: {bal.get('stable', 0)} stable (1), {bal.get('unstable', 0)} "
        "unstable (0).",
        "",
    ]
    if "trial_outcomes" in card:
        lines += [
            "Trial outcomes: "
            + ", ".join(f"{k} {v}" for k, v in card["trial_outcomes"].items())
            + ".",
            "",
        ]
    lines += [
        "Episodes by their marks: "
        + ", ".join(f"{k} {v}" for k, v in card["episode_outcomes"].items())
        + " (grasp: a grasp segment; drop: slipped; discarded; unmarked: no segment).",
        "",
        "| object | episodes | initial_grasp | stability | adaptation |",
        "|---|---:|---:|---:|---:|",
    ]
    for o, row in card["per_object"].items():
        lines.append(
            f"| {o} | {row.get('episodes', 0)} | {row.get('initial_grasp', 0)} | "
            f"{row.get('stability', 0)} | {row.get('adaptation', 0)} |"
        )
    lines.append("")
    if card.get("test_objects_excluded"):
        lines += [
            f"Test objects excluded (asserted absent): {', '.join(card['test_objects_excluded'])}.",
            "",
        ]
    if card.get("inputs"):
        lines += [
            "| log | source | object | episodes | ticks | marks |",
            "|---|---|---|---:|---:|---:|",
        ]
        for i in card["inputs"]:
            lines.append(
                f"| {i['log']} | {i['source']} | {i['object'] or '?'} | {i['episodes']} | "
                f"{i['frames']} | {i['marks']} |"
            )
        lines.append("")
    if card["too_small"]:
        lines.append("**Too small to train** (agpt-train's defaults):")
        lines.append("")
        for w in card["too_small"]:
            lines.append(
                f"- {w['set']}: {w['have']} {w['what']}; need at least {w['need']} ({w['why']})."
            )
        lines.append("")
    if card.get("notes"):
        lines.append(f"Notes on the marks ({card['notes_total']}):")
        lines.append("")
        lines += [f"- {n}" for n in card["notes"][:20]]
        if card["notes_total"] > 20:
            lines.append(f"- ... {card['notes_total'] - 20} more in dataset_card.json")
        lines.append("")
    lines += [
        f"Points: {card['points']}. Mean segment length in ticks: "
        + ", ".join(f"{k} {v}" for k, v in card["segment_ticks_mean"].items())
        + ".",
        "",
        "Labels come from each episode's marks (agpt.demo.labels), never from a `sim.*` column; "
        "simulator truth (`sim.*` columns, simulated data only) is for evaluation, never a "
        "model input. See docs/data.md.",
        "",
    ]
    return "\n".join(lines)
