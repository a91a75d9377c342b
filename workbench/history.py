"""Every assessment on record, and what it was worth once the part was measured.

An assessment (one part judged by every asked method with one gripper) is stored by `record` with what a quality
department needs to trace it: the part's content hash and a copy of its file, units and pose, the gripper and a
fingerprint of its calibration, the workbench's and plugins' versions, time and operator, and each method's C,
interval, verdict, decision and error.

When results are later registered for an object of the same content hash, `scored` compares the last prediction
made before the part was measured with the measured C_combined: the deployment's own accuracy, on the operator's
parts, apart from the paper-set figures of `workbench validate`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sqlite3
import warnings
from datetime import datetime, timezone
from pathlib import Path

from .errors import WorkbenchError
from .methods import prediction_field as _get

SOURCES = ("predict", "batch", "place", "report", "tui")


class RecordWarning(UserWarning):
    """An assessment could not be recorded (the prediction itself stands)."""


@contextlib.contextmanager
def using(store=None):
    """The given store, or the workspace's opened for the block and closed after it."""
    from . import store as store_mod

    if store is not None:
        yield store
        return
    st = store_mod.Store()
    try:
        yield st
    finally:
        st.close()


def get_record(assessment_id: int, store=None):
    """A stored assessment (`store.Assessment`) and the path of the workspace's copy of its part (None without
    one)."""
    with using(store) as st:
        a = st.get_assessment(assessment_id)
        return a, (st.root / a.geometry_file if a.geometry_file else None)


def calibration_fingerprint(gripper) -> str:
    """12 hex digits that change whenever anything a prediction depends on changes: the gripper's physical and
    verdict fields, each method's calibration and the conformal intervals."""
    d = gripper.to_dict()
    d.pop("description", None)
    blob = json.dumps(d, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


_versions: dict = {}


def versions() -> dict:
    """{"workbench": version, "plugins": {plugin: version}} of what is installed and loaded now."""
    from . import __version__
    from .plugins import get_manager

    pm = get_manager().pm
    key = tuple(sorted(n for n, _ in pm.list_name_plugin()))
    if key in _versions:  # reading a distribution's metadata costs ~8 ms a plugin: once per loaded set
        return _versions[key]
    plugins = {}
    for plugin, dist in pm.list_plugin_distinfo():
        name = pm.get_name(plugin) or getattr(plugin, "__name__", "?")
        plugins[name] = getattr(plugin, "__version__", None) or dist.version
    for name, plugin in pm.list_name_plugin():  # on PYTHONPATH without a dist-info: the package's version
        if name not in plugins and not name.startswith("workbench."):
            plugins[name] = getattr(plugin, "__version__", None) or __version__
    _versions[key] = {"workbench": __version__, "plugins": dict(sorted(plugins.items()))}
    return _versions[key]


def _part_hash(path: str, geometry_hash: str | None) -> str:
    """The file's own content hash: what an object registered from the same file carries (`Store.add_object`)."""
    from .geometry import file_hash

    try:
        return file_hash(path)
    except OSError:
        if geometry_hash:
            return geometry_hash
        raise WorkbenchError(f"{path}: cannot read the part to record it") from None



def _finite(x):
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None


def method_rows(predictions: dict) -> list[dict]:
    rows = []
    for name, p in predictions.items():
        iv = _get(p, "interval")
        rows.append({"method": name, "c_combined": _finite(_get(p, "c_combined")),
                     "c_low": _finite(iv[0]) if iv else None, "c_high": _finite(iv[1]) if iv else None,
                     "force_n": _finite(_get(p, "force_n")), "graspable": _get(p, "graspable"),
                     "decision": _get(p, "decision"), "error": _get(p, "error")})
    return rows


def record(result: dict, gripper, source: str = "predict", operator: str | None = None, store=None,
           geometry_hash: str | None = None, extra: dict | None = None) -> int:
    """Store the assessment `result` (what `assess.assess` returns, predictions as Prediction or dicts) of the
    gripper; returns its id. `extra` goes into the options (mass, safety, method, step ...)."""
    from .methods import _jsonable

    if source not in SOURCES:
        raise WorkbenchError(f"unknown assessment source {source!r}")
    path = str(Path(str(result["file"])).expanduser().resolve())
    preds = result.get("predictions") or {}
    dp = next((_get(p, "dp_bar") for p in preds.values() if _get(p, "dp_bar") is not None), None)
    summary = {k: result[k] for k in ("grid", "warnings", "placement", "openings", "recommendation")
               if result.get(k) is not None}
    row = {
        # a shared lab login says nothing about who judged the part: WORKBENCH_OPERATOR names them
        "operator": operator or os.environ.get("WORKBENCH_OPERATOR", "").strip() or None, "source": source, "file": path, "file_name": Path(path).name,
        "geometry_hash": _part_hash(path, geometry_hash),
        "units": json.dumps(_jsonable(result.get("units"))) if result.get("units") else None,
        "pose": json.dumps(_jsonable(result.get("pose"))) if result.get("pose") else None,
        "gripper": gripper.name, "calibration": calibration_fingerprint(gripper),
        "dp_bar": _finite(dp if dp is not None else result.get("dp_bar")),
        "versions": json.dumps(versions()),
        "options": json.dumps(_jsonable({**(result.get("options") or {}), **(extra or {})})),
        "summary": json.dumps(_jsonable(summary)) if summary else None,
    }
    with using(store) as st:
        return st.add_assessment(row, method_rows(preds), geometry_path=path)


def parse_since(text: str | None) -> str | None:
    """An ISO date or date-time (UTC unless it says otherwise) as the stored timestamps' form; `7d` = 7 days ago."""
    if not text:
        return None
    from datetime import timedelta

    t = text.strip()
    if t[:-1].isdigit() and t[-1:] in ("d", "h"):
        delta = timedelta(days=int(t[:-1])) if t[-1] == "d" else timedelta(hours=int(t[:-1]))
        return (datetime.now(timezone.utc) - delta).isoformat(timespec="seconds")
    try:
        when = datetime.fromisoformat(t)
    except ValueError:
        raise WorkbenchError(f"--since {text!r}: give a date (2026-12-01), a date and time "
                             "(2026-12-01T08:00) or an age (7d, 12h)") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return when.astimezone(timezone.utc).isoformat(timespec="seconds")


def assessments(part: str | None = None, since: str | None = None, store=None, **kw) -> list:
    """`Store.assessments` (a list of `store.Assessment`), `since` also as an age (7d, 12h)."""
    with using(store) as st:
        return st.assessments(part=part, since=parse_since(since), **kw)


def reopen(assessment_id: int, store=None) -> dict:
    """A past assessment as a dict (`Assessment.to_dict()`), with `path`: the file to assess again (the original while it holds the same content,
    else the workspace's copy, so a part moved or changed since still opens as it was judged), `units_option` for
    reading it and `same_file` (whether the original path still holds the same content)."""
    from .geometry import file_hash

    record_, copy = get_record(assessment_id, store)
    a = record_.to_dict()
    try:
        same = Path(a["file"]).is_file() and file_hash(a["file"]) == a["geometry_hash"]
    except OSError:
        same = False
    if same:  # the operator's own file: the Assess screen shows its name
        a["path"] = a["file"]
    elif copy is not None and copy.is_file():
        a["path"] = str(copy)
    else:
        raise WorkbenchError(f"assessment {assessment_id}: the part {a['file']} is gone and the workspace holds "
                             "no copy of it")
    a["same_file"] = same
    a["units_option"] = (a.get("units") or {}).get("unit") or (a.get("options") or {}).get("units") or "mm"
    return a


# -- predicted vs measured -----------------------------------------------------------------------------------
def measured_map(st, gripper: str | None = None) -> dict:
    """(geometry_hash, gripper) -> the measured row (the first registered object of that content)."""
    out: dict = {}
    for m in st.measured(gripper):
        out.setdefault((m.geometry_hash, m.gripper), m)
    return out


def earlier_predictions(geometry_hash: str, gripper: str, store) -> dict | None:
    """The last assessment of this content with this gripper: {"id", "created", "calibration", "methods": {name:
    `store.MethodAnswer`}}."""
    rows = store.assessments(geometry_hash=geometry_hash, gripper=gripper)
    if not rows:
        return None
    last = rows[-1]
    return {"id": last.id, "created": last.created, "calibration": last.calibration,
            "methods": {m.method: m for m in last.methods}}


def scored(gripper: str | None = None, store=None, threshold_c: float | None = None) -> dict:
    """Per method, over the measured parts that were assessed before: n, RMSE of C, false grasps (said grasp or
    graspable, measured below the threshold: the part would be dropped), missed grasps (said reject or not
    graspable, measured at or above it), and the running RMSE part by part in the order they were measured.

    For each measured (part, gripper) the last assessment is the one scored (the latest word the workbench gave);
    a part measured with a gripper it was never assessed with is not scored. The threshold is the gripper's own
    unless given."""
    from . import gripper as gripper_mod

    with using(store) as st:
        measured = measured_map(st, gripper)
        rows = st.assessments(gripper=gripper)
    last: dict = {}
    for a in rows:  # oldest first: the last one per (hash, gripper) stays
        last[(a.geometry_hash, a.gripper)] = a
    pairs = sorted(((m, last[k]) for k, m in measured.items() if k in last),
                   key=lambda ma: (ma[0].updated, ma[1].id))
    thresholds: dict = {}
    per: dict = {}
    parts = []
    for m, a in pairs:
        g = m.gripper
        if g not in thresholds:
            try:
                thresholds[g] = threshold_c if threshold_c is not None else gripper_mod.get(g).threshold_c
            except WorkbenchError:
                thresholds[g] = 0.15 if threshold_c is None else threshold_c
        thr = thresholds[g]
        measured_ok = m.c_combined >= thr
        part = {"file_name": a.file_name, "object": m.object, "dataset": m.dataset, "gripper": g,
                "assessment": a.id, "assessed": a.created, "measured": m.updated,
                "c_measured": m.c_combined, "methods": {}}
        for mr in a.methods:
            if mr.c_combined is None:
                continue
            s = per.setdefault(mr.method, {"n": 0, "sse": 0.0, "false_grasps": 0, "missed_grasps": 0,
                                           "running_rmse": []})
            err = mr.c_combined - m.c_combined
            said_grasp = mr.decision == "grasp" if mr.decision else bool(mr.graspable)
            said_reject = mr.decision == "reject" if mr.decision else mr.graspable is False
            s["n"] += 1
            s["sse"] += err * err
            s["false_grasps"] += int(said_grasp and not measured_ok)
            s["missed_grasps"] += int(said_reject and measured_ok)
            s["running_rmse"].append(math.sqrt(s["sse"] / s["n"]))
            part["methods"][mr.method] = {"c_predicted": mr.c_combined, "error": err,
                                          "decision": mr.decision, "graspable": mr.graspable}
        parts.append(part)
    methods = {}
    for name, s in sorted(per.items()):
        methods[name] = {"n": s["n"], "rmse": math.sqrt(s["sse"] / s["n"]), "false_grasps": s["false_grasps"],
                         "missed_grasps": s["missed_grasps"], "running_rmse": s["running_rmse"]}
    return {"n_parts": len(parts), "methods": methods, "parts": parts, "thresholds": thresholds}


def record_placement(out: dict, gripper, geom, units: str = "mm", warn=None) -> int | None:
    """Record a `place` run: the best position's answer is the method's prediction for the part (where the
    operator will put the gripper), the position and the least vacuum go into the summary. A workspace that
    cannot be written is a warning, as for predict."""
    from .decisions import decide
    from .methods import Prediction

    best = out.get("best")
    pred = Prediction(out["method"], None, out["dp_bar"], None, None)
    if best:
        pred.c_combined, pred.force_n = best["c_combined"], best["force_n"]
        pred.graspable = best.get("graspable")
        pred.decision = decide(best["c_combined"], None, gripper.threshold_c, bool(best.get("gated")))
    else:
        pred.error = "no position gives a prediction"
    res = {"file": out["file"], "predictions": {out["method"]: pred}, "options": {"gate": out["gate"]},
           "placement": {k: out.get(k) for k in ("best", "step_mm", "n_positions", "n_evaluated", "n_gated",
                                                   "min_dp_bar", "mass_kg", "safety") if out.get(k) is not None}}
    res.update(geometry_fields(geom))
    try:
        return record(res, gripper, "place", extra={"units": units or (res.get("units") or {}).get("unit") or "mm"})
    except (WorkbenchError, OSError, sqlite3.Error) as exc:
        (warn or (lambda m: warnings.warn(m, RecordWarning, stacklevel=3)))(
            f"assessment not recorded in the history: {exc}")
        return None


def geometry_fields(geom) -> dict:
    """`units` and `pose` of a Geometry as plain dicts, for a result that does not carry them yet (#12 gives
    Geometry these fields; a Geometry without them gives {})."""
    from dataclasses import asdict, is_dataclass

    out = {}
    for k in ("units", "pose"):
        v = getattr(geom, k, None)
        if v is None or callable(v):
            continue
        out[k] = v if isinstance(v, dict) else asdict(v) if is_dataclass(v) else {"name": str(v)}
    return out


def predictions_for(rows: list, store) -> list[dict | None]:
    """For each results row (`store.Result`), what the workbench had predicted for it: the last assessment of the
    same content with the same gripper, per method {c_predicted, error (predicted − measured), decision}, or
    None if never assessed."""
    cache: dict = {}
    out = []
    for r in rows:
        key = (r.geometry_hash, r.gripper)
        if key not in cache:
            cache[key] = earlier_predictions(key[0], key[1], store) if key[0] else None
        last = cache[key]
        if last is None or r.c_combined is None:
            out.append(None)
            continue
        out.append({"assessment": last["id"], "assessed": last["created"], "methods": {
            name: {"c_predicted": m.c_combined, "decision": m.decision,
                   "error": None if m.c_combined is None else m.c_combined - r.c_combined}
            for name, m in last["methods"].items() if m.error is None}})
    return out


def predicted_text(predicted: dict | None) -> str:
    """`acs 0.281 (+0.031), cpd 0.240 (−0.010)`: earlier predictions and their errors, for a table cell."""
    if not predicted:
        return "-"
    parts = []
    for name, m in predicted["methods"].items():
        if m["c_predicted"] is not None:
            parts.append(f"{name} {m['c_predicted']:.3f} ({m['error']:+.3f})")
    return ", ".join(parts) or "-"


CSV_COLUMNS = ("id", "created", "operator", "source", "file", "file_name", "geometry_hash", "unit", "pose",
               "gripper", "calibration", "dp_bar", "workbench_version", "method", "c_combined", "c_low", "c_high",
               "force_n", "graspable", "decision", "error")


def csv_rows(assessments_: list) -> list[dict]:
    """One row per (assessment, method), the columns of CSV_COLUMNS: for a spreadsheet or a quality system."""
    out = []
    for a in (x.to_dict() for x in assessments_):
        base = {k: a[k] for k in ("id", "created", "operator", "source", "file", "file_name", "geometry_hash",
                                  "gripper", "calibration", "dp_bar")}
        base["unit"] = (a.get("units") or {}).get("unit") or (a.get("options") or {}).get("units") or ""
        base["pose"] = (a.get("pose") or {}).get("name") or ""
        base["workbench_version"] = (a.get("versions") or {}).get("workbench") or ""
        for m in a["methods"] or [{}]:
            out.append({**base, **{k: m.get(k) for k in ("method", "c_combined", "c_low", "c_high", "force_n",
                                                          "graspable", "decision", "error")}})
    return out
