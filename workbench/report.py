"""A part's assessment as one self-contained HTML file an operator can forward or attach to a work order.

Everything is inside the file: inline CSS (with an A4 print stylesheet, so a browser prints it cleanly to PDF) and
the pictures as PNG data URIs: the height grid with the gripper and porous-area circles and, for a part larger than
the gripper, the placement map. The page is a Jinja2 template with autoescaping: a name read from a file (a part
called `<script>.stl`, an object name, a method's error text) is text on the page, never markup.

The core knows no method: the most similar training objects are whatever a method's details list under
`neighbours` (cpd gives them), the recommendation whatever `result["recommendation"]` holds.
"""

from __future__ import annotations

import base64
import io
import math
from datetime import datetime, timezone
from pathlib import Path

from . import recommendation

TEMPLATES = Path(__file__).parent / "templates"


def _env():
    from jinja2 import Environment, FileSystemLoader, StrictUndefined, select_autoescape

    env = Environment(loader=FileSystemLoader(TEMPLATES), autoescape=select_autoescape(["html", "j2"]),
                      undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = num
    return env


def num(value, spec: str = ".3f", none: str = "–") -> str:
    """A number as the report prints it (the tests read the same format back)."""
    if value is None or isinstance(value, bool):
        return none
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    return none if not math.isfinite(v) else format(v, spec)


def png_data_uri(rgb, scale: int = 3, max_px: int = 640) -> str:
    """An (ny, nx, 3) uint8 image as a data: URI of a PNG, scaled up by whole pixels to at most max_px."""
    from PIL import Image

    img = Image.fromarray(rgb, "RGB")
    s = max(1, min(scale, max_px // max(img.width, img.height, 1)))
    if s > 1:
        img = img.resize((img.width * s, img.height * s), Image.NEAREST)
    buf = io.BytesIO()
    img.save(buf, "PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _pred_dict(p) -> dict:
    return p if isinstance(p, dict) else p.to_dict()


def method_rows(result: dict, gripper, mass_kg: float | None, safety: float | None) -> list[dict]:
    rows = []
    for name, p in result["predictions"].items():
        p = _pred_dict(p)
        c = p.get("c_combined")
        row = {"method": name, "c": c, "interval": p.get("interval"), "force_n": p.get("force_n"),
               "dp_bar": p.get("dp_bar"), "force_max_n": gripper.force_n(c) if c is not None else None,
               "graspable": p.get("graspable"), "decision": p.get("decision"), "error": p.get("error"),
               "gated": bool((p.get("details") or {}).get("gate")
                             and not p["details"]["gate"].get("passed", True)),
               "required_dp_bar": None, "holds": None}
        if mass_kg is not None and c is not None:
            dp = recommendation.required_dp_bar(c, mass_kg, safety, gripper)  # as the Assess screen's
            row["holds"] = dp is not None and dp <= gripper.dp_max_bar
            row["required_dp_bar"] = dp if dp is not None and math.isfinite(dp) else None  # C = 0: no vacuum holds
        rows.append(row)
    return rows


def neighbours(result: dict, limit: int = 8) -> list[dict]:
    """The most similar training objects as the methods' details give them (`neighbours`), by method."""
    out = []
    for name, p in result["predictions"].items():
        d = _pred_dict(p).get("details") or {}
        for n in (d.get("neighbours") or [])[:limit]:
            if isinstance(n, dict) and "object" in n:
                out.append({"method": name, "object": str(n["object"]), "category": str(n.get("category", "")),
                            "similarity": n.get("similarity"), "c_combined": n.get("c_combined"),
                            "weight": n.get("weight")})
    return out


def grid_picture(grid, gripper) -> str:
    """The height grid with the gripper (white) and porous-area (orange) circles, as a data URI. A part smaller
    than the gripper is shown cut a little wider than the gripper, so both circles show."""
    from . import render

    circles = [(gripper.diameter_mm, render.CIRCLE_RGB), (gripper.porous_diameter_mm, render.POROUS_RGB)]
    ny, nx = grid.shape
    if max(nx, ny) * grid.d_grid_mm < gripper.diameter_mm + 4 * grid.d_grid_mm:
        grid = grid.cut(gripper.diameter_mm + 4 * grid.d_grid_mm)
    return png_data_uri(render.grid_rgb(grid, circles=circles), scale=4, max_px=560)


def is_large(grid, gripper) -> bool:
    """A part the gripper can be placed on at more than one position: wider than the gripper in x or y."""
    b = grid.meta.get("xy_bounds_mm")
    if b is not None:
        w, h = b[2] - b[0], b[3] - b[1]
    else:
        w, h = grid.shape[1] * grid.d_grid_mm, grid.shape[0] * grid.d_grid_mm
    return max(w, h) > gripper.diameter_mm


def context(result: dict, gripper, mass_kg=None, safety=None, grid=None, placement=None, assessment_id=None,
            operator: str | None = None, when: datetime | None = None) -> dict:
    """Everything the template shows, as plain values (the HTML and the tests read the same dict)."""
    from . import history

    if mass_kg is not None and safety is None:
        safety = 2.0
    when = when or datetime.now(timezone.utc)
    legend = []
    picture = None
    if grid is not None:
        from . import render

        picture = grid_picture(grid, gripper)
        legend = [(label, "#%02x%02x%02x" % tuple(int(x) for x in rgb)) for label, rgb in render.legend(grid)]
    place = None
    if placement is not None:
        from . import placement as placement_mod

        pm = placement
        best = pm.best()
        place = {"picture": png_data_uri(placement_mod.map_rgb(pm), scale=8, max_px=480), "method": pm.method,
                 "best": best, "dp_bar": pm.dp_bar, "n_positions": int(pm.force_n.size),
                 "step_mm": float(pm.x_mm[1] - pm.x_mm[0]) if len(pm.x_mm) > 1 else None,
                 "min_dp_bar": (placement_mod.min_dp_for(best, gripper, mass_kg, safety)
                                if mass_kg is not None else None)}
    g = gripper
    from .gripper import PHYSICAL_FIELDS

    gripper_rows = [(k, getattr(g, k)) for k in ("diameter_mm", "porous_diameter_mm", "a_tmax_mm2", "dp_max_bar",
                                                  "threshold_c", "gate_max_porous_permeability")]
    text_rows = [(k, getattr(g, k)) for k in PHYSICAL_FIELDS if k not in dict(gripper_rows) and getattr(g, k)]
    calibrated = sorted(g.methods)
    intervals = {m: iv for m, iv in sorted(g.intervals.items())}
    v = history.versions()
    return {
        "title": f"{Path(str(result['file'])).name} · {g.name}",
        "file": str(result["file"]), "file_name": Path(str(result["file"])).name,
        "when": when.isoformat(timespec="seconds"), "operator": operator,
        "assessment_id": assessment_id,
        "units": result.get("units"), "pose": result.get("pose"),
        "grid": result.get("grid"), "warnings": result.get("warnings") or [],
        "openings": _openings_line(result.get("openings")),
        "options": result.get("options") or {}, "recommendation": result.get("recommendation"),
        "methods": method_rows(result, g, mass_kg, safety), "neighbours": neighbours(result),
        "mass_kg": mass_kg, "safety": safety, "weight_n": mass_kg * 9.81 if mass_kg is not None else None,
        "picture": picture, "legend": legend, "placement": place,
        "gripper": {"name": g.name, "description": g.description, "rows": gripper_rows, "text_rows": text_rows,
                    "fingerprint": history.calibration_fingerprint(g), "calibrated": calibrated,
                    "intervals": intervals, "dp_max_bar": g.dp_max_bar, "threshold_c": g.threshold_c},
        "versions": v,
    }


def _openings_line(op) -> str | None:
    """Holes vs margin under the gripper (workbench.openings), one line; None when the result has none."""
    if not op:
        return None
    try:
        from .openings import summary

        return summary(op)
    except (ImportError, KeyError, TypeError):
        return None


def render_html(ctx: dict) -> str:
    return _env().get_template("report.html.j2").render(**ctx)


def write_report(result: dict, gripper, path, mass_kg: float | None = None, safety: float | None = None,
                 grid=None, placement=None, assessment_id: int | None = None, operator: str | None = None) -> Path:
    """Write the report of one assessment (`assess.assess`'s result, predictions as Prediction or dicts) to
    `path` atomically; returns the path. Without `grid`, the part's default grid is loaded (from the cache when it
    was assessed) for the picture, if its file is still there."""
    from .atomic import write_bytes

    if grid is None:
        grid = _default_grid(result)
    html = render_html(context(result, gripper, mass_kg, safety, grid, placement, assessment_id, operator))
    path = Path(path)
    write_bytes(path, html.encode("utf-8"))
    return path


def _default_grid(result: dict):
    from . import cache, geometry
    from .errors import WorkbenchError
    from .grid import GridParams

    unit = (result.get("units") or {}).get("unit") or (result.get("options") or {}).get("units") or "mm"
    approach = (result.get("pose") or {}).get("name") or "+z"  # the face the assessment judged
    try:
        geom = geometry.load(result["file"], unit, approach=approach, check_pose=False)
        return cache.grid_for(geom, GridParams())
    except (WorkbenchError, OSError):
        return None


def write_index(entries: list[dict], path, title: str = "Assessments") -> Path:
    """An index.html listing each part's report: entries of {"file_name", "report" (relative href), "methods"
    (the method rows), "error"}."""
    from .atomic import write_bytes

    html = _env().get_template("index.html.j2").render(
        title=title, entries=entries, when=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        versions=__import__("workbench.history", fromlist=["versions"]).versions())
    path = Path(path)
    write_bytes(path, html.encode("utf-8"))
    return path


def report_name(file: str, taken: set) -> str:
    """A report file name for a part: its stem, made safe for any file system, unique among `taken`."""
    import re

    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(file).stem).strip("._") or "part"
    name, k = f"{stem}.html", 2
    while name in taken or name == "index.html":
        name, k = f"{stem}-{k}.html", k + 1
    taken.add(name)
    return name


def placement_for(geom, gripper, method_name: str = "acs", step_mm: float = 10.0, dp_bar=None, options=None,
                  progress=None, existing=None):
    """The placement map of a part larger than the gripper (None for a smaller one, or when the method cannot
    place: it is missing, or it combines other methods' grids). `existing`, a map already made of this part (the
    Assess screen's), is the answer as it is: a map can take minutes (cushion on a 200 mm plate: 198 s)."""
    if existing is not None:
        return existing
    from . import assess, cache, placement
    from .errors import WorkbenchError
    from .grid import GridParams

    base = cache.grid_for(geom, GridParams())
    if not is_large(base, gripper):
        return None
    try:
        method = assess.instantiate([method_name])[0]
        state = assess.state_for(method, gripper)
        params = method.grid_params(gripper, state)
        if not isinstance(params, GridParams):
            return None
        grid = cache.grid_for(geom, params)
        return placement.place(grid, method, gripper, state, step_mm, dp_bar, None, progress, options,
                               base if (options is None or options.gate) else None)
    except WorkbenchError:
        return None


def assess_and_report(part, gripper_name: str, methods: list, out, mass_kg=None, safety=None, dp_bar=None,
                      place_method: str = "acs", step_mm: float = 10.0, gate: bool = True,
                      conservative: bool = False, units: str = "mm", record: bool = True,
                      progress=None) -> tuple[Path, dict]:
    """`workbench report`: load and assess the part, map its placement when it is larger than the gripper,
    record the assessment (unless not `record`) and write the report. Returns (path, result)."""
    from . import assess, cache, geometry, history
    from . import gripper as gripper_mod
    from .grid import GridParams

    g = gripper_mod.get(gripper_name)
    g.check_dp(dp_bar)
    geom, noted = geometry.load_noting(part, units)
    options = assess.Options(gate=gate, conservative=conservative)
    res = assess.assess(geom, g, methods or None, dp_bar, progress=progress, options=options)
    if noted:
        res["warnings"] = noted
    for k, v in history.geometry_fields(geom).items():
        res.setdefault(k, v)
    res.setdefault("units", {"unit": units, "source": "option" if units != "mm" else "assumed"})
    res["options"]["units"] = units
    pm = placement_for(geom, g, place_method, step_mm, dp_bar, options)
    if pm is not None:
        res["placement"] = {"method": pm.method, "best": pm.best(), "dp_bar": pm.dp_bar}
    extra = {"mass_kg": mass_kg, "safety": safety} if mass_kg is not None else None
    aid = history.record(res, g, "report", extra=extra) if record else None
    res["assessment_id"] = aid
    path = write_report(res, g, out, mass_kg, safety, grid=cache.grid_for(geom, GridParams()), placement=pm,
                        assessment_id=aid)
    return path, res


def default_path(file: str, assessment_id: int | None = None) -> Path:
    """Where the TUI writes a report: the workspace's `reports` folder, named after the part (and assessment)."""
    from . import workspace

    taken = {p.name for p in workspace.subdir("reports").glob("*.html")}
    base = Path(file).stem + (f"-{assessment_id}" if assessment_id is not None else "")
    name = report_name(base + ".x", taken)
    return workspace.subdir("reports") / name


def result_of_record(a) -> dict:
    """A stored assessment (`store.Assessment`) in the shape of `assess.assess`'s result, predictions as
    dicts: what the report shows of it without running any method again (no method details are stored)."""
    preds = {}
    for m in a.methods:
        iv = [m.c_low, m.c_high] if m.c_low is not None else None
        preds[m.method] = {"c_combined": m.c_combined, "dp_bar": a.dp_bar, "force_n": m.force_n,
                           "graspable": m.graspable, "decision": m.decision, "error": m.error,
                           "interval": iv, "details": {}}
    summary = a.summary or {}
    out = {"file": a.file, "gripper": a.gripper, "predictions": preds, "options": a.options or {},
           "units": a.units, "pose": a.pose, "grid": summary.get("grid"),
           "warnings": summary.get("warnings"), "recommendation": summary.get("recommendation")}
    return out


def report_of_record(assessment_id: int, path=None, store=None) -> Path:
    """The report of an assessment on record, as it was judged (the stored answers, the part's stored copy for
    the picture); the gripper as it is now, noted when its calibration has changed since."""
    from . import cache, geometry, history
    from . import gripper as gripper_mod
    from .errors import WorkbenchError
    from .grid import GridParams

    a, copy = history.get_record(assessment_id, store)
    g = gripper_mod.get(a.gripper)
    res = result_of_record(a)
    if history.calibration_fingerprint(g) != a.calibration:
        res["warnings"] = list(res.get("warnings") or []) + [
            f"gripper {g.name!r} has been recalibrated since this assessment (calibration {a.calibration} then, "
            f"{history.calibration_fingerprint(g)} now): the gripper table shows it as it is now"]
    grid = None
    src = copy if copy is not None and copy.is_file() else Path(a.file)
    options = a.options or {}
    unit = (a.units or {}).get("unit") or options.get("units") or "mm"
    try:
        geom = geometry.load(src, unit, approach=(a.pose or {}).get("name") or "+z", check_pose=False)
        grid = cache.grid_for(geom, GridParams())
    except (WorkbenchError, OSError):
        pass
    when = datetime.fromisoformat(a.created)
    html = render_html(context(res, g, options.get("mass_kg"), options.get("safety"), grid, None, assessment_id,
                               a.operator, when))
    from .atomic import write_bytes

    path = Path(path) if path else default_path(a.file, assessment_id)
    write_bytes(path, html.encode("utf-8"))
    return path
