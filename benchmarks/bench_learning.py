"""Learning curve: does pulling the part `workbench suggest` ranks first teach the workbench faster than a random
pull? On the 31 paper objects: start from 8 measured, add one at a time (suggest's first choice, or a random
one), refit the method and its per-part intervals on the measured parts only, and score the parts not yet
measured: RMSE of the force, and how many of them are still `test` / decided grasp / reject / false grasp.

    python benchmarks/bench_learning.py [--method cushion] [--fast] [--starts 5] [--random-per-start 4]
        [--until 20] [--folds 3]

Starts are drawn at random (one per start seed); from each start suggest's order is followed, and
`random-per-start` random orders (their seeds differ), so suggest is compared with random from the same starts.
Writes benchmarks/out/learning.{json,md,png}.
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import time

from common import OUT, report


def evaluate(method, measured, unmeasured, gripper, folds: int):
    """Fit on `measured`, per-part intervals from K-fold inside it; the unmeasured parts' decisions."""
    from workbench import decisions, intervals, suggest
    from workbench.validate import _FeatureCache, _predict, _predict_gated

    feats = _FeatureCache(gripper)
    state = method.fit(measured, gripper)
    oof = intervals.cv_predictions(method, measured, gripper, lambda m, o, st: _predict(m, o, gripper, st)[0], folds)
    res = [None if c is None else c - o.c_combined for o, c in oof]
    model = intervals.fit_normalised([feats.vector(o, c) for o, c in oof], res, 0.9)
    q = intervals.conformal_q(res, 0.9)
    cands, sq, counts = [], [], {"test": 0, "grasp": 0, "reject": 0, "false_grasp": 0}
    for o in unmeasured:
        c, _, err, gated = _predict_gated(method, o, gripper, state)
        if c is None:
            continue
        if model is not None:
            iv, _ = intervals.interval_for(model, c, feats.of(o))
        else:
            iv = [max(0.0, c - q), min(1.0, c + q)]
        if gated:
            iv = [0.0, 0.0]
        d = decisions.decide(c, iv, gripper.threshold_c, gated)
        counts[d] += 1
        counts["false_grasp"] += d == "grasp" and o.c_combined < gripper.threshold_c
        sq.append((gripper.force_n(c) - gripper.force_n(o.c_combined)) ** 2)
        cands.append(suggest.Candidate(o.name, c, tuple(iv), d, tuple(feats.vector(o, c) or ()) or None))
    rmse = math.sqrt(sum(sq) / len(sq)) if sq else float("nan")
    return rmse, counts, cands, (model or {}).get("scale")


def curve(method, objects, start, gripper, order: str, seed: int, until: int, folds: int):
    from workbench import suggest
    from workbench.methods import TrainingSet

    rng = random.Random(seed)
    measured = list(start)
    out = []
    while True:
        rest = [o for o in objects if o not in measured]
        rmse, counts, cands, scale = evaluate(method, TrainingSet(measured, "paper"), rest, gripper, folds)
        out.append({"n_measured": len(measured), "rmse_n": rmse, **counts})
        if len(measured) >= until or not rest:
            return out
        if order == "suggest":
            pick = suggest.rank(cands, scale, gripper.threshold_c)[0].name
            nxt = next(o for o in rest if o.name == pick)
        else:
            nxt = rng.choice(rest)
        measured.append(nxt)


def png(rows, path) -> None:
    """Two panels: RMSE on the unmeasured parts and how many of them are still `test`, suggest vs random."""
    from PIL import Image, ImageDraw

    w, h, pad = 900, 380, 50
    img = Image.new("RGB", (w, h), "white")
    dr = ImageDraw.Draw(img)
    xs = [r["n_measured"] for r in rows]
    for panel, (key, title) in enumerate([("rmse_n", "RMSE N on unmeasured parts"),
                                          ("test", "unmeasured parts still 'test'")]):
        x0, x1, y0, y1 = pad + panel * (w // 2), (panel + 1) * (w // 2) - 20, pad, h - pad
        vals = [r[f"{o}_{key}"] for r in rows for o in ("suggest", "random")] + \
               [r[f"random_{key}"] + r[f"random_{key}_sd"] for r in rows]
        top = max(v for v in vals if v == v) * 1.1 or 1.0

        def pt(x, y):
            return (x0 + (x - xs[0]) / max(1, xs[-1] - xs[0]) * (x1 - x0), y1 - y / top * (y1 - y0))

        dr.rectangle([x0, y0, x1, y1], outline="black")
        dr.text((x0, y0 - 30), title, fill="black")
        dr.text((x0, y1 + 8), f"measured parts {xs[0]} … {xs[-1]}", fill="black")
        dr.text((x0 - 45, y0), f"{top:.0f}" if top > 5 else f"{top:.1f}", fill="black")
        band = [pt(r["n_measured"], r[f"random_{key}"] + r[f"random_{key}_sd"]) for r in rows] + \
               [pt(r["n_measured"], max(0.0, r[f"random_{key}"] - r[f"random_{key}_sd"])) for r in rows[::-1]]
        dr.polygon(band, fill=(225, 225, 240))
        for order, colour in (("random", (90, 90, 200)), ("suggest", (210, 60, 40))):
            dr.line([pt(r["n_measured"], r[f"{order}_{key}"]) for r in rows], fill=colour, width=3)
        dr.text((x1 - 190, y0 + 8), "red: suggest  blue: random (± sd)", fill="black")
    img.save(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="cushion")
    ap.add_argument("--fast", action="store_true")
    ap.add_argument("--starts", type=int, default=5)
    ap.add_argument("--random-per-start", type=int, default=4)
    ap.add_argument("--until", type=int, default=20)
    ap.add_argument("--folds", type=int, default=3)
    a = ap.parse_args()

    from workbench import assess, gripper as gripper_mod, training
    from workbench.validate import split_objects

    g = gripper_mod.get("default")
    (method,) = assess.instantiate([a.method])
    if a.fast and hasattr(method, "fast_params"):
        method = type(method)(**method.fast_params())
    objects, _ = split_objects(training.training_set(g))
    objects = list(objects)
    t0 = time.perf_counter()
    runs = {"suggest": [], "random": []}
    for s in range(a.starts):
        start = random.Random(1000 + s).sample(objects, 8)
        runs["suggest"].append(curve(method, objects, start, g, "suggest", 0, a.until, a.folds))
        for r in range(a.random_per_start):
            runs["random"].append(curve(method, objects, start, g, "random", 100 * s + r, a.until, a.folds))
        print(f"start {s + 1}/{a.starts} done, {time.perf_counter() - t0:.0f} s", flush=True)
    rows = []
    for i, n in enumerate(range(8, a.until + 1)):
        row = {"n_measured": n}
        for order, curves in runs.items():
            for key in ("rmse_n", "test", "grasp", "reject", "false_grasp"):
                vals = [c[i][key] for c in curves if i < len(c)]
                row[f"{order}_{key}"] = statistics.fmean(vals)
                if order == "random" and key in ("rmse_n", "test"):
                    row[f"random_{key}_sd"] = statistics.pstdev(vals)
        rows.append(row)
    report("learning", rows)
    OUT.mkdir(exist_ok=True)
    png(rows, OUT / "learning.png")
    print(f"{a.method}{' --fast' if a.fast else ''}: {len(runs['suggest'])} suggest and {len(runs['random'])} random "
          f"curves in {time.perf_counter() - t0:.0f} s; wrote {OUT / 'learning.png'}")


if __name__ == "__main__":
    main()
