"""The fuzz tests' budget per example, and what they saw: each parser call runs under
tracemalloc (peak below 500 MB) and hypothesis's deadline (2 s, tests/conftest.py); the
outcomes, the examples and the worst time and memory per class of input are printed when the
module ends (pytest -s shows them; `make fuzz` prints them for the record)."""

import time
import tracemalloc
from collections import Counter
from collections.abc import Callable
from typing import Any

MEMORY_LIMIT = 500 * 2**20


class Budget:
    def __init__(self) -> None:
        self.seen: dict[str, dict[str, Any]] = {}

    def run(self, kind: str, fn: Callable[[], str]) -> str:
        """Call `fn` (which names its outcome), record time, peak memory and the outcome."""
        tracemalloc.start()
        start = time.perf_counter()
        try:
            outcome = fn()
        finally:
            took = time.perf_counter() - start
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        s = self.seen.setdefault(kind, {"n": 0, "s": 0.0, "bytes": 0, "outcomes": Counter()})
        s["n"] += 1
        s["s"] = max(s["s"], took)
        s["bytes"] = max(s["bytes"], peak)
        s["outcomes"][outcome] += 1
        assert peak < MEMORY_LIMIT, f"{kind}: {peak / 2**20:.0f} MB for one example"
        return outcome

    def table(self) -> str:
        lines = [f"{'input':34} {'tried':>6} {'worst s':>8} {'worst MB':>9}  what came back"]
        for kind, s in self.seen.items():
            what = ", ".join(f"{k} {v}" for k, v in s["outcomes"].most_common())
            lines.append(f"{kind:34} {s['n']:6d} {s['s']:8.3f} {s['bytes'] / 2**20:9.1f}  {what}")
        return "\n".join(lines)
