"""Speed of the dataset work: building the shipped datasets, loading a training set, registering results.

Run: .venv/bin/python benchmarks/bench_datasets.py   (uses a throw-away workspace)
Target (issue 3): `workbench dataset build paper-training` in well under a minute.
"""

from __future__ import annotations

import os
import tempfile
import time


def main() -> None:
    os.environ["WORKBENCH_HOME"] = tempfile.mkdtemp(prefix="bench-datasets-")
    from workbench import datasets, gripper
    from workbench.store import Store
    from workbench.training import training_set

    rows = []

    def timed(label, fn):
        t0 = time.perf_counter()
        out = fn()
        rows.append((label, time.perf_counter() - t0))
        return out

    timed("import + plugin manager", lambda: datasets.generate("plate", {}))
    with Store() as st:
        timed("build paper-training (31 objects, first time)", lambda: datasets.build_dataset("paper-training", st))
        timed("build paper-training again (no change)", lambda: datasets.build_dataset("paper-training", st))
        timed("build validation (23 objects)", lambda: datasets.build_dataset("validation", st))
        g = gripper.get("default")
        ts = timed("training_set(default)", lambda: training_set(g))
        timed(f"load all {len(ts)} training geometries", lambda: [o.load_geometry() for o in ts])
        timed("100 x add_attempts (15 attempts each)",
              lambda: [st.add_attempts("Flat surface", g, [(0.21 + 0.05 * (k % 5), 150.0 + k) for k in range(15)])
                       for _ in range(100)])
        timed("results() of every pair", lambda: st.results())
    w = max(len(r[0]) for r in rows)
    print(f"{'step':<{w}}  seconds")
    for label, s in rows:
        print(f"{label:<{w}}  {s:7.2f}")


if __name__ == "__main__":
    main()
