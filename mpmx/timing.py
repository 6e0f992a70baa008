"""Wall-clock time per phase of a run (locate, material, assembly, contact, ghost, solve, ...)."""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager


class Timer:
    """Accumulates seconds per named phase: ``with timer("solve"): ...``."""

    def __init__(self):
        self.totals: dict[str, float] = defaultdict(float)
        self.counts: dict[str, int] = defaultdict(int)

    @contextmanager
    def __call__(self, phase: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[phase] += time.perf_counter() - t0
            self.counts[phase] += 1

    def reset(self) -> None:
        self.totals.clear()
        self.counts.clear()
