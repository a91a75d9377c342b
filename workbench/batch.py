"""One unit of batch work (`workbench predict DIR`, the benchmarks): read a file and assess it, in whichever
process the executor runs it. Above both `assess` and `budget`: a batch worker keeps its own warm method pool."""

from __future__ import annotations

from . import assess
from .budget import Budget, shared_pool
from .errors import WorkbenchError


def predict_path(job: dict) -> dict:
    """A picklable unit of batch work: read one file and assess it. Errors come back in the result (`error`)."""
    from . import geometry
    from . import gripper as gripper_mod

    path = job["file"]
    if job.get("poses"):
        return _predict_poses_job(job)
    try:
        geom, noted = geometry.load_noting(path, job.get("units"), approach=job.get("approach", "+z"),
                                           body=job.get("body"), tolerance_mm=job.get("tolerance_mm"),
                                           surface=job.get("surface") or "auto", outliers=bool(job.get("outliers")))
        g = gripper_mod.get(job.get("gripper", "default"))
        pool = None
        if job.get("budget") is not None:  # (time s, memory GiB): this worker's own warm pool runs the methods
            pool = shared_pool(Budget(*job["budget"]))
        res = assess.assess(geom, g, job.get("methods") or None, job.get("dp_bar"),
                            options=assess.Options(job.get("gate", True), job.get("conservative", False)), pool=pool)
    except WorkbenchError as exc:
        return {"file": path, "error": str(exc)}
    res["predictions"] = {k: {kk: vv for kk, vv in v.to_dict().items() if kk != "method"}
                          for k, v in res["predictions"].items()}
    res["file"] = path
    if noted:
        res["warnings"] = noted
    return res


def _predict_poses_job(job: dict) -> dict:
    """A batch item with --poses: every resting pose of the part (`assess_poses`)."""
    from . import gripper as gripper_mod

    try:
        g = gripper_mod.get(job.get("gripper", "default"))
        read = {k: job.get(k) for k in ("units", "body", "tolerance_mm")}
        return assess.assess_poses(job["file"], g, job.get("methods") or None, job.get("dp_bar"), read,
                                   assess.Options(job.get("gate", True), job.get("conservative", False)))
    except WorkbenchError as exc:
        return {"file": job["file"], "error": str(exc)}
