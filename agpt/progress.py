"""Progress of the long jobs (evaluation, tuning, dataset building): a tqdm bar on a terminal, one
line per finished job in a log.

* stderr is a terminal: a tqdm bar with runs done, rate, ETA and the errors so far; a run that
  fails or had to be re-run also gets a line above the bar.
* stderr is not a terminal (CI, ``2> log``): no bar; one line per finished job with the same
  figures, so that a log reads top to bottom.
* ``quiet``: nothing.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any


def _clock(seconds: float) -> str:
    s = int(max(0.0, seconds) + 0.5)
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class JobProgress:
    """``update(label, outcome, error=..., attempts=...)`` once per finished job."""

    def __init__(
        self,
        total: int,
        desc: str,
        *,
        unit: str = "run",
        quiet: bool = False,
        stream: IO[str] | None = None,
        bar: bool | None = None,
    ) -> None:
        self.total = total
        self.desc = desc
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.errors = 0
        self.retried = 0
        self._t0 = time.perf_counter()
        self.quiet = quiet
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar: Any = None
        if not quiet and (tty if bar is None else bar):
            from tqdm import tqdm

            self._bar = tqdm(
                total=total, desc=desc, unit=unit, file=self.stream, dynamic_ncols=True
            )

    def _postfix(self) -> dict[str, int]:
        out = {"errors": self.errors}
        if self.retried:
            out["retried"] = self.retried
        return out

    def update(
        self, label: str, outcome: str = "", *, error: str | None = None, attempts: int = 1
    ) -> None:
        self.done += 1
        self.errors += error is not None
        self.retried += attempts > 1
        if self.quiet:
            return
        what = f"ERROR {error}" if error is not None else outcome
        if attempts > 1:
            what += f" (re-run after its worker died: attempt {attempts})"
        if self._bar is not None:
            self._bar.set_postfix(self._postfix(), refresh=False)
            self._bar.update(1)
            if error is not None or attempts > 1:
                self._bar.write(f"{self.desc} {label}: {what}", file=self.stream)
            return
        dt = time.perf_counter() - self._t0
        rate = self.done / dt if dt > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        width = len(str(self.total))
        print(
            f"{self.desc} {self.done:{width}d}/{self.total} {rate:.2f} {self.unit}/s "
            f"ETA {_clock(eta)} errors {self.errors}  {label}: {what}".rstrip(),
            file=self.stream,
            flush=True,
        )

    def run_result(self, done: int, total: int, result: dict[str, Any]) -> None:
        """The evaluation runner's callback: one result row of :func:`agpt.eval.runner.run_all`."""
        self.update(
            str(result.get("key", done)),
            str(result.get("outcome", "")),
            error=result.get("error"),
            attempts=int(result.get("attempts", 1)),
        )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> JobProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
