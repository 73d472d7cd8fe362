"""Progress while a run goes: a one-line bar on a terminal, plain lines otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Report simulated time, real-time factor, zone counts and captures."""

    def __init__(self, total_sim_s: float, stream: TextIO | None = None, every_sim_s: float = 10.0) -> None:
        self.total = total_sim_s
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.every = every_sim_s
        self._next = 0.0
        self._last_draw = 0.0
        self._start = time.perf_counter()

    def update(self, sim_t: float, zones: dict[str, int], captured: int, alive: int) -> None:
        wall = time.perf_counter() - self._start
        rtf = sim_t / wall if wall > 0 else 0.0
        zone_text = " ".join(f"{k}:{v}" for k, v in zones.items())
        if self.tty:
            now = time.perf_counter()
            if now - self._last_draw < 0.1 and sim_t < self.total:
                return
            self._last_draw = now
            frac = min(1.0, sim_t / self.total) if self.total > 0 else 1.0
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r[{bar:<30}] {sim_t:6.1f}/{self.total:.0f} s  {rtf:6.1f}x  "
                              f"zones {zone_text}  alive {alive} caught {captured}   ")
            self.stream.flush()
        elif sim_t + 1e-9 >= self._next:
            self._next += self.every
            self.stream.write(f"t={sim_t:7.1f} s  rtf={rtf:7.1f}x  zones {zone_text}  alive={alive} "
                              f"caught={captured}\n")
            self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
