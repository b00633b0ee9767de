"""The fuzz tests' budget per example, and what they saw: each parser call runs under
tracemalloc and hypothesis's deadline (2 s, tests/conftest.py); its memory is the larger of
the Python heap's peak and the growth of the process's peak RSS (what C code such as OpenCV's
decoders allocates), below 500 MB; the
outcomes, the examples and the worst time and memory per class of input are printed when the
module ends (pytest -s shows them; `make fuzz` prints them for the record)."""

import resource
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
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        tracemalloc.start()
        start = time.perf_counter()
        try:
            outcome = fn()
        finally:
            took = time.perf_counter() - start
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss) * 1024
            peak = max(peak, grown)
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
