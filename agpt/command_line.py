"""What every command's argument parser shares: ``--version``, help that shows the defaults, the
gripper profile option with its choices, and the logging options (``-v``, ``-q``, ``--log-file``)
of the long-running commands.

Diagnostics go through :mod:`logging` (the ``agpt`` logger and its children) to stderr; what a
command reports as its result (a summary, the paths it wrote, the ports it serves) stays on
stdout as plain prints.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version
from pathlib import Path
from typing import Any, TextIO

import agpt

#: The logger every agpt module logs under (``logging.getLogger(__name__)`` is a child of it).
ROOT_LOGGER = "agpt"


def package_version() -> str:
    """The installed distribution's version; the package's own when it is not installed."""
    try:
        return _dist_version("agpt")
    except PackageNotFoundError:
        return agpt.__version__


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the line breaks of a description or epilog that has some (a docstring's examples)
    and wraps one that has none, and appends ``(default: ...)`` to every option whose default
    says something (not None, False or empty) and whose help does not already quote it with
    ``%(default)s``."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text.strip():
            return super()._fill_text(text, width, indent)
        return argparse.HelpFormatter._fill_text(self, text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or default is None
            or default is False
            or default is argparse.SUPPRESS
            or (isinstance(default, str | list | tuple) and not default)
            or action.nargs == 0  # flags: store_true, count, version, help
        ):
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return f"{text} (default: %(default)s)" if text else "(default: %(default)s)"
        return text


def make_parser(
    prog: str, description: str | None, *, epilog: str | None = None
) -> argparse.ArgumentParser:
    """An argument parser with the shared formatter and ``--version``."""
    p = argparse.ArgumentParser(
        prog=prog, description=description, epilog=epilog, formatter_class=HelpFormatter
    )
    add_version(p)
    return p


def add_version(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--version",
        action="version",
        version=f"%(prog)s {package_version()}",
        help="print the version and exit",
    )


def profile_names() -> list[str]:
    """The gripper profiles a command can drive (``agpt.hardware.profiles.PROFILES``)."""
    from agpt.hardware.profiles import PROFILES

    return sorted(PROFILES)


def add_profile_arg(p: argparse.ArgumentParser | Any, default: str, what: str) -> None:
    """``--profile NAME``, one of the registered gripper profiles."""
    p.add_argument(
        "--profile",
        default=default,
        choices=profile_names(),
        help=f"{what}: eg2-4c2 speaks Modbus RTU, eg2-4b1 its own framed protocol "
        "(agpt.hardware.profiles, docs/hardware.md)",
    )


# -------------------------------------------------------------------------------------------------
# Logging
# -------------------------------------------------------------------------------------------------


class _StderrHandler(logging.StreamHandler[TextIO]):
    """Writes to whatever ``sys.stderr`` is at the time of the record (a test's capture, a
    redirected stream), never to a stream that has been replaced since."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, value: TextIO) -> None:
        pass


def add_logging_args(p: argparse.ArgumentParser, *, default_level: int = logging.WARNING) -> None:
    """``-v``, ``-q`` and ``--log-file``; ``default_level`` is the command's level on stderr."""
    names = ["debug", "info", "warning", "error", "critical"]
    at = names.index(logging.getLevelName(default_level).lower())
    below = ", ".join(names[:at][::-1]) or "none"
    above = ", ".join(names[at + 1 :]) or "none"
    g = p.add_argument_group("logging (diagnostics on stderr; summaries stay on stdout)")
    g.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help=f"more diagnostics on stderr, one level per -v below {names[at]}: {below}",
    )
    g.add_argument(
        "-q",
        "--quiet",
        action="count",
        default=0,
        help=f"fewer, one level per -q above {names[at]}: {above}",
    )
    g.add_argument(
        "--log-file",
        type=Path,
        metavar="FILE",
        help="also append the diagnostics, with timestamps and levels, to FILE (info and up, "
        "debug with -v, whatever -q says)",
    )


def log_level(args: argparse.Namespace, default_level: int = logging.WARNING) -> int:
    """The stderr level that ``-v`` / ``-q`` give."""
    level = (
        default_level - 10 * int(getattr(args, "verbose", 0)) + 10 * int(getattr(args, "quiet", 0))
    )
    return min(max(level, logging.DEBUG), logging.CRITICAL)


@contextlib.contextmanager
def command_logging(
    prog: str, args: argparse.Namespace, *, default_level: int = logging.WARNING
) -> Iterator[None]:
    """Route the ``agpt`` loggers to stderr (``prog: message``) and to ``--log-file`` for the
    command's lifetime; the handlers are removed (the file closed) on the way out."""
    root = logging.getLogger(ROOT_LOGGER)
    level = log_level(args, default_level)
    console = _StderrHandler()
    console.setLevel(level)
    console.setFormatter(logging.Formatter(f"{prog}: %(message)s"))
    handlers: list[logging.Handler] = [console]
    log_file: Path | None = getattr(args, "log_file", None)
    if log_file is not None:
        log_file.parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(log_file, encoding="utf-8")
        fh.setLevel(min(level, logging.INFO))
        fh.setFormatter(
            logging.Formatter(f"%(asctime)s %(levelname)-7s {prog} %(name)s: %(message)s")
        )
        handlers.append(fh)
    saved = (root.level, root.propagate)
    root.setLevel(min(h.level for h in handlers))
    root.propagate = False  # a host application's root handlers do not print these twice
    for h in handlers:
        root.addHandler(h)
    try:
        yield
    finally:
        for h in handlers:
            root.removeHandler(h)
            h.close()
        root.setLevel(saved[0])
        root.propagate = saved[1]
