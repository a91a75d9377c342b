"""Honest accuracy of every registered method: leave-one-out on a training set, and train-on-training /
predict-validation when validation objects carry measured values (paper 3.3).

Generic over methods: each is instantiated through `assess.instantiate`, fitted with `method.fit` on the objects
it may see, and asked for the held-out object's grid built with `method.grid_params`. Nothing is special-cased by
method name; a method that only classifies (`c_combined` None) is scored on false positives and negatives only.
A method may offer `fast_params()` (a classmethod returning hyperparameters) for `--fast`.
"""

from __future__ import annotations

import math
import time

from . import assess, fits_cache, openings
from .errors import MethodError, WorkbenchError
from .gripper import training_hint
from .methods import TrainingSet
from .progress import Cancelled


def _instantiate(names, fast: bool) -> list:
    methods = assess.instantiate(list(names) if names else None)
    if fast:
        methods = [type(m)(**m.fast_params()) if hasattr(m, "fast_params") else m for m in methods]
    return [fits_cache.caching(m) for m in methods]  # a run again refits nothing it fitted before


def split_objects(objects) -> tuple[TrainingSet, TrainingSet]:
    """(training, validation) objects with a measured C_combined."""
    name = getattr(objects, "name", "")
    measured = [o for o in objects if o.c_combined is not None and math.isfinite(o.c_combined)]
    train = TrainingSet([o for o in measured if getattr(o, "split", "training") == "training"], name)
    val = TrainingSet([o for o in measured if getattr(o, "split", "training") == "validation"], name)
    return train, val


def seen_in_training(train: TrainingSet, val: TrainingSet) -> tuple[TrainingSet, list[dict]]:
    """The validation objects whose geometry is not among the training objects, and the ones left out (a part
    registered for validation in one dataset and for training in another would be predicted by a fit that saw
    it: its validation figure would not be honest)."""
    by_hash = {}
    for o in train:
        if getattr(o, "geometry_hash", None):
            by_hash.setdefault(o.geometry_hash, []).append(o.name)
    keep, left_out = [], []
    for o in val:
        twins = by_hash.get(getattr(o, "geometry_hash", None) or "")
        if twins:
            left_out.append({"object": o.name, "same_geometry_as": twins})
        else:
            keep.append(o)
    return TrainingSet(keep, val.name), left_out


def load_objects(gripper, dataset: str | None = None) -> TrainingSet:
    """The gripper's measured training objects and, when the store has them, its measured validation objects."""
    from . import training

    objects = training.training_set(gripper, dataset)
    try:
        from .store import Store
    except ImportError:
        return objects
    with Store() as st:
        val = st.training_objects(gripper, dataset, split="validation")
    return TrainingSet(list(objects) + list(val), getattr(objects, "name", dataset or ""))


def _predict(method, obj, gripper, state, options=None) -> tuple[float | None, bool | None, str | None]:
    """The held-out object's prediction exactly as `workbench predict` makes it: the method's grid(s), then the
    core's gate (paper 4.6) unless switched off."""
    options = options or assess.Options()
    try:
        from .grid import GridParams

        pred = method.predict(assess.grids_for(method, gripper, state, obj.grid), gripper, state)
        porous = obj.grid(GridParams()).s_a_permeability(gripper.porous_diameter_mm) if options.gate else None
        found = openings.cached(obj.grid(GridParams()), gripper) if options.gate else None
        pred = assess.finish(pred, gripper, porous, options, found)
        return pred.c_combined, pred.graspable, None
    except Exception as exc:  # noqa: BLE001 - one object's failure is that row's error, not the run's
        msg = str(exc) if isinstance(exc, WorkbenchError) else f"{type(exc).__name__}: {exc}"
        return None, None, msg


def _outcome(grasp_pred, measured_grasp):
    if grasp_pred is None:
        return None
    if grasp_pred and not measured_grasp:
        return "FP"  # predicted >= threshold, measured below: the costly error (3.3)
    if not grasp_pred and measured_grasp:
        return "FN"
    return "TP" if grasp_pred else "TN"


def _row(obj, gripper, mode, c_pred, grasp_pred, error, c_in_sample=None) -> dict:
    threshold = gripper.threshold_c
    measured_grasp = obj.c_combined >= threshold
    f_meas = gripper.force_n(obj.c_combined)
    f_pred = None if c_pred is None else gripper.force_n(c_pred)
    outcome = _outcome(grasp_pred, measured_grasp)
    return {"name": obj.name, "category": obj.category, "split": getattr(obj, "split", "training"), "mode": mode,
            "measured_c": float(obj.c_combined), "predicted_c": c_pred, "in_sample_c": c_in_sample,
            "measured_force_n": f_meas, "predicted_force_n": f_pred,
            "error_n": None if f_pred is None else f_pred - f_meas,
            "measured_graspable": bool(measured_grasp), "predicted_graspable": grasp_pred, "outcome": outcome,
            "error": error}


def _rmse(rows) -> float | None:
    errs = [r["error_n"] for r in rows if r["error_n"] is not None]
    if not errs or len(errs) < len(rows):
        return None  # a method that only classifies, or failed on some object: no honest RMSE
    return math.sqrt(sum(e * e for e in errs) / len(errs))


def summarise(rows) -> dict:
    cats = sorted({r["category"] for r in rows})
    return {
        "rmse_n": _rmse(rows),
        "rmse_by_category_n": {c: _rmse([r for r in rows if r["category"] == c]) for c in cats},
        "false_positives": sum(r["outcome"] == "FP" for r in rows),
        "false_negatives": sum(r["outcome"] == "FN" for r in rows),
        "false_positive_objects": [r["name"] for r in rows if r["outcome"] == "FP"],
        "false_negative_objects": [r["name"] for r in rows if r["outcome"] == "FN"],
        "errors": sum(r["error"] is not None for r in rows),
        "n": len(rows),
    }


def validate_method(method, gripper, train: TrainingSet, val: TrainingSet, progress=None, step=(0, 1),
                    options=None, interval_folds: int = 5, level: float = 0.9, label: str | None = None) -> dict:
    """One method: in-sample fit, leave-one-out over `train`, and `val` predicted from a fit on `train`.

    With `interval_folds` (> 1), each leave-one-out fold also gets a split-conformal interval from K-fold residuals
    inside its own training objects (never the held-out one), and the row records the conservative verdict (the
    interval's lower end against the threshold) beside the point verdict."""
    from . import intervals

    options = options or assess.Options()

    def predict_c(m, o, st):
        return _predict(m, o, gripper, st, options)[0]

    t0 = time.perf_counter()
    done, total = step

    label = label or method.name
    phase = "in-sample fit"  # what is running now, in every message: "acs (2/9) · leave-one-out 12/31 · fits 3/15"

    def tick(next_phase: str):
        nonlocal done, phase
        done += 1
        phase = next_phase
        if progress:
            progress(done, total, f"{label} · {phase}")

    def inner(d, t, msg=""):  # a fit's own progress, shown within the current step
        if progress:
            progress(done, total, f"{label} · {phase} · {msg} {d}/{t}".replace(" ·  ", " · "))

    if progress:
        progress(done, total, f"{label} · {phase}")
    full_state = method.fit(train, gripper, progress=inner)
    in_sample = {o.name: _predict(method, o, gripper, full_state, options) for o in train}
    n = len(train)
    tick(f"leave-one-out 1/{n}")
    loo_rows = []
    for i, obj in enumerate(train, start=1):
        rest = train.without(obj)
        if len(rest) == 0:
            raise MethodError(f"{method.name}: leave-one-out needs at least two training objects")
        state = method.fit(rest, gripper, progress=inner)  # the whole fit again, never seeing `obj`
        c, g, err = _predict(method, obj, gripper, state, options)
        row = _row(obj, gripper, "loo", c, g, err, in_sample[obj.name][0])
        if interval_folds and interval_folds > 1 and c is not None:
            # a method whose fit already made out-of-fold residuals (an ensemble's stacking) offers them
            res_cv = state.get("cv_residuals") if isinstance(state, dict) else None
            if res_cv is None:
                res_cv = intervals.cv_residuals(method, rest, gripper, predict_c, interval_folds)
            q = intervals.conformal_q(res_cv, level)
            lo, hi = max(0.0, c - q), min(1.0, c + q)
            row.update(interval=[lo, hi], covered=bool(lo <= obj.c_combined <= hi),
                       conservative_graspable=bool(lo >= gripper.threshold_c))
            row["conservative_outcome"] = _outcome(row["conservative_graspable"], row["measured_graspable"])
        loo_rows.append(row)
        tick(f"leave-one-out {i + 1}/{n}" if i < n else "validation objects" if val else "done")
    in_rows = [_row(o, gripper, "in_sample", *in_sample[o.name]) for o in train]
    residuals = [r["predicted_c"] - r["measured_c"] for r in loo_rows if r["predicted_c"] is not None]
    out = {
        "description": method.description,
        "params": method.get_params(),
        "rmse_n": _rmse(in_rows),
        "loo_rmse_n": None,
        "false_positives": 0,
        "false_negatives": 0,
        "per_object": loo_rows,
    }
    loo = summarise(loo_rows)
    out.update(loo_rmse_n=loo["rmse_n"], false_positives=loo["false_positives"],
               false_negatives=loo["false_negatives"], rmse_by_category_n=loo["rmse_by_category_n"], loo=loo)
    out["in_sample"] = summarise(in_rows)
    with_iv = [r for r in loo_rows if "interval" in r]
    if with_iv:
        out["conservative"] = {
            "level": level, "folds": interval_folds,
            "coverage": sum(r["covered"] for r in with_iv) / len(with_iv),
            "false_positives": sum(r["conservative_outcome"] == "FP" for r in with_iv),
            "false_negatives": sum(r["conservative_outcome"] == "FN" for r in with_iv),
            "false_positive_objects": [r["name"] for r in with_iv if r["conservative_outcome"] == "FP"],
            "false_negative_objects": [r["name"] for r in with_iv if r["conservative_outcome"] == "FN"],
            "mean_half_width_c": sum((r["interval"][1] - r["interval"][0]) / 2 for r in with_iv) / len(with_iv),
        }
    if residuals:
        # for future parts (not in training): the conformal half-width from every leave-one-out residual
        out["interval_q_c"] = intervals.conformal_q(residuals, level)
        out["interval_n"] = len(residuals)
    if val:
        val_rows = [_row(o, gripper, "validation", *_predict(method, o, gripper, full_state, options)) for o in val]
        tick("done")
        out["validation"] = summarise(val_rows)
        out["validation_rmse_n"] = out["validation"]["rmse_n"]
        out["per_object"] = loo_rows + val_rows
    out["seconds"] = time.perf_counter() - t0
    return out


def validate(gripper, dataset: str | None = None, methods=None, fast: bool = False, progress=None,
             objects=None, gate: bool = True, interval_folds: int = 5, level: float = 0.9) -> dict:
    """Every method side by side (or those named). `objects` overrides the store's training set (tests).
    `gate`: the core's permeability gate on every method, as in `predict`; `interval_folds` 0 skips intervals."""
    if objects is None:
        objects = load_objects(gripper, dataset)
    train, val = split_objects(objects)
    val, left_out = seen_in_training(train, val)
    if not train:
        raise WorkbenchError(f"no training objects with measured C_combined for gripper {gripper.name!r}"
                             + (f" in dataset {dataset!r}" if dataset else "")
                             + f" ({training_hint(gripper.name)})")
    meths = _instantiate(methods, fast)
    per_method = 1 + len(train) + (1 if val else 0)
    total = per_method * len(meths)
    results = {}
    t0 = time.perf_counter()
    for k, m in enumerate(meths):
        try:
            results[m.name] = validate_method(m, gripper, train, val, progress, (k * per_method, total),
                                              assess.Options(gate=gate), interval_folds, level,
                                              label=f"{m.name} ({k + 1}/{len(meths)})")
        except Cancelled:
            raise  # Ctrl-C in the TUI: stop, as KeyboardInterrupt does
        except Exception as exc:  # noqa: BLE001 - one method's failure is its row, not the run's
            msg = str(exc) if isinstance(exc, WorkbenchError) else f"{type(exc).__name__}: {exc}"
            results[m.name] = {"error": msg, "rmse_n": None, "loo_rmse_n": None, "false_positives": None,
                               "false_negatives": None, "per_object": []}
    if progress:
        progress(total, total, "done")
    return {"gripper": gripper.name, "dataset": dataset or getattr(objects, "name", ""), "fast": fast,
            "threshold_c": gripper.threshold_c, "newtons_per_c": gripper.force_n(1.0),
            "n_training": len(train), "n_validation": len(val), "validation_left_out": left_out, "gate": gate, "interval_folds": interval_folds,
            "level": level, "methods": results,
            "seconds": time.perf_counter() - t0}
