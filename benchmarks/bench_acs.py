"""Speed of the analytical contact score (issue 4, item 6), printed as a table.

    .venv/bin/python benchmarks/bench_acs.py [--fast] [--keep-home]

Runs in a throw-away workspace (WORKBENCH_HOME under /tmp) with the shipped paper-training dataset, so the cold
figures really start without any cached grid or S_a_extended table:

1. S_a_extended of one object from a cached grid (load the grid from the cache + steps IV-VII + the fit), the
   median over the 31 training objects; target < 50 ms.
2. The calibration over the default search space (720 combinations x 1001 diameters) for the 31 objects on every
   core: cold (grids built), with grids cached, and with the S_a_extended table memoised; target < 3 min.
3. Leave-one-out validation of `acs` (every fold redoes the parameter search and the regressions); target < 10 min.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fast", action="store_true", help="the --fast search space instead of the default one")
    ap.add_argument("--keep-home", action="store_true", help="keep the temporary workspace")
    args = ap.parse_args()
    home = tempfile.mkdtemp(prefix="bench-acs-")
    os.environ["WORKBENCH_HOME"] = home
    try:
        run(args.fast)
    finally:
        if not args.keep_home:
            shutil.rmtree(home, ignore_errors=True)


def run(fast: bool) -> None:
    from workbench import cache, gripper as gripper_mod, training
    from workbench.calibrate import calibrate
    from workbench.validate import validate
    from workbench_acs import table
    from workbench_acs.method import Acs

    g = gripper_mod.get("default")
    g.methods = {}  # never the shipped calibration: everything here is fitted
    objects = training.training_set(g, progress=lambda *a: None)  # builds paper-training in the temp workspace
    space = Acs(**(Acs.fast_params() if fast else {})).space(g)
    rows = []

    t = time.perf_counter()
    res = calibrate("acs", g, objects=objects, fast=fast)
    rows.append(("calibration, cold (grids built, every core)", time.perf_counter() - t, 180.0))
    table.clear_memo()
    shutil.rmtree(os.path.join(os.environ["WORKBENCH_HOME"], "cache", "acs"), ignore_errors=True)
    t = time.perf_counter()
    calibrate("acs", g, objects=objects, fast=fast)
    rows.append(("calibration, grids cached, table computed", time.perf_counter() - t, 180.0))
    t = time.perf_counter()
    calibrate("acs", g, objects=objects, fast=fast)
    rows.append(("calibration, table memoised (search + fits only)", time.perf_counter() - t, None))

    method = Acs()
    state = res.state
    params = method.grid_params(g, state)
    times = []
    for obj in objects:
        t = time.perf_counter()
        grid = cache.cached_grid(obj.geometry_hash, params)
        method.predict(grid, g, state)
        times.append(time.perf_counter() - t)
    rows.append(("S_a_extended + C of one object from a cached grid (median)", statistics.median(times), 0.050))
    rows.append(("  the same, slowest object", max(times), None))

    t = time.perf_counter()
    val = validate(g, methods=["acs"], objects=objects, fast=fast)
    rows.append(("leave-one-out validation of acs (31 folds)", time.perf_counter() - t, 600.0))

    m = val["methods"]["acs"]
    print(f"\nanalytical contact score, {len(objects)} objects, {space.n_combos} combinations x "
          f"{len(space.diameters_mm)} diameters ({'--fast' if fast else 'default'} search space), "
          f"{os.cpu_count()} cores\n")
    report("bench_acs" + ("_fast" if fast else ""),
           [{"what": name, "seconds": sec, "target_s": "-" if target is None else target,
             "ok": "" if target is None else ("yes" if sec <= target else "NO")} for name, sec, target in rows])
    print(f"\nlinear fit: in-sample RMSE {m['rmse_n']:.1f} N, leave-one-out RMSE {m['loo_rmse_n']:.1f} N, "
          f"{m['false_positives']} false positives, {m['false_negatives']} false negatives (LOO)")


if __name__ == "__main__":
    main()
