"""Shared bits of the benchmark scripts: timing and a table that is printed and written to benchmarks/out/."""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path

OUT = Path(__file__).parent / "out"


def timeit(fn, repeat: int = 3):
    """Best and median wall time of `repeat` calls, and the last result."""
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), result


def report(name: str, rows: list[dict]) -> None:
    """Print rows as a table and write them to benchmarks/out/NAME.json and NAME.md."""
    from rich.console import Console
    from rich.table import Table

    cols = list(rows[0])
    t = Table(*cols, title=f"{name}  ({os.cpu_count()} cores)")
    for r in rows:
        t.add_row(*[f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()])
    Console().print(t)
    OUT.mkdir(exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps(rows, indent=2))
    md = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()) + " |" for r in rows]
    (OUT / f"{name}.md").write_text("\n".join(md) + "\n")
