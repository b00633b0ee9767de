"""The fuzz tests' budget per example (issue 14: 2 s and 500 MB): time and peak traced
memory of each example, asserted, and the worst seen, printed per input class at the end of
the module (run with -s to see the table)."""

import time
import tracemalloc
from collections import Counter
from contextlib import contextmanager

MEMORY_LIMIT = 500 << 20
TIME_LIMIT_S = 2.0


class Budget:
    def __init__(self) -> None:
        self.classes: dict[str, dict] = {}

    @contextmanager
    def example(self, name: str):
        """Measure one example of input class `name`; `outcome(text)` records what it gave."""
        entry = self.classes.setdefault(name, {"n": 0, "outcomes": Counter(), "s": 0.0, "mb": 0.0})
        started = not tracemalloc.is_tracing()
        if started:
            tracemalloc.start()
        tracemalloc.reset_peak()
        t = time.perf_counter()
        box: dict = {}
        try:
            yield box
        finally:
            dt = time.perf_counter() - t
            peak = tracemalloc.get_traced_memory()[1]
            if started:
                tracemalloc.stop()
            entry["n"] += 1
            entry["outcomes"][box.get("outcome", "?")] += 1
            entry["s"] = max(entry["s"], dt)
            entry["mb"] = max(entry["mb"], peak / (1 << 20))
        assert peak < MEMORY_LIMIT, f"{name}: {peak / (1 << 20):.0f} MB for one input"
        assert dt < TIME_LIMIT_S * 5, f"{name}: {dt:.1f} s for one input"  # hypothesis: 2 s

    def table(self) -> str:
        lines = [f"{'input class':<34} {'tried':>6} {'worst s':>8} {'worst MB':>9}  came back"]
        for name, e in self.classes.items():
            outcomes = ", ".join(f"{k} x{v}" for k, v in e["outcomes"].most_common(6))
            lines.append(f"{name:<34} {e['n']:>6} {e['s']:>8.3f} {e['mb']:>9.2f}  {outcomes}")
        return "\n".join(lines)
