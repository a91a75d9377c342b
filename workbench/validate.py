"""Honest accuracy of every registered method: leave-one-out on a training set, and train-on-training /
predict-validation when validation objects carry measured values (paper 3.3).

Generic over methods: each is instantiated through `assess.instantiate`, fitted with `method.fit` on the objects
it may see, and asked for the held-out object's grid built with `method.grid_params`. Nothing is special-cased by
method name; a method that only classifies (`c_combined` None) is scored on false positives and negatives only.
A method may offer `fast_params()` (a classmethod returning hyperparameters) for `--fast`.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time

from . import assess, decisions, fits_cache, openings
from .errors import MethodError, WorkbenchError
from .gripper import training_hint
from .methods import TrainingObject, TrainingSet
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


@dataclasses.dataclass(eq=False)
class _SharedGrids(TrainingObject):
    """A training object whose grids are read once per validation and then shared by every method, fold and
    prediction (each of the ~9,000 predictions of a full comparison read two or three grid files before)."""

    _grids: dict = dataclasses.field(default_factory=dict, repr=False)
    _gate: dict = dataclasses.field(default_factory=dict, repr=False)

    def grid(self, params):
        if params not in self._grids:
            self._grids[params] = super().grid(params)
        return self._grids[params]

    def __reduce__(self):  # a worker process gets the plain object, not the grids
        return TrainingObject, tuple(getattr(self, f.name) for f in dataclasses.fields(TrainingObject))


def _shared(objects):
    """The objects with their grids shared (see `_SharedGrids`); objects of other kinds (tests) as they are."""
    out = [_SharedGrids(**{f.name: getattr(o, f.name) for f in dataclasses.fields(TrainingObject)})
           if type(o) is TrainingObject else o for o in objects]
    return TrainingSet(out, getattr(objects, "name", ""))


def _gate_inputs(obj, gripper, options):
    """(porous permeability, openings) of the part for the core's gate: a function of the part and the
    gripper's two diameters only, so computed once per object when the object keeps it."""
    if not options.gate:
        return None, None
    key = (float(gripper.diameter_mm), float(gripper.porous_diameter_mm))
    memo = getattr(obj, "_gate", None)
    if memo is not None and key in memo:
        return memo[key]
    from .grid import GridParams

    base = obj.grid(GridParams())
    out = base.s_a_permeability(gripper.porous_diameter_mm), openings.cached(base, gripper)
    if memo is not None:
        memo[key] = out
    return out


def _predict(method, obj, gripper, state, options=None) -> tuple[float | None, bool | None, str | None]:
    """The held-out object's prediction exactly as `workbench predict` makes it: the method's grid(s), then the
    core's gate (paper 4.6) unless switched off."""
    c, g, err, _ = _predict_gated(method, obj, gripper, state, options)
    return c, g, err


def _predict_gated(method, obj, gripper, state, options=None):
    """(C, point verdict, error, gated): `_predict` and whether the gate closed on the part."""
    options = options or assess.Options()
    try:
        pred = method.predict(assess.grids_for(method, gripper, state, obj.grid), gripper, state)
        porous, found = _gate_inputs(obj, gripper, options)
        pred = assess.finish(pred, gripper, porous, options, found)
        gate = pred.details.get("gate")
        return pred.c_combined, pred.graspable, None, bool(gate and not gate["passed"])
    except Exception as exc:  # noqa: BLE001 - one object's failure is that row's error, not the run's
        msg = str(exc) if isinstance(exc, WorkbenchError) else f"{type(exc).__name__}: {exc}"
        return None, None, msg, False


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


class _FeatureCache:
    """Each object's residual-scale features (from its default grid), computed once per validation."""

    def __init__(self, gripper):
        self.gripper = gripper
        self._by_object: dict = {}

    def of(self, obj) -> dict | None:
        from . import intervals
        from .grid import GridParams

        key = getattr(obj, "geometry_hash", None) or obj.name
        if key not in self._by_object:
            try:
                self._by_object[key] = intervals.part_features(obj.grid(GridParams()), self.gripper)
            except Exception:  # noqa: BLE001 - an object without a usable grid gets the global interval
                self._by_object[key] = None
        return self._by_object[key]

    def vector(self, obj, c_pred):
        from . import intervals

        return intervals.feature_vector(c_pred, self.of(obj))


PREFIT_MIN_SECONDS = 2.0  # folds whose fits, each as long as the in-sample fit, add up to less: fitted in turn
PREFIT_MAX_BYTES = 2 << 20  # states larger than this (cpd's clouds) cost more to send back than to fit here


class _FitTask:
    """Picklable: one fit in a worker process, by a new instance of the method (its class and parameters),
    through the fit cache."""

    def __init__(self, method, gripper):
        self.cls, self.params, self.gripper = type(method), method.get_params(), gripper

    def __call__(self, training):
        return fits_cache.cached_fit(self.cls(**self.params), training, self.gripper)


class _Prefitted:
    """The method, its `fit` answered by the states fitted ahead (`_prefit`) where there is one; everything else
    is the method's own."""

    def __init__(self, method, states: dict):
        self._method, self._states = method, states

    def __getattr__(self, name):
        return getattr(self._method, name)

    def fit(self, training, gripper, progress=None):
        state = self._states.pop(training.fingerprint(), None)  # each fold's state is asked for once
        return state if state is not None else self._method.fit(training, gripper, progress=progress)


def _fold_sets(train: TrainingSet, state, interval_folds: int) -> list[TrainingSet]:
    """Every training set that leave-one-out fits on: each object's complement and, with intervals (and no
    stacking residuals of the fit's own), the K folds inside each complement."""
    from . import intervals

    inner = interval_folds and interval_folds > 1 and not (isinstance(state, dict) and state.get("cv_objects"))
    out = []
    for obj in train:
        rest = train.without(obj)
        out.append(rest)
        if inner and len(rest):
            out.extend(fit_on for fit_on, _ in intervals.folds(rest, interval_folds))
    return out


def _prefit(method, gripper, train, state, seconds: float, interval_folds: int, progress=None):
    """The method with its leave-one-out fits (folds and interval folds) made ahead on the core executor's
    workers, every core busy instead of one; the folds that the fit cache holds, or all of them when together they
    are cheap (a mean; not acs-pockets' 186 fits of 15 ms), the state large, the machine has one core or a set
    does not pickle, are left to be fitted in turn.
    The states are those `method.fit` makes (a fit is a pure function of its inputs)."""
    import os
    import pickle

    workers = min(os.cpu_count() or 1, 8)
    most = len(train) * (1 + max(interval_folds or 0, 0))  # folds and interval folds, at most
    if workers < 2 or seconds * most < PREFIT_MIN_SECONDS or not getattr(method, "stores_state", False):
        return method
    try:
        if len(pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)) > PREFIT_MAX_BYTES:
            return method
        task = _FitTask(method, gripper)
        sets = [t for t in _fold_sets(train, state, interval_folds) if not fits_cache.stored(method, t, gripper)]
        pickle.dumps((task, sets[:1]))
    except Exception:  # noqa: BLE001 - a method or an object that does not pickle: fitted in turn
        return method
    if len(sets) < 2 or seconds * len(sets) < PREFIT_MIN_SECONDS:
        return method
    from .executor import TaskError, get_executor

    states = {}
    with get_executor("local", workers, start="auto") as ex:
        for done, (k, st) in enumerate(ex.map_unordered(task, sets), 1):
            if not isinstance(st, TaskError):  # a fold that fails here fails again in turn, with its message
                states[sets[k].fingerprint()] = st
            if progress:
                progress(done, len(sets), "fold fits")  # may raise Cancelled: the executor stops its workers
    return _Prefitted(method, states)


def _out_of_fold(method, state, rest, gripper, predict_c, k: int) -> list:
    """(object, out-of-fold C) for every object of `rest`: from the fit's own stacking residuals when it made
    them (an ensemble), else K-fold inside `rest`."""
    from . import intervals

    if isinstance(state, dict) and state.get("cv_residuals") is not None and state.get("cv_objects"):
        by_name = {o.name: o for o in rest}
        return [(by_name[n], None if r is None else r + by_name[n].c_combined)
                for n, r in zip(state["cv_objects"], state["cv_residuals"]) if n in by_name]
    return intervals.cv_predictions(method, rest, gripper, predict_c, k)


def interval_quality(rows, level: float, folds: int) -> dict:
    """Coverage and widths of the leave-one-out intervals; widths apart for parts like the training data
    (novelty <= 1: as close to their nearest training objects as those are to each other) and unlike it."""
    widths = [r["interval"][1] - r["interval"][0] for r in rows]
    like = [r["interval"][1] - r["interval"][0] for r in rows if (r.get("novelty") or 0) <= 1.0]
    unlike = [r["interval"][1] - r["interval"][0] for r in rows if (r.get("novelty") or 0) > 1.0]
    glob = [r for r in rows if "covered_global" in r]
    return {"level": level, "folds": folds, "n": len(rows),
            "coverage": sum(r["covered"] for r in rows) / len(rows),
            "mean_width_c": statistics.fmean(widths), "median_width_c": statistics.median(widths),
            "mean_width_like_training_c": statistics.fmean(like) if like else None, "n_like_training": len(like),
            "mean_width_unlike_training_c": statistics.fmean(unlike) if unlike else None,
            "n_unlike_training": len(unlike),
            "coverage_global": sum(r["covered_global"] for r in glob) / len(glob) if glob else None,
            "mean_width_global_c": statistics.fmean([r["interval_global"][1] - r["interval_global"][0]
                                                     for r in glob]) if glob else None}


def decision_quality(rows, threshold_c: float, key: str = "decision") -> dict:
    """What the three-way decisions of leave-one-out predictions would have done: counts, false grasps (decided
    grasp, measured below the threshold), graspable parts decided grasp, ungraspable ones decided reject."""
    rows = [r for r in rows if r.get(key)]
    graspable = [r for r in rows if r["measured_c"] >= threshold_c]
    ungraspable = [r for r in rows if r["measured_c"] < threshold_c]
    out = {d: sum(r[key] == d for r in rows) for d in decisions.DECISIONS}
    out.update(
        n=len(rows), n_graspable=len(graspable), n_ungraspable=len(ungraspable),
        false_grasps=sum(r[key] == decisions.GRASP for r in ungraspable),
        false_grasp_objects=[r["name"] for r in ungraspable if r[key] == decisions.GRASP],
        false_rejects=sum(r[key] == decisions.REJECT for r in graspable),
        false_reject_objects=[r["name"] for r in graspable if r[key] == decisions.REJECT],
        graspable_grasp=sum(r[key] == decisions.GRASP for r in graspable),
        ungraspable_reject=sum(r[key] == decisions.REJECT for r in ungraspable),
        decided=sum(r[key] != decisions.TEST for r in rows),
        by_object={r["name"]: r[key] for r in rows})
    return out


def recommend_method(methods: dict) -> dict | None:
    """The method the workbench recommends: no false grasp in leave-one-out, then the most parts decided (grasp
    or reject), then the lower LOO RMSE. None when every method made a false grasp."""
    ok = [(n, m) for n, m in methods.items() if not m.get("error") and m.get("decisions", {}).get("n")
          and m.get("intervals")]
    safe = [(n, m) for n, m in ok if m["decisions"]["false_grasps"] == 0]
    if not safe:
        return None
    name, m = min(safe, key=lambda nm: (-nm[1]["decisions"]["decided"],
                                        nm[1]["loo_rmse_n"] if nm[1]["loo_rmse_n"] is not None else math.inf))
    d = m["decisions"]
    return {"method": name, "false_grasps": 0, "decided": d["decided"], "n": d["n"],
            "graspable_grasp": d["graspable_grasp"], "ungraspable_reject": d["ungraspable_reject"],
            "coverage": m["intervals"]["coverage"],
            "reason": f"no false grasp in leave-one-out and the most parts decided ({d['decided']}/{d['n']}: "
                      f"{d['grasp']} grasp, {d['reject']} reject, {d['test']} test)"}


def validate_method(method, gripper, train: TrainingSet, val: TrainingSet, progress=None, step=(0, 1),
                    options=None, interval_folds: int = 5, level: float = 0.9, label: str | None = None) -> dict:
    """One method: in-sample fit, leave-one-out over `train`, and `val` predicted from a fit on `train`.

    With `interval_folds` (> 1), each leave-one-out fold also gets a split-conformal interval from K-fold residuals
    inside its own training objects (never the held-out one), and the row records the conservative verdict (the
    interval's lower end against the threshold) beside the point verdict."""
    from . import intervals

    options = options or assess.Options()
    # the gripper's stored intervals were fitted on every object: none of them may touch a fold
    gripper = dataclasses.replace(gripper, intervals={})
    features = _FeatureCache(gripper)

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
    t_fit = time.perf_counter()
    full_state = method.fit(train, gripper, progress=inner)
    t_fit = time.perf_counter() - t_fit
    in_sample = {o.name: _predict(method, o, gripper, full_state, options) for o in train}
    n = len(train)
    phase = "leave-one-out fits"
    method = _prefit(method, gripper, train, full_state, t_fit, interval_folds, inner)
    tick(f"leave-one-out 1/{n}")
    loo_rows = []
    for i, obj in enumerate(train, start=1):
        rest = train.without(obj)
        if len(rest) == 0:
            raise MethodError(f"{method.name}: leave-one-out needs at least two training objects")
        state = method.fit(rest, gripper, progress=inner)  # the whole fit again, never seeing `obj`
        c, g, err, gated = _predict_gated(method, obj, gripper, state, options)
        row = _row(obj, gripper, "loo", c, g, err, in_sample[obj.name][0])
        row["gated"] = gated
        if interval_folds and interval_folds > 1 and c is not None:
            oof = _out_of_fold(method, state, rest, gripper, predict_c, interval_folds)
            res_cv = [None if pc is None else pc - o.c_combined for o, pc in oof]
            q = intervals.conformal_q(res_cv, level)
            lo_g, hi_g = max(0.0, c - q), min(1.0, c + q)
            # per part: the residual-scale model fitted on this fold's out-of-fold residuals only
            model = intervals.fit_normalised([features.vector(o, pc) for o, pc in oof], res_cv, level)
            if model is not None:
                (lo, hi), info = intervals.interval_for(model, c, features.of(obj))
            else:
                (lo, hi), info = (lo_g, hi_g), {"interval_kind": "global", "interval_half_width_c": q}
            if gated:
                lo = hi = lo_g = hi_g = 0.0
            row.update(interval=[lo, hi], covered=bool(lo <= obj.c_combined <= hi),
                       conservative_graspable=bool(lo >= gripper.threshold_c),
                       decision=decisions.decide(c, [lo, hi], gripper.threshold_c, gated),
                       interval_global=[lo_g, hi_g], covered_global=bool(lo_g <= obj.c_combined <= hi_g),
                       decision_global=decisions.decide(c, [lo_g, hi_g], gripper.threshold_c, gated),
                       half_width_c=(hi - lo) / 2, novelty=info.get("novelty"),
                       interval_kind=info["interval_kind"])
            row["conservative_outcome"] = _outcome(row["conservative_graspable"], row["measured_graspable"])
        elif c is not None:
            row["decision"] = decisions.decide(c, None, gripper.threshold_c, gated)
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
        out["intervals"] = interval_quality(with_iv, level, interval_folds)
    out["decisions"] = decision_quality(loo_rows, gripper.threshold_c)
    if with_iv:
        out["decisions_global"] = decision_quality(loo_rows, gripper.threshold_c, key="decision_global")
    if residuals:
        # for future parts (not in training): the conformal half-width from every leave-one-out residual
        out["interval_q_c"] = intervals.conformal_q(residuals, level)
        out["interval_n"] = len(residuals)
        # and the per-part model on the same residuals, with each object's features
        ok = [r for r in loo_rows if r["predicted_c"] is not None]
        byname = {o.name: o for o in train}
        model = intervals.fit_normalised([features.vector(byname[r["name"]], r["predicted_c"]) for r in ok],
                                         [r["predicted_c"] - r["measured_c"] for r in ok], level)
        if model is not None:
            out["interval_model"] = model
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
    train, val = split_objects(_shared(objects))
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
            "recommended": recommend_method(results),
            "threshold_c": gripper.threshold_c, "newtons_per_c": gripper.force_n(1.0),
            "n_training": len(train), "n_validation": len(val), "validation_left_out": left_out, "gate": gate, "interval_folds": interval_folds,
            "level": level, "methods": results,
            "seconds": time.perf_counter() - t0}


def stored_intervals(res: dict, level: float) -> dict:
    """What `validate --save-intervals` stores per method: the global half-width and the per-part model, both
    from every leave-one-out residual, and the method's leave-one-out decision record."""
    out = {}
    for name, m in res["methods"].items():
        if m.get("interval_q_c") is None:
            continue
        iv = {"q_c": m["interval_q_c"], "level": level, "n": m["interval_n"]}
        if m.get("interval_model"):
            iv.update({k: m["interval_model"][k] for k in ("kind", "q_norm", "scale")})
        d, q = m.get("decisions") or {}, m.get("intervals") or {}
        if d.get("n"):
            iv["quality"] = {k: d[k] for k in ("n", "grasp", "test", "reject", "decided", "false_grasps",
                                               "graspable_grasp", "ungraspable_reject")}
            iv["quality"].update(coverage=q.get("coverage"), mean_width_c=q.get("mean_width_c"),
                                 loo_rmse_n=m.get("loo_rmse_n"), fast=bool(res.get("fast")))
        out[name] = iv
    return out


def merge_intervals(old: dict, new: dict, recommended: dict | None) -> dict:
    """The gripper's intervals with `new` written over; the recommended flag moves to this run's choice when it
    made one among the methods it validated."""
    merged = {n: dict(iv) for n, iv in (old or {}).items()}
    merged.update({n: dict(iv) for n, iv in new.items()})  # a method validated again loses an old flag
    if recommended and recommended["method"] in new:
        # a run of some methods only: a method it did not validate keeps the flag if its stored record (on as
        # many objects) is better by the same rule (most parts decided, then the lower LOO RMSE), so runs of one
        # method at a time agree
        def rank(name):
            q = merged[name].get("quality") or {}
            return -q.get("decided", 0), q.get("loo_rmse_n") if q.get("loo_rmse_n") is not None else math.inf

        n_now = (new[recommended["method"]].get("quality") or {}).get("n")
        kept = [n for n, iv in merged.items() if iv.get("recommended") and n not in new
                and (iv.get("quality") or {}).get("n") == n_now]  # a record on other objects is no rival
        best = min([recommended["method"], *kept], key=rank)
        for iv in merged.values():
            iv.pop("recommended", None)
        merged[best]["recommended"] = True
    return merged
