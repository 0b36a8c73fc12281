"""A dependency-free progress bar with rate and ETA, for long pipeline stages.

Writes to stderr; on a non-terminal (CI logs) it prints a line every `log_every_s` seconds
instead of redrawing, so logs stay readable.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _fmt_seconds(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "?"
    seconds = int(seconds)
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Progress:
    """`with Progress(total, "pretrain") as bar: bar.update(1, loss=0.3)`."""

    def __init__(
        self,
        total: int,
        desc: str,
        *,
        initial: int = 0,
        stream: TextIO | None = None,
        log_every_s: float = 10.0,
        enabled: bool = True,
    ) -> None:
        self.total = max(int(total), 1)
        self.desc = desc
        self.count = int(initial)
        self._initial = int(initial)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._log_every_s = log_every_s
        self._start = time.perf_counter()
        self._last_draw = 0.0
        self._postfix = ""

    def update(self, n: int = 1, **postfix: float | str) -> None:
        self.count += n
        if postfix:
            self._postfix = " ".join(
                f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in postfix.items()
            )
        now = time.perf_counter()
        interval = 0.2 if self._tty else self._log_every_s
        if now - self._last_draw >= interval or self.count >= self.total:
            self._draw(now)

    def line(self) -> str:
        elapsed = time.perf_counter() - self._start
        done = self.count - self._initial
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.count) / rate if rate > 0 else float("inf")
        frac = min(self.count / self.total, 1.0)
        bar = "#" * int(frac * 20)
        return (
            f"{self.desc}: [{bar:<20}] {self.count}/{self.total} {100 * frac:3.0f}% "
            f"{rate:.3g}/s elapsed {_fmt_seconds(elapsed)} eta {_fmt_seconds(eta)} {self._postfix}"
        ).rstrip()

    def _draw(self, now: float) -> None:
        self._last_draw = now
        if not self.enabled:
            return
        if self._tty:
            self.stream.write("\r" + self.line() + "\033[K")
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        self._draw(time.perf_counter())
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
