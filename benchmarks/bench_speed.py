"""Where people wait (issue 15): start-up, a warm `workbench predict` of a new part with every method, one cpd
prediction against the pool, and `validate` cold and warm (the fit cache), each against its target.

    WORKBENCH_HOME=/tmp/bench-home .venv/bin/python benchmarks/bench_speed.py [--stages start,predict,cpd,validate]
        [--repeat 3] [--methods acs,cpd] [--figures OUT.json] [--compare OLD.json]

`--figures` writes every method's leave-one-out figures (per object: predicted C, interval, decision) of the
validate stage; `--compare` checks them against such a file written by other code (say, main before a speed
change): the row says how far the two disagree, 0 when they are the same to the bit.

Every row gives the wall time and the CPU time (all threads and child processes): on a shared machine the wall
time is an upper bound that grows with the load average (printed), the CPU time is what the work costs, and
CPU / 2 is the floor of the wall time on 2 cores. "New part" means a box of a size no earlier repeat used, so its
grid and cpd pairs are not in any cache; the workspace itself is warm (dataset built, training clouds cached)
after the first stage that needs it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402

TARGETS = {"start": 0.5, "predict": 1.5, "cpd": 1.0, "validate-warm": 60.0, "validate-cold": 180.0}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_cmd(args, env) -> tuple[float, float]:
    c0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run([sys.executable, "-m", "workbench", *args], env=env, check=True, capture_output=True)
    return time.perf_counter() - t0, _children_cpu() - c0


RUN_MM = (time.time_ns() // 1000) % 997 / 1000  # each run's boxes differ from every earlier run's (new geometry)


def new_part(d: Path, i: int) -> Path:
    import trimesh

    path = d / f"box{i}.stl"
    trimesh.creation.box((70.0 + 3.7 * i + RUN_MM, 90.0 + 2.3 * i, 12.0 + i)).export(path)
    return path


def row(work, target, walls, cpus, note=""):
    return {"work": work, "target s": target, "wall s (median)": statistics.median(walls), "wall s (min)": min(walls),
            "cpu s (median)": statistics.median(cpus), "load": round(os.getloadavg()[0], 1), "note": note}


class MethodClock:
    """validate's progress callback that splits wall and CPU seconds by method (its messages start with the
    method's name: "acs (2/9) · leave-one-out 12/31")."""

    def __init__(self):
        self.by_method: dict[str, tuple[float, float]] = {}
        self.current, self.since = None, None

    @staticmethod
    def _now():
        return time.perf_counter(), time.process_time() + _children_cpu()

    def _close(self):
        if self.current is not None:
            (w0, c0), (w1, c1) = self.since, self._now()
            w, c = self.by_method.get(self.current, (0.0, 0.0))
            self.by_method[self.current] = (w + w1 - w0, c + c1 - c0)

    def __call__(self, done, total, text=""):
        name = text.split(" (")[0] if " (" in text else None
        if name and name != self.current:
            self._close()
            self.current, self.since = name, self._now()

    def stop(self) -> dict:
        self._close()
        self.current = None
        return self.by_method


FIGURE_KEYS = ("predicted_c", "in_sample_c", "interval", "decision", "decision_global", "outcome", "error")


def loo_figures(res) -> dict:
    """Per method and object, what `validate` reports of it (the README's accuracy table is made of these)."""
    return {name: {r["name"] + "|" + r["mode"]: {k: r.get(k) for k in FIGURE_KEYS} for r in m.get("per_object", [])}
            | {"_summary": {"loo_rmse_n": m.get("loo_rmse_n"), "error": m.get("error")}}
            for name, m in res["methods"].items()}


def compare_figures(old: dict, new: dict) -> str:
    """'identical', or how many figures differ and the largest difference of a number among them."""
    worst, n_diff, n = 0.0, 0, 0

    def numbers(v):
        return v if isinstance(v, list) else [v]

    for name in sorted(set(old) | set(new)):
        a, b = old.get(name, {}), new.get(name, {})
        for obj in sorted(set(a) | set(b)):
            for k in set(a.get(obj, {})) | set(b.get(obj, {})):
                x, y = a.get(obj, {}).get(k), b.get(obj, {}).get(k)
                n += 1
                if x == y:
                    continue
                n_diff += 1
                try:
                    worst = max(worst, *(abs(p - q) for p, q in zip(numbers(x), numbers(y))))
                except TypeError:  # a decision or an error that differs
                    worst = math.inf
    return "identical" if not n_diff else f"{n_diff} of {n} figures differ, by at most {worst:.3g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stages", default="start,predict,cpd")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default="", help="validate only these (comma-separated); default all")
    ap.add_argument("--fast", action="store_true", help="validate --fast (the methods' fast_params)")
    ap.add_argument("--interval-folds", type=int, default=5, help="validate's interval folds (0: none)")
    ap.add_argument("--figures", help="write the validate stage's per-object figures to this JSON file")
    ap.add_argument("--compare", help="compare the validate stage's figures with this JSON file")
    args = ap.parse_args(argv)
    stages = set(args.stages.split(","))
    os.environ.setdefault("WORKBENCH_HOME", tempfile.mkdtemp(prefix="bench-speed-"))
    env = dict(os.environ)
    parts = Path(tempfile.mkdtemp(prefix="bench-speed-parts-"))
    rows = []

    if "start" in stages:
        res = [run_cmd(["--version"], env) for _ in range(args.repeat)]
        rows.append(row("workbench --version (imports, plugins)", TARGETS["start"], *zip(*res)))

    if "predict" in stages:
        run_cmd(["predict", str(new_part(parts, 0))], env)  # warm-up: dataset, training clouds, calibrations
        res = [run_cmd(["predict", str(new_part(parts, i))], env) for i in range(1, args.repeat + 1)]
        rows.append(row("workbench predict NEW.stl, every method, process included", TARGETS["predict"],
                        *zip(*res), "new part each time: cpd registers it against its shortlist"))

    if "cpd" in stages:
        from workbench import assess, cache, geometry, gripper as gripper_mod
        from workbench_cpd import CPD

        g, m = gripper_mod.get("default"), CPD()
        state = assess.state_for(m, g)
        walls, cpus = [], []
        for i in range(100, 100 + args.repeat):
            grid = cache.grid_for(geometry.load(new_part(parts, i)), m.grid_params())
            c0, t0 = time.process_time(), time.perf_counter()
            pred = m.predict(grid, g, state)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        rows.append(row("cpd: one new part against the 31 objects (empty pairs for it)", TARGETS["cpd"], walls, cpus,
                        f"{pred.details['registered']} registered of a shortlist of {pred.details['shortlist']}"))

    if "validate" in stages:
        from workbench import fits_cache, gripper as gripper_mod
        from workbench.validate import validate

        g = gripper_mod.get("default")
        methods = [m for m in args.methods.split(",") if m] or None
        out = []
        per_method = []
        for label in ("validate-cold", "validate-warm"):
            clock = MethodClock()
            c0, t0 = time.process_time() + _children_cpu(), time.perf_counter()
            res = validate(g, methods=methods, fast=args.fast, interval_folds=args.interval_folds, progress=clock)
            out.append((time.perf_counter() - t0, time.process_time() + _children_cpu() - c0, res))
            per_method.append(clock.stop())
        (w1, c1, r1), (w2, c2, r2) = out
        same = all(r1["methods"][k].get("loo_rmse_n") == r2["methods"][k].get("loo_rmse_n") for k in r1["methods"])
        fits = len(list((Path(os.environ["WORKBENCH_HOME"]) / "cache" / "fits").glob("*.pkl")))
        what = f"validate {args.methods or 'all methods'}{' --fast' if args.fast else ''}, {args.interval_folds} folds"
        rows.append(row(f"{what}: first run in this workspace",
                        TARGETS["validate-cold"], [w1], [c1], f"{fits} fits kept (>= {fits_cache.MIN_SECONDS} s)"))
        rows.append(row("validate again (fits from the fit cache)", TARGETS["validate-warm"], [w2], [c2],
                        "same LOO figures" if same else "LOO FIGURES DIFFER"))
        for name in r1["methods"]:  # where the time went, method by method
            (wa, ca), (wb, cb) = per_method[0].get(name, (0.0, 0.0)), per_method[1].get(name, (0.0, 0.0))
            rows.append(row(f"  {name}: first run", None, [wa], [ca]))
            rows.append(row(f"  {name}: again", None, [wb], [cb]))
        figures = loo_figures(r1)
        if args.figures:
            Path(args.figures).write_text(json.dumps(figures, indent=1))
        if args.compare:
            diff = compare_figures(json.loads(Path(args.compare).read_text()), figures)
            rows.append(row(f"figures against {args.compare}", None, [0.0], [0.0], diff))

    report("speed", rows)


if __name__ == "__main__":
    sys.exit(main())
