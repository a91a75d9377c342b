"""Which part to pull next: rank assessed but unmeasured parts by how much one test pull would settle.

A pull settles the part itself when its decision is `test`, and it teaches the residual-scale model most where
measured parts are far: after it, every other `test` part to which it would be the nearest measured part (in the
scale model's standardised features) gets a neighbour that resembles it, so its interval can narrow. The score
is (own test) + (other test parts it would be the nearest measured part of); ties go to the wider interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import decisions, intervals


@dataclass(frozen=True)
class Candidate:
    name: str
    c_combined: float
    interval: tuple[float, float] | None
    decision: str | None
    vector: tuple[float, ...] | None  # intervals.feature_vector of the part


@dataclass(frozen=True)
class Suggestion:
    name: str
    score: float
    settles_itself: bool
    helps: tuple[str, ...]  # the other `test` parts it would be the nearest measured part of
    width_c: float
    reason: str


def rank(candidates: list[Candidate], scale: dict | None, threshold_c: float) -> list[Suggestion]:
    """Candidates best first. `scale` is the stored scale model (`intervals.ScaleModel.to_dict`) of the measured
    parts; without one, only the parts' own decisions and widths rank them."""
    model = intervals.ScaleModel.from_dict(scale) if scale else None
    with_vec = [c for c in candidates if c.vector is not None]
    near_measured, z = {}, {}
    if model is not None and with_vec:
        zs = model._z(np.array([c.vector for c in with_vec], float))
        zt = (model.x - model.mean) / model.std
        d_measured = np.sqrt(((zs[:, None, :] - zt[None, :, :]) ** 2).sum(-1)).min(axis=1)
        for c, zi, dm in zip(with_vec, zs, d_measured):
            z[c.name], near_measured[c.name] = zi, float(dm)
    tests = [c for c in candidates if c.decision == decisions.TEST]
    out = []
    for c in candidates:
        own = c.decision == decisions.TEST
        helps = []
        if c.name in z:
            for o in tests:
                if o.name != c.name and o.name in z and \
                        float(np.sqrt(((z[o.name] - z[c.name]) ** 2).sum())) < near_measured[o.name]:
                    helps.append(o.name)
        width = (c.interval[1] - c.interval[0]) if c.interval else 0.0
        parts = []
        if own:
            parts.append(f"its own decision is test ({c.interval[0]:.2f}–{c.interval[1]:.2f} straddles "
                         f"{threshold_c:g}): the pull settles it")
        else:
            parts.append(f"already decided {c.decision or '–'}")
        if helps:
            parts.append(f"it would be the nearest measured part of {len(helps)} other test part"
                         f"{'s' if len(helps) > 1 else ''} ({', '.join(helps[:3])}{', …' if len(helps) > 3 else ''})")
        out.append(Suggestion(c.name, float(own) + len(helps), own, tuple(helps), width, "; ".join(parts)))
    out.sort(key=lambda s: (-s.score, -s.width_c, s.name))
    return out


def candidates_from(paths, gripper, method_name: str | None = None, units: str = "mm", progress=None):
    """(method name, candidates, the method's stored scale model) for parts given as files: each assessed with
    the recommended method (or `method_name`), its per-part interval and decision. Parts whose geometry is a
    measured object of the gripper are left out (nothing to learn from pulling them again)."""
    from . import assess, geometry
    from .errors import WorkbenchError
    from .grid import GridParams

    name = method_name or decisions.recommended_method(gripper)
    if name is None:
        raise WorkbenchError(f"no recommended method for gripper {gripper.name!r}: name one with --method, or run "
                             "`workbench validate --save-intervals` first")
    (method,) = assess.instantiate([name])
    measured = _measured_hashes(gripper)
    out, skipped = [], []
    for i, path in enumerate(paths):
        if progress:
            progress(i, len(paths), str(path))
        geom, _ = geometry.load_noting(path, units)
        if getattr(geom, "content_hash", None) in measured:
            skipped.append(str(path))
            continue
        get_grid = assess.grid_getter(geom)
        p = assess.predict_one(method, geom, gripper, get_grid=get_grid)
        if p.error or p.c_combined is None:
            skipped.append(str(path))
            continue
        feats = intervals.part_features(get_grid(GridParams()), gripper)
        vec = intervals.feature_vector(p.c_combined, feats)
        out.append(Candidate(str(path), p.c_combined, tuple(p.interval) if p.interval else None, p.decision,
                             tuple(vec) if vec else None))
    iv = gripper.intervals.get(name) or {}
    return name, out, iv.get("scale"), skipped


def _measured_hashes(gripper) -> set:
    try:
        from . import training

        return {o.geometry_hash for o in training.training_set(gripper) if o.geometry_hash}
    except Exception:  # noqa: BLE001 - no store, no dataset: nothing is measured
        return set()
