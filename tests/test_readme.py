"""The front page keeps its promises: short, with its picture, the paper's citation and the
license, links that resolve, and commands whose flags the commands accept."""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
#: The README's placeholders, given values of the right type so that the parsers can check
#: the flags around them.
PLACEHOLDERS = {"F": "38.5", "W": "48", "P": "/dev/ttyUSB0", "T": "/dev/ttyACM0"}


def test_the_readme_is_a_front_page() -> None:
    assert len(README.splitlines()) <= 200
    assert "Nothing has run on a physical gripper" in README
    for command in ("bash tools/bootstrap.sh run", "bash tools/bootstrap.sh test"):
        assert command in README  # CI runs the test one as written


def test_its_pictures_exist_and_are_small() -> None:
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert images
    for image in images:
        path = ROOT / image
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", image
        assert path.stat().st_size < 300_000, image


def test_its_links_resolve() -> None:
    for target in re.findall(r"\]\(([^)#]+)", README):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


def test_it_cites_the_paper_and_the_license_is_apache() -> None:
    assert "Learning Robust Grasping Strategy Through Tactile Sensing and Adaption Skill" in README
    assert "2411.08499" in README
    license_text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert "Apache License" in license_text and "Version 2.0, January 2004" in license_text
    assert "END OF TERMS AND CONDITIONS" in license_text  # the whole text, not a pointer
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == {"text": "Apache-2.0"}


def _commands() -> list[list[str]]:
    """Every ``agpt-*`` command line in the README's code blocks and code spans."""
    blocks = re.findall(r"```bash\n(.*?)```", README, flags=re.S)
    spans = re.findall(r"`(agpt-[^`]+)`", README)
    lines: list[str] = []
    for block in blocks:
        lines += block.replace("\\\n", " ").splitlines()
    lines += [s.replace("\n", " ") for s in spans]
    out = []
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if not line.startswith("agpt-"):
            continue
        words = [PLACEHOLDERS.get(w, w) for w in shlex.split(line) if w != "..."]
        out.append(words)
    return out


def test_the_readme_commands_use_real_flags() -> None:
    from agpt.cli import controller, dataset, ports, teleop, train
    from agpt.eval import cli as eval_cli

    parsers = {
        "agpt-controller": controller._parser,
        "agpt-ports": ports._parser,
        "agpt-teleop": teleop._parser,
        "agpt-dataset": dataset._parser,
        "agpt-train": train._parser,
        "agpt-eval": eval_cli.make_parser,
    }
    checked = set()
    for words in _commands():
        prog, args = words[0], words[1:]
        if prog not in parsers or args in ([], ["--help"], ["--version"]):
            continue
        if not any(a.startswith("-") for a in args) and prog != "agpt-eval":
            continue  # a bare mention (agpt-ports --probe is checked where it has flags)
        try:
            parsers[prog]().parse_args(args)
        except SystemExit as exc:  # argparse's way of refusing an option
            pytest.fail(f"README: {' '.join(words)}: refused ({exc})")
        checked.add(prog)
    assert {"agpt-controller", "agpt-teleop", "agpt-ports", "agpt-dataset", "agpt-train"} <= checked
