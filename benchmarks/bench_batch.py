"""Batch prediction of 100 parts with `acs` and the permeability pre-filter (issue 8: under 60 s on 2 cores), on
the local executor and on a 2-worker Dask LocalCluster (target: within 20 % of local).

    .venv/bin/python benchmarks/bench_batch.py [--parts 100] [--rounds 5]
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402


def make_parts(folder: Path, n: int) -> None:
    """n different parts: boxes, cylinders and spheres of assorted sizes, some with bumps (seeded)."""
    import trimesh

    rng = np.random.default_rng(7)
    for i in range(n):
        kind = i % 4
        if kind == 0:
            m = trimesh.creation.box(rng.uniform(50, 220, 2).tolist() + [10.0])
        elif kind == 1:
            m = trimesh.creation.cylinder(radius=rng.uniform(30, 110), height=20, sections=96)
        elif kind == 2:
            m = trimesh.creation.icosphere(subdivisions=4, radius=rng.uniform(40, 120))
        else:
            base = trimesh.creation.box((200, 200, 10))
            bumps = [trimesh.creation.box((8, 8, rng.uniform(2, 15)),
                                          transform=trimesh.transformations.translation_matrix(
                                              (*rng.uniform(-90, 90, 2), 5))) for _ in range(12)]
            m = trimesh.util.concatenate([base, *bumps])
        m.export(folder / f"part{i:03d}.stl")


def run(folder: Path, executor: str, jobs: int) -> tuple[float, int]:
    import subprocess

    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "workbench", "predict", str(folder), "--json", "--jobs", str(jobs),
                        "--executor", executor, "--method", "acs", "--method", "permeability"],
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    if r.returncode != 0:
        print(r.stderr[-2000:])
    return dt, len(lines)


def _warm(_):
    """Load the plugins and the methods' states in a worker before the clock starts (both engines alike)."""
    from workbench import assess, gripper

    g = gripper.get("default")
    for m in assess.instantiate(["acs", "permeability"]):
        assess.state_for(m, g)
    return 1


def engine_run(folder: Path, executor: str, jobs: int) -> tuple[float, float, int]:
    """(start-up s, batch s, parts) with the executor's workers started and warmed before the batch clock."""
    from workbench import assess, batch
    from workbench.executor import get_executor

    parts = assess.list_parts(folder)
    jobs_list = [{"file": p, "gripper": "default", "methods": ["acs", "permeability"]} for p in parts]
    t0 = time.perf_counter()
    with get_executor(executor, jobs) as ex:
        list(ex.map_unordered(_warm, list(range(jobs * 2))))
        t1 = time.perf_counter()
        n = sum(1 for _ in ex.map_unordered(batch.predict_path, jobs_list))
        t2 = time.perf_counter()
    return t1 - t0, t2 - t1, n


def main() -> None:
    n = int(sys.argv[sys.argv.index("--parts") + 1]) if "--parts" in sys.argv else 100
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else 5
    folder = Path(tempfile.mkdtemp(prefix="wb-batch-"))
    make_parts(folder, n)
    os.environ.setdefault("WORKBENCH_HOME", tempfile.mkdtemp(prefix="wb-bench-"))
    from workbench import assess, gripper

    g = gripper.get("default")
    acs = assess.instantiate(["acs"])[0]
    assess.state_for(acs, g)  # the shipped calibration (or a fit, once, outside the timing)
    rows = []
    # end to end, as a user runs it (cold grid cache, process start-up included)
    os.environ["WORKBENCH_HOME"] = tempfile.mkdtemp(prefix="wb-bench-")
    dt, lines = run(folder, "local", 2)
    rows.append({"run": "CLI end to end", "executor": "local", "workers": 2, "parts": lines, "startup_s": "-",
                 "batch_s": dt, "all_s": f"{dt:.1f}", "target_s": 60.0, "ok": "yes" if dt < 60 else "NO"})
    # The machine's noise (a shared VM: the same run varies by +-25 %) is larger than the difference measured,
    # so the engines run in alternating rounds, each on a cold grid cache, and the medians are compared.
    times: dict[str, list[float]] = {"local": [], "dask": []}
    starts: dict[str, list[float]] = {"local": [], "dask": []}
    for _ in range(rounds):
        for executor in ("local", "dask"):
            os.environ["WORKBENCH_HOME"] = tempfile.mkdtemp(prefix="wb-bench-")  # cold grid cache each time
            start, dt, parts = engine_run(folder, executor, 2)
            times[executor].append(dt)
            starts[executor].append(start)
    local = statistics.median(times["local"])
    for executor in ("local", "dask"):
        dt = statistics.median(times[executor])
        target = 60.0 if executor == "local" else local * 1.2
        rows.append({"run": f"engine (workers warm), median of {rounds}", "executor": executor, "workers": 2,
                     "parts": parts, "startup_s": statistics.median(starts[executor]), "batch_s": dt,
                     "all_s": " ".join(f"{t:.1f}" for t in times[executor]), "target_s": target,
                     "ok": "yes" if dt < target else "NO"})
    rows.append({"run": "dask / local, per round", "executor": "-", "workers": 2, "parts": parts,
                 "startup_s": "-", "batch_s": dt / local,
                 "all_s": " ".join(f"{d / l:.2f}" for d, l in zip(times["dask"], times["local"])),
                 "target_s": 1.2, "ok": "yes" if dt / local < 1.2 else "NO"})
    report("bench_batch", rows)


if __name__ == "__main__":
    main()
