"""Calibrate a method to a gripper: fit it on the gripper's training set and store the learned state in the
gripper's `[methods.NAME]` table. A new membrane is new results plus one `workbench calibrate`.

`calibrate` only computes; `accept` writes. A method's `fit` may put bulky diagnostics under a "report" key of its
state: they are returned to the caller and never stored. Ctrl-C (KeyboardInterrupt) or `Cancelled` from the
progress callback propagates out of `calibrate` before anything is written, so no half calibration exists.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field

from . import assess, gripper as gripper_mod
from .errors import MethodError, WorkbenchError
from .gripper import training_hint


@dataclass
class CalibrationResult:
    method: str
    gripper: str
    state: dict  # what is stored in [methods.NAME]
    report: dict = field(default_factory=dict)  # diagnostics: curves, fitted values (never stored)
    n_objects: int = 0
    objects: list = field(default_factory=list)
    dataset: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"method": self.method, "gripper": self.gripper, "dataset": self.dataset,
                "n_objects": self.n_objects, "objects": self.objects, "state": self.state, "report": self.report,
                "seconds": self.seconds}


def _method(method_name: str, fast: bool):
    (method,) = assess.instantiate([method_name])
    if not method.stores_state:
        raise MethodError(f"{method_name}: this method keeps no calibration in the gripper "
                          f"(it is fitted on the training set when needed)")
    if fast:
        method = type(method)(**method.fast_params())
    return method


def calibrate(method_name: str, gripper, dataset: str | None = None, progress=None, fast: bool = False,
              objects=None) -> CalibrationResult:
    """Fit `method_name` on the gripper's training objects (from `dataset`, or every dataset); write nothing.
    `objects` overrides the store's training set (tests)."""
    from .validate import split_objects

    if isinstance(gripper, str):
        gripper = gripper_mod.get(gripper)
    method = _method(method_name, fast)
    if objects is None:
        from . import training

        objects = training.training_set(gripper, dataset)
    train, _ = split_objects(objects)
    if not train:
        raise WorkbenchError(f"no training objects with measured C_combined for gripper {gripper.name!r}"
                             + (f" in dataset {dataset!r}" if dataset else "")
                             + f" ({training_hint(gripper.name)})")
    t0 = time.perf_counter()
    fitted = method.fit(train, gripper, progress=progress)
    report = copy.deepcopy(fitted.get("report", {})) if isinstance(fitted, dict) else {}
    state = copy.deepcopy(method.storable(fitted))
    if isinstance(state, dict):  # what `refit.new_results` knows the last fit by, whatever the method stores
        import datetime as _dt

        from .training import digests

        state.setdefault("n_objects", len(train))
        state.setdefault("training_fingerprint", train.fingerprint())
        state.setdefault("training_digests", digests(train))
        state.setdefault("calibrated_at", _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat())
    return CalibrationResult(method.name, gripper.name, state, report, len(train), train.names,
                             dataset or getattr(objects, "name", ""), time.perf_counter() - t0)


def accept(result: CalibrationResult, gripper=None):
    """Store the calibration in the gripper's `[methods.NAME]` table (in the workspace); returns the path."""
    if gripper is None or isinstance(gripper, str):
        gripper = gripper_mod.get(gripper or result.gripper)
    if gripper.name != result.gripper:
        raise WorkbenchError(f"calibration is for gripper {result.gripper!r}, not {gripper.name!r}")
    if result.method == LEAK:  # a field of the gripper, not a method's state
        gripper.leak_cd = float(result.state["leak_cd"])
    else:
        gripper.methods = {**gripper.methods, result.method: copy.deepcopy(result.state)}
    path = gripper_mod.save(gripper)
    return path


LEAK = "leak"  # `calibrate -m leak`: the leak model's discharge coefficient, from attempts with a reached Δp


def leak_samples(gripper, dataset: str | None = None, store=None) -> list[dict]:
    """The gripper's attempts with a reached Δp below the set one on parts with holes under the porous area, each
    with the holes' area: what the leak model can be fitted to. An attempt that reached the set Δp only bounds the
    leak from above, and a part without holes says nothing about holes."""
    from . import cache, geometry, openings
    from .grid import GridParams
    from .store import Store

    own = store is None
    st = Store() if own else store
    try:
        rows = [a for a in st.all_attempts(dataset) if a.gripper == gripper.name
                and a.dp_reached_bar is not None and a.dp_reached_bar < 0.98 * a.dp_bar]
        holes: dict = {}
        out = []
        for a in rows:
            key = (a.dataset, a.object)
            if key not in holes:
                geom = geometry.load(st.geometry_path(a.object, a.dataset))
                found = openings.measure(cache.grid_for(geom, GridParams()), gripper, geom)
                holes[key] = found["porous"]["holes_mm2"] if found["n_holes"] else 0.0
            if holes[key] > 0:
                out.append({**a.to_dict(), "holes_mm2": holes[key]})
        return out
    finally:
        if own:
            st.close()


def calibrate_leak(gripper, dataset: str | None = None, store=None) -> CalibrationResult:
    """Fit the leak model's C_d (leak.calibrate_cd) to registered attempts; never from geometry alone."""
    from . import leak

    if isinstance(gripper, str):
        gripper = gripper_mod.get(gripper)
    t0 = time.perf_counter()
    samples = leak_samples(gripper, dataset, store)
    try:
        fit = leak.calibrate_cd([(s["holes_mm2"], s["dp_reached_bar"], s["dp_bar"]) for s in samples], gripper)
    except ValueError as exc:
        raise WorkbenchError(f"leak calibration for {gripper.name!r}: {exc} (register attempts with the Δp they "
                             "reached: `workbench results add OBJECT --dp SET --force N --reached BAR`)") from None
    report = {"attempts": [{k: s[k] for k in ("id", "object", "dataset", "dp_bar", "dp_reached_bar", "holes_mm2")}
                           for s in samples], **fit, "cd_before": gripper.leak_cd}
    names = sorted({s["object"] for s in samples})
    return CalibrationResult(LEAK, gripper.name, {"leak_cd": fit["leak_cd"]}, report, len(names), names,
                             dataset or "", time.perf_counter() - t0)


@dataclass
class RefitResult:
    """One method refitted by `calibrate --all`: its calibration and its per-part interval from K-fold
    out-of-fold residuals on the same objects, with what changed."""

    calibration: CalibrationResult
    interval: dict | None
    n_before: int | None  # objects the stored calibration was fitted on
    new_results: bool  # the stored calibration's objects differ from today's
    cv_rmse_n: float | None
    cv_rmse_before_n: float | None


def refit_all(gripper, dataset: str | None = None, progress=None, fast: bool = False, folds: int = 5,
              level: float = 0.9, objects=None, methods=None) -> list[RefitResult]:
    """Refit every method the gripper has a calibration for (or `methods`), and its interval, from the store's
    results. Writes nothing; `accept_all` stores them."""
    import math

    from . import intervals
    from .validate import _FeatureCache, _predict, split_objects

    if isinstance(gripper, str):
        gripper = gripper_mod.get(gripper)
    if objects is None:
        from . import training

        objects = training.training_set(gripper, dataset)
    train, _ = split_objects(objects)
    from .plugins import get_manager

    registered = get_manager().methods()
    names = list(methods) if methods else [n for n in gripper.methods
                                           if n in registered and registered[n].stores_state]
    bare = dataclasses.replace(gripper, intervals={})  # no stored interval touches the refit
    feats = _FeatureCache(bare)
    out = []
    for k, name in enumerate(names):
        def step(d, t, msg="", _k=k, _name=name):
            if progress:
                progress(_k, len(names), f"{_name} · {msg} {d}/{t}")

        old = gripper.methods.get(name) or {}
        cal = calibrate(name, gripper, dataset, progress=step, fast=fast, objects=objects)
        method = _method(name, fast)
        oof = intervals.cv_predictions(method, train, bare, lambda m, o, st: _predict(m, o, bare, st)[0], folds,
                                       progress=step)
        res = [None if c is None else c - o.c_combined for o, c in oof]
        model = intervals.fit_normalised([feats.vector(o, c) for o, c in oof], res, level)
        ok = [r for r in res if r is not None]
        cv_rmse = gripper.force_n(1.0) * math.sqrt(sum(r * r for r in ok) / len(ok)) if ok else None
        before = (gripper.intervals.get(name) or {})
        iv = None
        if model is not None:
            iv = {**{k2: model[k2] for k2 in ("kind", "q_norm", "scale", "level", "n", "q_c")}, "folds": folds,
                  "cv_rmse_n": cv_rmse}
            if before.get("quality"):  # the leave-one-out record stays, marked as made on other objects
                iv["quality"] = {**before["quality"], "stale": before.get("n") != len(ok)}
            if before.get("recommended"):
                iv["recommended"] = True
        fp_before = old.get("training_fingerprint")
        out.append(RefitResult(cal, iv, old.get("n_objects"), bool(fp_before) and fp_before != train.fingerprint(),
                               cv_rmse, before.get("cv_rmse_n") or (before.get("quality") or {}).get("loo_rmse_n")))
        if progress:
            progress(k + 1, len(names), f"{name} done")
    return out


def accept_all(results: list[RefitResult], gripper):
    """Store every refitted calibration and interval in the gripper at once; returns the path."""
    if isinstance(gripper, str):
        gripper = gripper_mod.get(gripper)
    apply_all(results, gripper)
    return gripper_mod.save(gripper)


def apply_all(results: list[RefitResult], gripper) -> None:
    """Every refitted calibration and interval into the gripper in memory (written by the caller)."""
    for r in results:
        gripper.methods = {**gripper.methods, r.calibration.method: copy.deepcopy(r.calibration.state)}
        if r.interval is not None:
            gripper.intervals = {**gripper.intervals, r.calibration.method: copy.deepcopy(r.interval)}
