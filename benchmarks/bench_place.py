"""Placement over a 400 mm x 400 mm part at 5 mm steps (issue 7 target: under 10 s on 2 cores).

    .venv/bin/python benchmarks/bench_place.py [--method acs]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402


def half_part(n: int = 400):
    """400 x 400 mm heightfield: flat for x < 0, corrugated for x > 0 (1 mm vertex pitch, 320k triangles)."""
    from workbench.geometry import Geometry

    x, y = np.meshgrid(np.linspace(-200, 200, n + 1), np.linspace(-200, 200, n + 1))
    z = np.where(x > 0, 10 + 6 * np.abs(np.sin(x / 5.0)), 10.0)
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return Geometry(v, f, source="half-400", content_hash="bench-half-400")


def main() -> None:
    method_name = sys.argv[sys.argv.index("--method") + 1] if "--method" in sys.argv else "acs"
    from workbench import assess, cache, gripper, placement
    from workbench.executor import get_executor

    g = gripper.get("default")
    method = assess.instantiate([method_name])[0]
    state = assess.state_for(method, g)
    grid = cache.grid_for(half_part(), method.grid_params(g, state))
    rows = []
    for jobs in (1, 2):
        with get_executor("local", jobs) as ex:
            if jobs > 1:
                list(ex.map_unordered(abs, [1, 2]))  # start the workers outside the timing
            t0 = time.perf_counter()
            pm = placement.place(grid, method, g, state, 5.0, None, ex)
            dt = time.perf_counter() - t0
        best = pm.best()
        rows.append({"method": method_name, "workers": jobs, "positions": int(np.isfinite(pm.c_combined).sum()),
                     "seconds": dt, "target_s": 10.0, "ok": "yes" if dt < 10 else "NO",
                     "best_x_mm": best["x_mm"], "best_force_n": best["force_n"]})
    report("bench_place", rows)


if __name__ == "__main__":
    main()
