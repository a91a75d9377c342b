"""Predict a part with every enabled method: the work behind `workbench predict` and the TUI's assess screen."""

from __future__ import annotations

import contextlib
import contextvars
import os
import statistics
import threading
import time
from dataclasses import dataclass
from typing import Callable

from . import cache, decisions, intervals, leak, openings as openings_mod
from .errors import MethodError, WorkbenchError
from .gripper import training_hint
from .geometry import Geometry
from .grid import GridParams
from .methods import GATE, VERDICT, Prediction, TrainingSet
from .plugins import get_manager

_fitted: dict[tuple, dict] = {}
_fit_locks: dict[tuple, threading.Lock] = {}
_fit_locks_lock = threading.Lock()


def _new_fit_locks() -> None:
    """In a worker forked while another thread held a fit's lock (workbench.budget): that thread is not there to
    release it, so the worker starts with its own locks."""
    global _fit_locks, _fit_locks_lock
    _fit_locks, _fit_locks_lock = {}, threading.Lock()


os.register_at_fork(after_in_child=_new_fit_locks)


@dataclass(frozen=True)
class Options:
    """How raw method answers become verdicts, the same in `predict`, the TUI and `validate`.

    gate: the permeability check at the porous-area diameter gates every method (paper 4.6), with two rules
    (leak.gate): an uncovered margin over the gripper's `gate_max_porous_permeability`, or holes through the part
    under the porous area without pump data, make the part not graspable, C = 0; with pump data the holes' leak
    scales C by the reached/set Δp (the method's own answer stays in details["gate"]["ungated_c_combined"]).
    conservative: graspable only if the lower end of the prediction's interval reaches the threshold (a false
    positive drops parts in production, paper 3.3); without an interval, the point prediction decides.
    """

    gate: bool = True
    conservative: bool = False


def finish(pred: Prediction, gripper, porous_permeability: float | None, options: Options = Options(),
           openings: dict | None = None, features: dict | None = None) -> Prediction:
    """Add the conformal interval, apply the gate and the verdict rule to a method's raw prediction.
    `openings` (openings.measure) tells holes from margin for the gate's two rules (leak.gate); `features`
    (`intervals.part_features` of the part) make a per-part interval where the gripper stores a scale model."""
    if pred.error is not None:
        return pred
    iv = gripper.intervals.get(pred.method)
    if iv and pred.c_combined is not None and pred.interval is None:
        pred.interval, info = intervals.interval_for(iv, pred.c_combined, features)
        pred.details.update(info)
    if pred.c_combined is not None:
        c_for_verdict = pred.interval[0] if (options.conservative and pred.interval) else pred.c_combined
        pred.graspable = bool(c_for_verdict >= gripper.threshold_c)
        pred.details[VERDICT] = "conservative" if (options.conservative and pred.interval) else "point"
    if options.gate and porous_permeability is not None and pred.c_combined is not None:
        gate = leak.gate(porous_permeability, openings, gripper, pred.dp_bar)
        pred.details[GATE] = gate
        if not gate["passed"]:
            gate["ungated_c_combined"] = pred.c_combined
            pred.c_combined = 0.0
            pred.force_n = 0.0
            pred.interval = [0.0, 0.0] if pred.interval is not None else None
            pred.graspable = False
        elif gate["dp_factor"] < 1.0:  # a leak: the pump holds less than the set dp, the force falls with it
            f = gate["dp_factor"]
            gate["ungated_c_combined"] = pred.c_combined
            pred.c_combined *= f
            pred.interval = [pred.interval[0] * f, pred.interval[1] * f] if pred.interval is not None else None
            pred.force_n = gripper.force_n(pred.c_combined, pred.dp_bar)
            gate["leak"] += f": {pred.force_n:.0f} N"
            c_for_verdict = pred.interval[0] if (options.conservative and pred.interval) else pred.c_combined
            pred.graspable = bool(c_for_verdict >= gripper.threshold_c)
    if pred.c_combined is not None:
        gate = pred.details.get(GATE)
        gated = bool(gate and not gate["passed"])
        pred.decision = decisions.decide(pred.c_combined, pred.interval, gripper.threshold_c, gated)
        if gated and gate.get("unknown") and (gate.get("ungated_c_combined") or 0.0) >= gripper.threshold_c:
            pred.decision = decisions.TEST  # unknown cells decide it: a rescan or one pull, not a confident no
    return pred


def instantiate(names: list[str] | None = None) -> list:
    registered = get_manager().methods()
    if not names:
        names = list(registered)
    missing = [n for n in names if n not in registered]
    if missing:
        raise WorkbenchError(f"unknown method(s): {', '.join(missing)} (registered: {', '.join(registered)})")
    return [registered[n]() for n in names]


# what does not depend on the part or its pose, worked out once per assessment or pose survey (`sharing`)
_shared: contextvars.ContextVar[dict | None] = contextvars.ContextVar("workbench_assess_shared", default=None)


@contextlib.contextmanager
def sharing():
    """Inside: the training set and the gripper's fit key are read once, however many methods (and a method's
    bases) and poses ask. A training set read a second time in one survey is the same, and parsing its manifests
    and checking its store took about a third of a small part's assessment per pose."""
    if _shared.get() is not None:  # an outer survey already shares
        yield
        return
    token = _shared.set({})
    try:
        yield
    finally:
        _shared.reset(token)


def _once(kind: str, gripper, make: Callable):
    memo = _shared.get()
    if memo is None:
        return make()
    key = (kind, id(gripper))
    if key not in memo:  # the gripper is kept with its value, so its id is not reused while the memo lives
        memo[key] = (gripper, make())
    return memo[key][1]


# one assessment's raw answers (`raw_answer`): the grids and states they were made from are held with them
_answers: contextvars.ContextVar[dict | None] = contextvars.ContextVar("workbench_assess_answers", default=None)
_scopes = __import__("itertools").count()


# where `default_training` reads a training set: None is the results database; a method pool's worker asks its
# parent instead (workbench.budget: a worker never opens the database)
_training_source: contextvars.ContextVar[Callable | None] = contextvars.ContextVar("workbench_training_source",
                                                                                   default=None)


@contextlib.contextmanager
def shared_in(scope: dict, training_source: Callable | None = None):
    """Inside: what `sharing` and one assessment's raw answers share, kept in `scope` from call to call (a method
    pool's worker answers one method of an assessment per call, workbench.budget); `training_source(gripper)`, when
    given, is where every training set asked for is read (once per scope and gripper)."""
    t1, t2 = _shared.set(scope.setdefault("shared", {})), _answers.set(scope.setdefault("answers", {}))
    t3 = _training_source.set(training_source)
    try:
        yield
    finally:
        _training_source.reset(t3)
        _answers.reset(t2)
        _shared.reset(t1)


def raw_answer(method, grids, gripper, state, dp_bar=None) -> Prediction:
    """`method.predict(grids, gripper, state, dp_bar)`, before intervals and the gate. Within one assessment a
    method that combines others (`ensemble`) gets what those others answered on the very same grid objects with
    the very same state, instead of predicting again (cpd's cloud and neighbours were made twice per part). Each
    caller gets a Prediction and details dict of its own: `finish` sets fields and adds keys on the one it is
    given (a deep copy of every answer cost more than the sharing saved on a small part)."""
    import dataclasses

    memo = _answers.get()
    if memo is None:
        return method.predict(grids, gripper, state, dp_bar)
    key = (method.name, repr(sorted(method.get_params().items())), id(grids), id(state), id(gripper), dp_bar)
    if key not in memo:
        memo[key] = ((grids, state, gripper), method.predict(grids, gripper, state, dp_bar))
    kept = memo[key][1]
    return dataclasses.replace(kept, details=dict(kept.details),
                               interval=None if kept.interval is None else list(kept.interval))


def default_training(gripper) -> TrainingSet:
    from . import training

    source = _training_source.get() or training.training_set
    return _once("training", gripper, lambda: source(gripper))


# fields that name or describe a gripper, or that a fit never reads (its conformal half-widths come after the fit)
_NOT_FIT_INPUTS = ("name", "description", "path", "intervals", "pump_flow_m3_h", "pump_ultimate_vacuum_bar",
                   "pump_curve", "leak_cd")


def gripper_fit_key(gripper) -> str:
    """Everything about a gripper a fit may depend on, not its name: a gripper edited from 150 to 120 mm in the
    same process is another gripper to a fit (its stored calibrations are part of it: `ensemble` reads them)."""
    import json
    from dataclasses import asdict

    def make():
        fields = {k: v for k, v in asdict(gripper).items() if k not in _NOT_FIT_INPUTS}
        return json.dumps(fields, sort_keys=True, default=repr)

    return _once("fit_key", gripper, make)


def state_for(method, gripper, training_provider: Callable | None = None, progress=None) -> dict | None:
    state = method.stored_state(gripper)
    if state is not None or not method.needs_training:
        return state
    training = (training_provider or default_training)(gripper)
    if not training:
        raise MethodError(f"{method.name}: no training objects with measured C_combined for gripper "
                          f"{gripper.name!r} ({training_hint(gripper.name)})")
    key = (method.name, repr(sorted(method.get_params().items())), gripper_fit_key(gripper), training.fingerprint())
    with _fit_locks_lock:
        lock = _fit_locks.setdefault(key, threading.Lock())
    # one fit per key: the TUI runs each method in its own thread and `ensemble` fits `cpd` and `acs` as well,
    # so without the lock a first assessment fitted cpd twice at once on the same cores
    with lock:
        if key not in _fitted:
            _fitted[key] = method.fit(training, gripper, progress=progress)
    return _fitted[key]


def grids_for(method, gripper, state, get_grid: Callable):
    """The grid(s) a method asked for: the dict of `grid_requests` (name -> grid) for a method that needs several,
    else the one grid of `grid_params`. `get_grid(params)` builds or loads one."""
    requests = method.grid_requests(gripper, state)
    if requests is not None:
        return {k: get_grid(p) for k, p in requests.items()}
    return get_grid(method.grid_params(gripper, state))


def part_features(method, gripper, get_grid) -> dict | None:
    """The part's residual-scale features when the gripper's interval for `method` is per part."""
    iv = gripper.intervals.get(method.name) or {}
    if iv.get("kind") != "normalised":
        return None
    return intervals.part_features(get_grid(GridParams()), gripper)


def grid_getter(geom: Geometry, grids: dict | None = None) -> Callable:
    """`get_grid(params)` for one part: each grid built (or loaded from the disk cache) once, kept in `grids`."""
    grids = {} if grids is None else grids

    def get_grid(params: GridParams):
        if params not in grids:
            grids[params] = cache.grid_for(geom, params)
        return grids[params]

    return get_grid


def predict_one(method, geom: Geometry, gripper, dp_bar=None, training_provider=None, get_grid: Callable | None = None,
                options: Options = Options()) -> Prediction:
    """One method on one part; a failing method becomes that method's error, never the caller's crash.

    `get_grid(params) -> HeightGrid` supplies every grid the method (and the gate) asks for; by default each is
    built or loaded from the cache once for this call. A caller running several methods on one part passes one
    getter to share grids (the TUI's is thread-safe)."""
    t0 = time.perf_counter()
    get_grid = get_grid or grid_getter(geom)
    try:
        state = state_for(method, gripper, training_provider)
        pred = raw_answer(method, grids_for(method, gripper, state, get_grid), gripper, state, dp_bar)
        op = porous = None
        if options.gate:
            base = get_grid(GridParams())
            porous = base.s_a_permeability(gripper.porous_diameter_mm)
            op = openings_mod.cached(base, gripper, geom)
        pred = finish(pred, gripper, porous, options, op, part_features(method, gripper, get_grid))
    except Exception as exc:  # noqa: BLE001 - reported as this method's error
        msg = str(exc) if isinstance(exc, WorkbenchError) else f"{type(exc).__name__}: {exc}"
        dp = gripper.dp_max_bar if dp_bar is None else dp_bar
        pred = _gated_instead(method.name, dp, gripper, get_grid, options, msg) or Prediction(
            method.name, None, dp, None, None, error=msg)
    pred.seconds = time.perf_counter() - t0
    return pred


def _gated_instead(name: str, dp_bar: float, gripper, get_grid, options: Options, error: str):
    """A method that failed on a part the gate closes answers as every other method does there (C = 0, reject),
    with its failure kept in the gate's details: a tiny part is not "error" for one method and "no" for the next."""
    if not options.gate:
        return None
    try:
        porous = get_grid(GridParams()).s_a_permeability(gripper.porous_diameter_mm)
    except Exception:  # noqa: BLE001 - no grid: the method's own error stands
        return None
    if porous <= gripper.gate_max_porous_permeability:
        return None
    pred = Prediction(name, 0.0, dp_bar, 0.0, False, details={GATE: {
        "passed": False, "s_a_permeability_porous": float(porous), "max": gripper.gate_max_porous_permeability,
        "ungated_c_combined": None, "ungated_error": error}})
    pred.interval = [0.0, 0.0] if name in gripper.intervals else None
    pred.decision = decisions.decide(0.0, pred.interval, gripper.threshold_c, True)
    return pred


def assess(geom: Geometry, gripper, methods=None, dp_bar=None, training_provider=None, progress=None,
           grid_params: GridParams | None = None, options: Options = Options(), pool=None) -> dict:
    """Every method's answer for a part, plus the permeability summary of its default grid. With a `pool`
    (budget.MethodPool) each method answers in its worker under the pool's time and memory budget."""
    t0 = time.perf_counter()
    from .guards import check_part

    check_part(geom)  # before any grid or method: a part in the wrong units must not take the machine's memory
    methods = instantiate(methods) if methods is None or isinstance(methods[0], str) else methods
    grids: dict = {}
    get_grid = grid_getter(geom, grids)
    base_params = grid_params or GridParams()
    base = get_grid(base_params)
    n_total, n_perm = base.count_in_disc(gripper.diameter_mm)
    summary = {
        "d_grid_mm": base.d_grid_mm,
        "builder": base_params.builder,
        "n_total": n_total,
        "n_perm": n_perm,
        "s_a_permeability": n_perm / n_total if n_total else 1.0,
        "s_a_permeability_porous": base.s_a_permeability(gripper.porous_diameter_mm),
    }
    if not geom.is_mesh:  # which cells the scan saw by enough points (the paper's sample threshold, 3.1.2)
        from . import clouds

        summary["coverage"] = clouds.coverage_summary(base, gripper.diameter_mm, gripper.porous_diameter_mm)
    found = openings_mod.cached(get_grid(GridParams()), gripper, geom)  # the gate's grid: holes vs margin
    preds = {}
    scope = f"{os.getpid()}-{next(_scopes)}"  # one assessment: its methods share in a pool's worker too
    token = _answers.set({})  # this part's raw answers, for methods that combine others; gone with the part
    try:
        with sharing():
            for i, m in enumerate(methods):
                if progress:
                    progress(i, len(methods), f"method {m.name}")
                if pool is not None and training_provider is None:  # the worker shares as this loop does
                    preds[m.name] = pool.predict(m, geom, gripper, dp_bar, options, grids, scope=scope)[0]
                else:
                    preds[m.name] = predict_one(m, geom, gripper, dp_bar, training_provider, get_grid, options)
    finally:
        _answers.reset(token)
    if progress:
        progress(len(methods), len(methods), "done")
    out = {"file": geom.source, "gripper": gripper.name, "units": dict(geom.units), "pose": dict(geom.pose),
           "grid": summary, "openings": found, "predictions": preds,
           "options": {"gate": options.gate, "conservative": options.conservative},
           "seconds": time.perf_counter() - t0}
    out["recommendation"] = decisions.recommend(out, gripper)
    return out


def list_parts(directory) -> list[str]:
    """The geometry files in a folder (by the registered extensions), sorted by name."""
    from pathlib import Path

    exts = set(get_manager().formats())
    return sorted(str(p) for p in Path(directory).iterdir() if p.is_file() and p.suffix.lower().lstrip(".") in exts)


# --- every resting pose (poses.py only knows poses: assessing them lives here, beside `assess`) ------------------------------------------------------------------------------------------

def assess_poses(path, gripper, methods, dp_bar=None, read: dict | None = None, options=None, progress=None) -> dict:
    """Each resting pose of the part above POSES_MIN_PROBABILITY assessed by every method, most likely first, and
    the index of the best (most methods graspable, then the highest median C)."""
    import time
    import warnings

    from . import geometry
    from .poses import POSES_MIN_PROBABILITY, apply, footprint_mm, resting_poses

    t0 = time.perf_counter()
    read = dict(read or {})
    read.pop("approach", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom = geometry.load(path, read.get("units"), approach="+z", body=read.get("body"),
                             tolerance_mm=read.get("tolerance_mm"), check_pose=False)
        notes: list[str] = []
        found = [p for p in resting_poses(geom, notes) if p.probability >= POSES_MIN_PROBABILITY]
    noted = [str(w.message) for w in caught] + notes
    rows = []
    options = options or Options()
    methods = instantiate(methods) if methods is None or isinstance(methods[0], str) else methods
    with sharing():  # the training set and fit keys once for every pose, not once per pose
        for i, pose in enumerate(found):
            if progress:
                progress(i, len(found), f"pose {pose.name}")
            posed = apply(geom, pose)
            res = assess(posed, gripper, methods, dp_bar, options=options)
            rows.append({"pose": pose.to_dict(), "face_up_mm": list(footprint_mm(geom, pose)), "grid": res["grid"],
                         "predictions": {k: {kk: vv for kk, vv in v.to_dict().items() if kk != "method"}
                                         for k, v in res["predictions"].items()}})
    if progress:
        progress(len(found), len(found), "done")
    return {"file": str(path), "gripper": gripper.name, "units": dict(geom.units), "min_probability":
            POSES_MIN_PROBABILITY, "poses": rows, "best": _best_pose(rows), "warnings": noted,
            "seconds": time.perf_counter() - t0}


def _best_pose(rows: list[dict]) -> int | None:
    scored = []
    for i, r in enumerate(rows):
        answered = [p for p in r["predictions"].values() if not p.get("error") and p.get("graspable") is not None]
        if answered:  # a classifier (permeability) answers yes/no without a C
            cs = [p["c_combined"] for p in answered if p.get("c_combined") is not None]
            n_yes = sum(bool(p["graspable"]) for p in answered)
            scored.append((n_yes, statistics.median(cs) if cs else -1.0, -i))
    return -max(scored)[2] if scored else None
