"""The fuzz tests' budget per example (issue 14: 2 s and 500 MB), and what they saw: each
example runs under tracemalloc and a clock of CPU seconds (this process's and its finished
children's: what the input cost, which a loaded machine does not change, where wall time and
hypothesis's deadline would; tests/conftest.py turns that deadline off); its memory is the
larger of the Python heap's peak and the growth of the process's peak RSS (what C code
such as OpenCV's decoders allocates), below 500 MB. The outcomes and the worst time and memory
per class of input are printed when a module ends (pytest -s shows them; `make fuzz` prints
them for the record)."""

import os
import resource
import tracemalloc
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

MEMORY_LIMIT = 500 << 20
TIME_LIMIT_S = 2.0


def cpu_s() -> float:
    """CPU seconds spent so far by this process and the children it has waited for."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class Budget:
    def __init__(self) -> None:
        self.classes: dict[str, dict[str, Any]] = {}

    @contextmanager
    def example(self, name: str) -> Iterator[dict[str, Any]]:
        """Measure one example of input class `name`; set box["outcome"] to what it gave."""
        entry = self.classes.setdefault(name, {"n": 0, "outcomes": Counter(), "s": 0.0, "mb": 0.0})
        started = not tracemalloc.is_tracing()
        if started:
            tracemalloc.start()
        tracemalloc.reset_peak()
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t = cpu_s()
        box: dict[str, Any] = {}
        try:
            yield box
        finally:
            dt = cpu_s() - t
            peak = tracemalloc.get_traced_memory()[1]
            if started:
                tracemalloc.stop()
            grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss) * 1024
            peak = max(peak, grown)
            entry["n"] += 1
            entry["outcomes"][box.get("outcome", "?")] += 1
            entry["s"] = max(entry["s"], dt)
            entry["mb"] = max(entry["mb"], peak / (1 << 20))
        assert peak < MEMORY_LIMIT, f"{name}: {peak / (1 << 20):.0f} MB for one input"
        assert dt < TIME_LIMIT_S, f"{name}: {dt:.1f} CPU s for one input"

    def run(self, name: str, fn: Callable[[], str]) -> str:
        """Measure `fn()`, which returns the name of its outcome."""
        with self.example(name) as box:
            box["outcome"] = fn()
        return box["outcome"]

    def table(self) -> str:
        lines = [f"{'input class':<34} {'tried':>6} {'worst CPU s':>11} {'worst MB':>9}  came back"]
        for name, e in self.classes.items():
            outcomes = ", ".join(f"{k} x{v}" for k, v in e["outcomes"].most_common(6))
            lines.append(f"{name:<34} {e['n']:>6} {e['s']:>11.3f} {e['mb']:>9.2f}  {outcomes}")
        return "\n".join(lines)
