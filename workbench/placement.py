"""Placement (paper 2.2, future work there): slide the gripper disc over a part larger than the gripper and map the
predicted force at each position; the best position and, for a mass and safety factor, the least pressure
difference that holds the part: dp = m g S / (C A_tmax).

Every position's answer goes through the core's verdict exactly as `predict` does (`assess.finish`): the
permeability gate at the porous-area diameter, now at that position (its two rules: the uncovered margin, and holes
of the part under the porous area there, `openings.holes_grid`), and the same Δp range (`Gripper.check_dp`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import forces
from .grid import HeightGrid
from .methods import GATE


@dataclass
class PlacementMap:
    x_mm: np.ndarray  # (nx,) centres of the positions
    y_mm: np.ndarray  # (ny,)
    c_combined: np.ndarray  # (ny, nx); NaN where not evaluated or the method gave no C
    force_n: np.ndarray
    dp_bar: float
    method: str
    seconds: float = 0.0
    graspable: np.ndarray | None = None  # (ny, nx) bool, the verdict at each evaluated position
    gated: np.ndarray | None = None  # (ny, nx) bool: C set to 0 by the permeability gate
    s_a_porous: np.ndarray | None = None  # (ny, nx) S_a_permeability of the porous area (NaN: not evaluated)

    def best(self) -> dict | None:
        if not np.isfinite(self.force_n).any():
            return None
        # of the positions within 0.1 % of the best force, the one nearest the middle of the part: on a broad
        # plateau the middle leaves the most margin for positioning error
        f = np.where(np.isfinite(self.force_n), self.force_n, -np.inf)
        near = f >= f.max() - 1e-3 * abs(f.max())
        X, Y = np.meshgrid(self.x_mm - self.x_mm.mean(), self.y_mm - self.y_mm.mean())
        iy, ix = np.unravel_index(np.argmin(np.where(near, np.hypot(X, Y), np.inf)), f.shape)
        out = {"x_mm": float(self.x_mm[ix]), "y_mm": float(self.y_mm[iy]),
               "c_combined": float(self.c_combined[iy, ix]), "force_n": float(self.force_n[iy, ix])}
        if self.graspable is not None:
            out["graspable"] = bool(self.graspable[iy, ix])
        if self.s_a_porous is not None and np.isfinite(self.s_a_porous[iy, ix]):
            out["s_a_permeability_porous"] = float(self.s_a_porous[iy, ix])
            out["gated"] = bool(self.gated[iy, ix])
        return out


def positions(grid: HeightGrid, step_mm: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """Disc centres on a step_mm lattice over the part's x-y bounding box (whole steps from its centre)."""
    c = grid.reference_centre_mm()
    b = grid.meta.get("xy_bounds_mm")
    if b is None:
        x, y = grid.cell_centres_mm()
        b = [x.min(), y.min(), x.max(), y.max()]
    nx = int(math.floor((b[2] - b[0]) / 2 / step_mm))
    ny = int(math.floor((b[3] - b[1]) / 2 / step_mm))
    return c[0] + np.arange(-nx, nx + 1) * step_mm, c[1] + np.arange(-ny, ny + 1) * step_mm


def porous_permeability(grid: HeightGrid, diameter_mm: float, centres_mm, beyond_open: bool = True) -> np.ndarray:
    """S_a_permeability (Eq. 2) of the disc at each centre, equal to `grid.s_a_permeability(diameter_mm, centre)`:
    the window and the radii are computed as `HeightGrid.cut` computes them (cells beyond the grid count as
    permeable, unless `beyond_open` is False: counting holes, openings.holes_grid), the disc mask once per distinct
    sub-cell offset, so a position costs one masked sum."""
    centres_mm = np.asarray(centres_mm, float).reshape(-1, 2)
    out = np.empty(len(centres_mm))
    if grid.inside is not None:  # an already cut grid: its own disc mask applies as well
        for k, (x, y) in enumerate(centres_mm):
            out[k] = grid.s_a_permeability(diameter_mm, (float(x), float(y)))
        return out
    d, r = grid.d_grid_mm, diameter_mm / 2.0
    pad = int(math.ceil(r / d)) + 2
    ny, nx = grid.shape
    perm = np.full((ny + 2 * pad, nx + 2 * pad), beyond_open, bool)
    perm[pad : pad + ny, pad : pad + nx] = grid.permeable
    masks: dict = {}
    for k, (x, y) in enumerate(centres_mm):
        c = (float(x), float(y))
        ix0 = math.floor((c[0] - r - grid.origin_mm[0]) / d)  # the index formulas of HeightGrid.cut
        ix1 = math.ceil((c[0] + r - grid.origin_mm[0]) / d)
        iy0 = math.floor((c[1] - r - grid.origin_mm[1]) / d)
        iy1 = math.ceil((c[1] + r - grid.origin_mm[1]) / d)
        if min(ix0, iy0) + pad < 0 or ix1 + pad >= perm.shape[1] or iy1 + pad >= perm.shape[0]:
            out[k] = grid.s_a_permeability(diameter_mm, c)  # far beyond the grid: the cut itself
            continue
        origin = grid.origin_mm + np.array([ix0, iy0]) * d
        dx = origin[0] + np.arange(ix1 - ix0 + 1) * d - c[0]  # as the cut's radius_mm, element by element
        dy = origin[1] + np.arange(iy1 - iy0 + 1) * d - c[1]
        key = (dx.tobytes(), dy.tobytes())
        inside = masks.get(key)
        if inside is None:
            inside = np.hypot(dx[None, :], dy[:, None]) <= r + 1e-9
            if len(masks) > 256:
                masks.clear()
            masks[key] = inside
        n_total = int(inside.sum())
        n_perm = int(perm[iy0 + pad : iy1 + pad + 1, ix0 + pad : ix1 + pad + 1][inside].sum())
        out[k] = n_perm / n_total if n_total else 1.0  # Eq. 2: S_a_permeability = n_perm / n_total
    return out


def _finished(preds, gripper, porous, options, found=None) -> list:
    """(C, graspable, gated) of each raw answer after the core's gate and verdict (`assess.finish`, as predict);
    None where the method gave no C. `found`: each position's openings (openings.at_position) for the holes rule."""
    from .assess import finish

    out = []
    for k, (p, s) in enumerate(zip(preds, porous)):
        p = finish(p, gripper, None if s is None else float(s), options, None if found is None else found[k])
        if p.error is not None or p.c_combined is None:
            out.append(None)
            continue
        gate = p.details.get(GATE)
        out.append((float(p.c_combined), bool(p.graspable), bool(gate is not None and not gate["passed"])))
    return out


def _chunk(job) -> list:
    """Worker: predict at a list of centres (picklable: everything arrives as plain data)."""
    from . import gripper as gripper_mod
    from .plugins import get_manager

    method = get_manager().methods()[job["method"]](**job["params"])
    grid = HeightGrid.from_bytes(job["grid"])
    g = gripper_mod.Gripper.from_dict(job["gripper"])
    preds = method.predict_positions(grid, g, job["state"], job["centres"], job["dp_bar"])
    from .assess import Options

    return _finished(preds, g, job["porous"], Options(**job["options"]), job.get("openings"))


def place(grid: HeightGrid, method, gripper, state, step_mm: float = 5.0, dp_bar: float | None = None,
          executor=None, progress=None, options=None, gate_grid: HeightGrid | None = None) -> PlacementMap:
    """The force map. `options` (assess.Options) as for predict: the gate is on by default, judged at each
    position on `gate_grid` (predict's is the default 1 mm grid; None: `grid` itself)."""
    from dataclasses import asdict

    from .assess import Options

    t0 = time.perf_counter()
    options = Options() if options is None else options
    dp = gripper.check_dp(dp_bar)
    xs, ys = positions(grid, step_mm)
    X, Y = np.meshgrid(xs, ys)
    centres = np.column_stack([X.ravel(), Y.ravel()])
    # only where the gripper's centre is over the part: elsewhere the porous area is open
    ix = np.rint((centres[:, 0] - grid.origin_mm[0]) / grid.d_grid_mm).astype(int)
    iy = np.rint((centres[:, 1] - grid.origin_mm[1]) / grid.d_grid_mm).astype(int)
    ok = (ix >= 0) & (iy >= 0) & (ix < grid.shape[1]) & (iy < grid.shape[0])
    ok[ok] = ~grid.permeable[iy[ok], ix[ok]]
    todo = np.flatnonzero(ok)
    porous = np.full(len(centres), np.nan)
    holes = np.zeros(len(centres))  # the holes' share of the porous area at each position (the gate's 2nd rule)
    if options.gate:
        from . import leak

        porous[todo], holes[todo], at = _gate_inputs(grid if gate_grid is None else gate_grid, gripper, centres[todo])
        found = dict(zip(todo.tolist(), at))
    c = np.full(len(centres), np.nan)
    graspable = np.zeros(len(centres), bool)
    gated = np.zeros(len(centres), bool)
    if options.gate:
        # a gated position's answer is C = 0 whatever the method says (assess.finish): do not ask it (for cpd a
        # position costs registrations; on a 400 mm plate a third of the positions overhang the edge)
        holed = np.array([found[int(i)]["n_holes"] > 0 for i in todo], bool) & (not leak.has_pump(gripper))
        shut = todo[(porous[todo] - holes[todo] > gripper.gate_max_porous_permeability) | holed]
        c[shut], gated[shut] = 0.0, True
        todo = np.setdiff1d(todo, shut)

    def store(idx, results):
        for i, res in zip(idx, results):
            if res is not None:
                c[i], graspable[i], gated[i] = res

    def porous_of(idx):
        return [float(porous[i]) if options.gate else None for i in idx]

    def openings_of(idx):
        return [found[int(i)] for i in idx] if options.gate else None

    n_chunks = max(1, min(len(todo), (executor.workers if executor else 1) * 4))
    chunks = [ch for ch in np.array_split(todo, n_chunks) if len(ch)]
    if executor is None or executor.workers == 1 or len(chunks) == 1:
        for k, ch in enumerate(chunks):
            preds = method.predict_positions(grid, gripper, state, centres[ch], dp)
            store(ch, _finished(preds, gripper, porous_of(ch), options, openings_of(ch)))
            if progress:
                progress(k + 1, len(chunks), "positions")
    else:
        from .executor import TaskError

        blob = grid.to_bytes()
        g = gripper.to_dict()
        jobs = [{"method": method.name, "params": method.get_params(), "state": state, "grid": blob, "gripper": g,
                 "centres": centres[ch], "dp_bar": dp, "porous": porous_of(ch), "openings": openings_of(ch),
                 "options": asdict(options)}
                for ch in chunks]
        for done, (k, res) in enumerate(executor.map_unordered(_chunk, jobs), 1):
            if isinstance(res, TaskError):
                from .errors import MethodError

                raise MethodError(f"placement: {res.error}")
            store(chunks[k], res)
            if progress:
                progress(done, len(jobs), "positions")
    c = c.reshape(X.shape)
    f = c * dp * forces.N_PER_MM2_PER_BAR * gripper.a_tmax_mm2  # Eq. 1 (0 where gated)
    return PlacementMap(xs, ys, c, f, dp, method.name, time.perf_counter() - t0, graspable.reshape(X.shape),
                        gated.reshape(X.shape), porous.reshape(X.shape) if options.gate else None)


def _gate_inputs(judged: HeightGrid, gripper, centres) -> tuple[np.ndarray, np.ndarray, list]:
    """At each centre: S_a_permeability of the porous area, the holes' share of it, and the openings the gate
    reads (openings.at_position)."""
    from . import openings

    porous = porous_permeability(judged, gripper.porous_diameter_mm, centres)
    holes = porous_permeability(openings.holes_grid(judged), gripper.porous_diameter_mm, centres, beyond_open=False)
    return porous, holes, [openings.at_position(h, gripper, judged.d_grid_mm) for h in holes]


def at_position(grid: HeightGrid, method, gripper, state, x_mm: float, y_mm: float, dp_bar: float | None = None,
                options=None, gate_grid: HeightGrid | None = None):
    """The finished prediction (interval, decision, the gate's details) at one gripper centre, judged as `place`
    judges every position: what the load check at the best position needs."""
    from .assess import Options, finish

    options = Options() if options is None else options
    dp = gripper.check_dp(dp_bar)
    centre = np.array([[x_mm, y_mm]], float)
    porous = found = None
    if options.gate:
        p, _, at = _gate_inputs(grid if gate_grid is None else gate_grid, gripper, centre)
        porous, found = float(p[0]), at[0]
    (pred,) = method.predict_positions(grid, gripper, state, centre, dp)
    return finish(pred, gripper, porous, options, found)


def min_dp_for(best: dict | None, gripper, mass_kg: float, safety: float) -> float | None:
    """The least dp that holds mass x g x safety at the best position; None if none suffices within dp_max."""
    if not best or best["c_combined"] <= 0:
        return None
    dp = forces.min_dp_bar(mass_kg, safety, best["c_combined"], gripper.a_tmax_mm2)
    return float(dp) if dp <= gripper.dp_max_bar else None


def map_rgb(pm: PlacementMap, grid: HeightGrid | None = None) -> np.ndarray:
    """The force map as an image (row 0 at the top, +y up), the best position in white."""
    from .render import colormap

    f = pm.force_n
    hi = np.nanmax(f) if np.isfinite(f).any() else 1.0
    rgb = colormap(f / hi if hi > 0 else f)
    rgb[~np.isfinite(f)] = (40, 40, 40)
    b = pm.best()
    if b:
        ix = int(np.argmin(np.abs(pm.x_mm - b["x_mm"])))
        iy = int(np.argmin(np.abs(pm.y_mm - b["y_mm"])))
        rgb[iy, ix] = (255, 255, 255)
    return np.flipud(rgb).astype(np.uint8)
