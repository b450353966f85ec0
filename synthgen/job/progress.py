"""Progress for long jobs: a live bar on a terminal, a quiet line now and then in a log."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from tqdm import tqdm


class Progress:
    """Counts accepted and rejected frames; shows frames/s and ETA.

    On a TTY this is a tqdm bar; otherwise (CI, SLURM logs, pipes) a plain line at most every
    ``every_s`` seconds, and one at the end, so logs stay readable.
    """

    def __init__(
        self,
        total: int,
        initial: int = 0,
        desc: str = "render",
        stream: TextIO | None = None,
        enabled: bool = True,
        every_s: float = 30.0,
    ) -> None:
        self.stream = stream or sys.stderr
        self.total, self.done, self.rejected = total, initial, 0
        self.enabled = enabled
        self.desc = desc
        self.every_s = every_s
        self._start = self._last = time.monotonic()
        self._initial = initial
        self._bar = None
        if enabled and self.stream.isatty():
            self._bar = tqdm(
                total=total,
                initial=initial,
                desc=desc,
                unit="frame",
                file=self.stream,
                dynamic_ncols=True,
                smoothing=0.1,
            )

    def _rate(self) -> float:
        elapsed = time.monotonic() - self._start
        return (self.done - self._initial) / elapsed if elapsed > 0 else 0.0

    def _line(self) -> str:
        rate = self._rate()
        eta = f"{(self.total - self.done) / rate:.0f} s" if rate > 0 else "?"
        return (
            f"{self.desc}: {self.done}/{self.total} accepted, {self.rejected} rejected, {rate:.2f} frames/s, ETA {eta}"
        )

    def report(self, accepted: int, rejected: int) -> None:
        """Count newly accepted and newly rejected frames (from any worker)."""
        self.rejected += rejected
        if not accepted:
            return
        self.done += accepted
        if self._bar is not None:
            self._bar.update(accepted)
            self._bar.set_postfix(rejected=self.rejected, refresh=False)
        elif self.enabled and time.monotonic() - self._last >= self.every_s:
            self._last = time.monotonic()
            print(self._line(), file=self.stream, flush=True)

    def close(self) -> None:
        """Finish the bar; a plain-line log gets a last line only if this run accepted frames."""
        if self._bar is not None:
            self._bar.set_postfix(rejected=self.rejected)
            self._bar.close()
        elif self.enabled and self.done > self._initial:
            print(self._line(), file=self.stream, flush=True)
