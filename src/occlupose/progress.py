"""Progress reporting: a bar on a terminal, one line per stage anywhere else.

A tqdm bar redraws itself with carriage returns many times a second; written into a log file or a CI
console that is a flood (``make demo > log`` wrote 35 KB of redraws). :func:`progress` gives a tqdm
bar when the stream is a terminal and otherwise a quiet counter that writes one line when the stage
ends, e.g. ``tracking (ours): 300 frames in 12.4 s``.
"""

from __future__ import annotations

import sys
import time

__all__ = ["progress"]


class _OneLine:
    """The stand-in for a tqdm bar off a terminal: counts, and writes one line when closed."""

    def __init__(self, iterable, total, desc: str, unit: str, initial: int, stream):
        self.iterable, self.total, self.desc, self.unit = iterable, total, desc, unit
        self.n, self.stream, self.started = initial, stream, time.perf_counter()
        self._closed = False

    def __iter__(self):
        try:
            for item in self.iterable:
                yield item
                self.n += 1
        finally:
            self.close()

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix_str(self, *args, **kwargs) -> None:
        pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        of = f"/{self.total}" if self.total is not None and self.total != self.n else ""
        print(f"{self.desc}: {self.n}{of} {self.unit}s in {time.perf_counter() - self.started:.1f} s", file=self.stream, flush=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def progress(iterable=None, *, total: int | None = None, desc: str = "", unit: str = "it", enabled: bool = True,
             initial: int = 0, stream=None):
    """``tqdm(iterable, ...)`` when ``enabled`` and ``stream`` (default: standard error) is a
    terminal; one line at the end of the stage when it is not; nothing at all when not ``enabled``.
    Iterate over it, or use it as a context manager with ``update()`` (as a tqdm bar)."""
    stream = sys.stderr if stream is None else stream
    if total is None and iterable is not None and hasattr(iterable, "__len__"):
        total = len(iterable)
    if enabled and getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, initial=initial, file=stream)
    if not enabled:
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, initial=initial, disable=True)
    return _OneLine(iterable, total, desc, unit, initial, stream)
