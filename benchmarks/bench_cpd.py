"""Speed and fidelity of the CPD similarity method on the paper's 31 training objects (full 1 mm grids).

    WORKBENCH_HOME=/tmp/bench-home .venv/bin/python benchmarks/bench_cpd.py [--stages fit,predict,matrix,agree]
        [--queries 8] [--ref-pool 7] [--json OUT] [--pairs-out PAIRS.json] [--pairs-compare OLD.json]

Stages (each prints a table):
  fit      first fit (grids + clouds built and cached) and a second fit (everything from the cache)
  predict  one leave-one-out prediction per object against the other 30, each with an EMPTY pair cache:
           seconds per prediction (target < 5 s on 2 cores), the leave-one-out RMSE in N (paper: 33.6 N)
  matrix   the full 31 x 31 similarity matrix from an empty pair cache (target <= 60 s wall, issue 15); CPU
           seconds include the worker processes'. --pairs-out/--pairs-compare: every pair's result (residual,
           start rotation, pose) written as exact hex floats / compared with another code version's
  agree    the fast search against the slow reference (CPD at 2 mm from all 12 start rotations, scale fixed,
           scored the same way) for queries from different shape families, each held out of its pool:
           shared objects of the two top-5 (target >= 4) and |C_fast - C_ref| (target < 0.02).
           The reference costs about a minute per pair, so it is run on the fast search's `--ref-pool` best
           objects (its top 5 and the next ones), not on all 30: a check of the ranking and of C among the
           likely neighbours, not of the screening (the tests check the whole pool on small grids).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FAMILY_QUERIES = [  # one per shape family of the paper's training set
    "Small flat surface 100 mm", "Tetrahedron concave 90°", "Corrugated surface 30 mm", "Structured beads 10 mm/ 20%",
    "Cylinder 150 mm convex", "Edge 90° concave", "Orb 150 mm concave", "Edge 120° convex", "Cylinder 100 mm concave",
    "Orb 100 mm convex",
]


def table(title, cols, rows):
    widths = [max(len(str(c)), *(len(str(r[i])) for r in rows)) if rows else len(str(c)) for i, c in enumerate(cols)]
    print(f"\n{title}")
    print("  ".join(str(c).ljust(w) for c, w in zip(cols, widths)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(str(v).ljust(w) for v, w in zip(r, widths)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stages", default="fit,predict,matrix,agree")
    ap.add_argument("--queries", type=int, default=8)
    ap.add_argument("--ref-pool", type=int, default=7)
    ap.add_argument("--ref-symmetry", action="store_true",
                    help="reference: register start rotations that symmetry makes equivalent once")
    ap.add_argument("--json", dest="json_out")
    ap.add_argument("--pairs-out", help="matrix: write every pair's result (residual, start rotation, pose) here")
    ap.add_argument("--pairs-compare", help="matrix: compare every pair's result with a --pairs-out of other code")
    args = ap.parse_args(argv)
    stages = set(args.stages.split(","))
    if not os.environ.get("WORKBENCH_HOME"):
        os.environ["WORKBENCH_HOME"] = tempfile.mkdtemp(prefix="bench-cpd-")

    from workbench import gripper as gripper_mod, training
    from workbench_cpd import CPD
    from workbench_cpd.clouds import make_cloud
    from workbench_cpd.pairs import PairCache, similarity
    from workbench_cpd.registration import CPDParams, register_reference

    g = gripper_mod.get("default")
    ts = training.training_set(g, progress=lambda *a: None)
    print(f"{len(ts)} training objects, gripper {g.name} ({g.diameter_mm:g} mm), {os.cpu_count()} cores, "
          f"WORKBENCH_HOME={os.environ['WORKBENCH_HOME']}")
    m = CPD()
    out = {"params": m.get_params()}
    tmp = Path(tempfile.mkdtemp(prefix="bench-cpd-pairs-"))

    def fresh_cache(name):
        return PairCache(tmp / f"{name}.sqlite")

    if "fit" in stages:
        t = time.perf_counter()
        state = m.fit(ts, g)
        t_first = time.perf_counter() - t
        t = time.perf_counter()
        state = m.fit(ts, g)
        t_second = time.perf_counter() - t
        table("fit", ["fit", "seconds"], [["first (grids/clouds cached now, or before)", f"{t_first:.2f}"],
                                          ["again (from the cache)", f"{t_second:.3f}"]])
        out["fit"] = {"first_s": t_first, "again_s": t_second}

    if "predict" in stages:
        rows, secs, cpus, errs = [], [], [], []
        for i, obj in enumerate(ts):
            rest = ts.without(obj.name)
            state = m.fit(rest, g)
            m.pair_cache = fresh_cache(f"predict-{i}")
            grid = obj.grid(m.grid_params())
            t, c0 = time.perf_counter(), time.process_time()
            pred = m.predict(grid, g, state)
            dt, cpu = time.perf_counter() - t, time.process_time() - c0
            m.pair_cache = None
            secs.append(dt)
            cpus.append(cpu)
            err = g.force_n(pred.c_combined) - g.force_n(obj.c_combined)
            errs.append(err)
            rows.append([obj.name, f"{dt:.2f}", f"{cpu:.2f}", pred.details["registered"], f"{obj.c_combined:.3f}",
                         f"{pred.c_combined:.3f}", f"{err:+.1f}", pred.details["top_object"]])
        rmse = math.sqrt(sum(e * e for e in errs) / len(errs))
        table("leave-one-out predictions, each from an empty pair cache",
              ["object", "wall s", "cpu s", "registered", "C meas", "C pred", "err N", "most similar"], rows)
        print(f"prediction wall seconds: median {statistics.median(secs):.2f}, max {max(secs):.2f} (target < 5); "
              f"CPU seconds (both cores together): median {statistics.median(cpus):.2f}, max {max(cpus):.2f}; "
              f"load average now {os.getloadavg()[0]:.1f}")
        print(f"leave-one-out RMSE {rmse:.1f} N at {g.dp_max_bar:g} bar (paper: 33.6 N)")
        out["predict"] = {"median_s": statistics.median(secs), "max_s": max(secs), "median_cpu_s": statistics.median(cpus),
                          "max_cpu_s": max(cpus), "loo_rmse_n": rmse,
                          "rows": rows}

    if "matrix" in stages:
        state = m.fit(ts, g)
        m.pair_cache = fresh_cache("matrix")
        pairs = capture_pairs(m.pair_cache)
        t, c0, load0 = time.perf_counter(), cpu_with_workers(), os.getloadavg()[0]
        rms, stats = m.engine(g).matrix(state["clouds"])
        dt, cpu = time.perf_counter() - t, cpu_with_workers() - c0
        m.pair_cache = None
        sim = similarity(rms, float(state["length_mm"]))
        table("31 x 31 similarity matrix from an empty cache",
              ["pairs", "registered", "wall s", "cpu s (with workers)", "cpu / cores", "load", "target"],
              [[stats["pairs"], stats["computed"], f"{dt:.1f}", f"{cpu:.1f}", f"{cpu / (os.cpu_count() or 1):.1f}",
                f"{load0:.1f}-{os.getloadavg()[0]:.1f}", "<= 60 s wall (issue 15; < 600 before)"]])
        out["matrix"] = {"seconds": dt, "cpu_s": cpu, **stats, "names": state["names"], "similarity": sim.tolist()}
        if args.pairs_out:  # every pair's residual and pose, to compare code versions to the bit
            Path(args.pairs_out).write_text(json.dumps(pairs, indent=0, sort_keys=True))
        if args.pairs_compare:
            print(f"pair results against {args.pairs_compare}: {compare_pairs(pairs, args.pairs_compare)}")

    if "agree" in stages:
        names = [n for n in FAMILY_QUERIES if n in ts.names][: args.queries]
        cp = m.cloud_params(g)
        p = CPDParams(n_rotations=int(m.params["n_rotations"]), outlier_weight=float(m.params["outlier_weight"]))
        clouds = {o.name: make_cloud(o.grid(m.grid_params()), cp, key=o.geometry_hash) for o in ts}
        c_of = {o.name: o.c_combined for o in ts}
        rows, res = [], []
        for q in names:
            rest = ts.without(q)
            mk = CPD(candidates=max(args.ref_pool, int(m.params["candidates"])))
            state = mk.fit(rest, g)
            nb = mk.neighbours(clouds_grid(ts, q, m), g, state)
            fast_top = nb[:5]
            w = np.array([r["similarity"] for r in fast_top])
            c_fast = float((w / w.sum()) @ [r["c_combined"] for r in fast_top])
            pool = [r["object"] for r in nb[: args.ref_pool]]
            length = float(state["length_mm"])
            t = time.perf_counter()
            ref = []
            for name in pool:
                a, b = sorted([clouds[q], clouds[name]], key=lambda c: c.key)  # the same canonical order
                ref.append((float(similarity(register_reference(a, b, p, use_symmetry=args.ref_symmetry).rms_mm,
                                             length)), name))
            ref.sort(key=lambda x: (-x[0], x[1]))
            ref_top = ref[:5]
            wr = np.array([s for s, _ in ref_top])
            c_ref = float((wr / wr.sum()) @ [c_of[n] for _, n in ref_top])
            shared = len({r["object"] for r in fast_top} & {n for _, n in ref_top})
            dt = time.perf_counter() - t
            fast_s = {r["object"]: r["similarity"] for r in nb}
            max_ds = max(abs(fast_s[n] - s) for s, n in ref)
            rows.append([q, shared, f"{c_fast:.4f}", f"{c_ref:.4f}", f"{abs(c_fast - c_ref):.4f}", f"{max_ds:.3f}",
                         f"{dt:.0f}"])
            res.append({"query": q, "shared": shared, "c_fast": c_fast, "c_ref": c_ref,
                        "fast_top5": [r["object"] for r in fast_top], "ref_top5": [n for _, n in ref_top],
                        "max_similarity_diff": max_ds, "reference_s": dt})
            print(f"  {q}: shared {shared}/5, C fast {c_fast:.4f} ref {c_ref:.4f} ({dt:.0f} s)", flush=True)
            if args.json_out:
                Path(args.json_out).write_text(json.dumps({**out, "agree": res}, indent=1))
        table(f"fast search vs slow reference (2 mm, all {p.n_rotations} rotations) on each query's "
              f"{args.ref_pool} best objects",
              ["query", "shared top-5", "C fast", "C ref", "|dC|", "max |ds|", "ref s"], rows)
        out["agree"] = res
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(out, indent=1))
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)


def cpu_with_workers() -> float:
    """CPU seconds of this process and of its ended children (the matrix's worker processes)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def capture_pairs(cache) -> dict:
    """Every pair result the matrix stores, pose included (the cache keeps only rms and rotation)."""
    got, put = {}, cache.put

    def keep(settings, a, b, r):
        got[f"{a} {b}"] = [r.rms_mm.hex(), float(r.rotation_deg).hex(), [float(v).hex() for v in np.ravel(r.matrix)],
                           [float(v).hex() for v in np.ravel(r.translation)], int(r.registrations)]
        put(settings, a, b, r)

    cache.put = keep
    return got


def compare_pairs(got: dict, path) -> str:
    old = json.loads(Path(path).read_text())
    if set(old) != set(got):
        return f"not the same pairs ({len(set(old) ^ set(got))} differ)"
    fields = ["rms", "rotation", "matrix", "translation", "registrations"]
    bad = {f: sum(old[k][i] != got[k][i] for k in got) for i, f in enumerate(fields)}
    return "identical to the bit" if not any(bad.values()) else \
        "DIFFERENT: " + ", ".join(f"{f} in {n} pairs" for f, n in bad.items() if n)


def clouds_grid(ts, name, m):
    obj = [o for o in ts if o.name == name][0]
    return obj.grid(m.grid_params())


if __name__ == "__main__":
    sys.exit(main())
