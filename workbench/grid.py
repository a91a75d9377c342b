"""`HeightGrid`: the one representation of a part's surface, as the gripper meets it from +z (paper steps 0-III).

Like trimesh's VoxelGrid it is arrays plus the transform that gives them meaning: cell (iy, ix) has its centre at
`origin_mm + (ix, iy) * d_grid_mm`. Cells of the lattice are centred on integer multiples of `d_grid_mm`, so grids of
the same cell size share one lattice and a cut is a copy, never a resampling.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class GridParams:
    """Everything that decides a grid's values; `key()` names a cached grid."""

    d_grid_mm: float = 1.0
    z_stat: float = 0.2  # quantile of the sample heights in a cell (step III)
    min_count: int = 1  # fewer samples than this: the cell is air-permeable
    builder: str = "raster"
    n_points: int = 300_000  # sampled builder
    sampler: str = "uniform"  # sampled builder: "uniform" or "poisson" (open3d, the paper's choice)
    seed: int = 0
    subsamples: int = 3  # raster builder: s x s height samples per cell

    def __post_init__(self):
        if not self.d_grid_mm > 0:
            raise ValueError("d_grid_mm must be positive")
        if not 0.0 <= self.z_stat <= 1.0:
            raise ValueError("z_stat is a quantile in [0, 1]")
        if self.min_count < 1:
            raise ValueError("min_count must be at least 1")

    def key(self) -> str:
        d = asdict(self)
        if self.builder == "raster":  # sampling settings do not change a raster grid
            d.pop("n_points"), d.pop("sampler"), d.pop("seed")
        else:
            d.pop("subsamples")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def with_(self, **kw) -> "GridParams":
        return replace(self, **kw)


@dataclass
class HeightGrid:
    height_mm: np.ndarray  # (ny, nx); NaN where the cell is permeable
    count: np.ndarray  # (ny, nx) samples per cell
    d_grid_mm: float
    origin_mm: np.ndarray  # (x, y) of the centre of cell (0, 0)
    min_count: int = 1
    inside: np.ndarray | None = None  # (ny, nx) bool: cells inside a cut disc; None means every cell
    meta: dict = field(default_factory=dict)

    # ----------------------------------------------------------------- basic views
    @property
    def shape(self) -> tuple[int, int]:
        return self.height_mm.shape

    @property
    def permeable(self) -> np.ndarray:
        return self.count < self.min_count

    @property
    def inside_mask(self) -> np.ndarray:
        return np.ones(self.shape, bool) if self.inside is None else self.inside

    def cell_centres_mm(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.shape
        x = self.origin_mm[0] + np.arange(nx) * self.d_grid_mm
        y = self.origin_mm[1] + np.arange(ny) * self.d_grid_mm
        return np.meshgrid(x, y)

    def reference_centre_mm(self) -> np.ndarray:
        """The disc centre of a cut grid, else the centre of the part's x-y bounding box."""
        if "disc_centre_mm" in self.meta:
            return np.asarray(self.meta["disc_centre_mm"], float)
        if "xy_bounds_mm" in self.meta:
            b = np.asarray(self.meta["xy_bounds_mm"], float)
            return np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2])
        ny, nx = self.shape
        return self.origin_mm + np.array([nx - 1, ny - 1]) * self.d_grid_mm / 2

    def radius_mm(self, centre_mm=None) -> np.ndarray:
        c = self.reference_centre_mm() if centre_mm is None else np.asarray(centre_mm, float)
        x, y = self.cell_centres_mm()
        return np.hypot(x - c[0], y - c[1])

    # ----------------------------------------------------------------- operations
    def cut(self, diameter_mm: float, centre_mm=None) -> "HeightGrid":
        """The cells whose centres lie within the disc; the lattice is padded with permeable cells where needed."""
        c = self.reference_centre_mm() if centre_mm is None else np.asarray(centre_mm, float)
        d = self.d_grid_mm
        r = diameter_mm / 2.0
        # lattice indices (in this grid's index space) spanning the disc
        ix0 = math.floor((c[0] - r - self.origin_mm[0]) / d) 
        ix1 = math.ceil((c[0] + r - self.origin_mm[0]) / d)
        iy0 = math.floor((c[1] - r - self.origin_mm[1]) / d)
        iy1 = math.ceil((c[1] + r - self.origin_mm[1]) / d)
        nx, ny = ix1 - ix0 + 1, iy1 - iy0 + 1
        height = np.full((ny, nx), np.nan)
        count = np.zeros((ny, nx), self.count.dtype)
        sy, sx = self.shape
        # overlap of the window with this grid
        ax0, ax1 = max(ix0, 0), min(ix1, sx - 1)
        ay0, ay1 = max(iy0, 0), min(iy1, sy - 1)
        if ax0 <= ax1 and ay0 <= ay1:
            height[ay0 - iy0 : ay1 - iy0 + 1, ax0 - ix0 : ax1 - ix0 + 1] = self.height_mm[ay0 : ay1 + 1, ax0 : ax1 + 1]
            count[ay0 - iy0 : ay1 - iy0 + 1, ax0 - ix0 : ax1 - ix0 + 1] = self.count[ay0 : ay1 + 1, ax0 : ax1 + 1]
            if self.inside is not None:
                prev = np.zeros((ny, nx), bool)
                prev[ay0 - iy0 : ay1 - iy0 + 1, ax0 - ix0 : ax1 - ix0 + 1] = self.inside[ay0 : ay1 + 1, ax0 : ax1 + 1]
        origin = self.origin_mm + np.array([ix0, iy0]) * d
        meta = derived_meta(self.meta, disc_centre_mm=[float(c[0]) + 0.0, float(c[1]) + 0.0],
                            disc_diameter_mm=float(diameter_mm))
        out = HeightGrid(height, count, d, origin, self.min_count, None, meta)
        inside = out.radius_mm(c) <= r + 1e-9
        if self.inside is not None and ax0 <= ax1 and ay0 <= ay1:
            inside &= prev
        out.inside = inside
        return out

    def count_in_disc(self, diameter_mm: float, centre_mm=None) -> tuple[int, int]:
        """(n_total, n_perm) of the cells whose centres lie within the disc."""
        g = self.cut(diameter_mm, centre_mm)
        inside = g.inside_mask
        return int(inside.sum()), int((inside & g.permeable).sum())

    def s_a_permeability(self, diameter_mm: float, centre_mm=None) -> float:
        n_total, n_perm = self.count_in_disc(diameter_mm, centre_mm)
        return n_perm / n_total if n_total else 1.0  # Eq. 2: S_a_permeability = n_perm / n_total

    def rotated(self, angle_deg: float, centre_mm=None) -> "HeightGrid":
        """Rotate about z by nearest-neighbour resampling onto the same lattice (grown to hold the result)."""
        c = self.reference_centre_mm() if centre_mm is None else np.asarray(centre_mm, float)
        a = math.radians(angle_deg)
        ca, sa = math.cos(a), math.sin(a)
        d = self.d_grid_mm
        x, y = self.cell_centres_mm()
        corners = np.array([[x.min(), y.min()], [x.max(), y.min()], [x.min(), y.max()], [x.max(), y.max()]]) - c
        rc = corners @ np.array([[ca, sa], [-sa, ca]]) + c
        lo = np.floor((rc.min(axis=0) - self.origin_mm) / d).astype(int)
        hi = np.ceil((rc.max(axis=0) - self.origin_mm) / d).astype(int)
        origin = self.origin_mm + lo * d
        nx, ny = hi - lo + 1
        gx = origin[0] + np.arange(nx) * d
        gy = origin[1] + np.arange(ny) * d
        X, Y = np.meshgrid(gx, gy)
        # inverse rotation: where in the source does each output cell come from
        u = ca * (X - c[0]) + sa * (Y - c[1]) + c[0]
        v = -sa * (X - c[0]) + ca * (Y - c[1]) + c[1]
        ix = np.rint((u - self.origin_mm[0]) / d).astype(int)
        iy = np.rint((v - self.origin_mm[1]) / d).astype(int)
        sy, sx = self.shape
        ok = (ix >= 0) & (ix < sx) & (iy >= 0) & (iy < sy)
        height = np.full((ny, nx), np.nan)
        count = np.zeros((ny, nx), self.count.dtype)
        height[ok] = self.height_mm[iy[ok], ix[ok]]
        count[ok] = self.count[iy[ok], ix[ok]]
        meta = derived_meta(self.meta, rotation_deg=float(self.meta.get("rotation_deg", 0.0)) + angle_deg,
                            rotation_centre_mm=[float(c[0]) + 0.0, float(c[1]) + 0.0])
        out = HeightGrid(height, count, d, origin, self.min_count, None, meta)
        if "disc_diameter_mm" in self.meta:
            out.inside = out.radius_mm(c) <= self.meta["disc_diameter_mm"] / 2 + 1e-9
        elif self.inside is not None:
            inside = np.zeros((ny, nx), bool)
            inside[ok] = self.inside[iy[ok], ix[ok]]
            out.inside = inside
        return out

    def normalised(self) -> "HeightGrid":
        """Centred in x-y on the reference centre and the minimum height moved to 0 (for similarity methods)."""
        c = self.reference_centre_mm()
        h = self.height_mm.copy()
        mask = self.inside_mask & ~self.permeable
        if mask.any():
            h -= np.nanmin(np.where(mask, h, np.nan))
        meta = derived_meta(self.meta, normalised_from_mm=[float(c[0]) + 0.0, float(c[1]) + 0.0])
        if "disc_centre_mm" in meta:
            meta["disc_centre_mm"] = [0.0, 0.0]
        if "xy_bounds_mm" in meta:
            b = meta["xy_bounds_mm"]
            meta["xy_bounds_mm"] = [b[0] - c[0], b[1] - c[1], b[2] - c[0], b[3] - c[1]]
        return HeightGrid(h, self.count.copy(), self.d_grid_mm, self.origin_mm - c, self.min_count,
                          None if self.inside is None else self.inside.copy(), meta)

    def to_points(self) -> np.ndarray:
        """(N, 3) cell centres and heights of the non-permeable cells inside the grid."""
        mask = self.inside_mask & ~self.permeable
        x, y = self.cell_centres_mm()
        return np.column_stack([x[mask], y[mask], self.height_mm[mask]])

    def summary(self, diameter_mm: float | None = None, porous_diameter_mm: float | None = None) -> dict:
        out = {"d_grid_mm": self.d_grid_mm, "shape": list(self.shape)}
        if diameter_mm:
            n_total, n_perm = self.count_in_disc(diameter_mm)
            out.update(n_total=n_total, n_perm=n_perm, s_a_permeability=n_perm / n_total if n_total else 1.0)
        if porous_diameter_mm:
            out["s_a_permeability_porous"] = self.s_a_permeability(porous_diameter_mm)
        return out

    # ----------------------------------------------------------------- storage (npz, no pickle)
    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        arrays = dict(height_mm=self.height_mm, count=self.count, origin_mm=np.asarray(self.origin_mm, float),
                      scalars=np.array([self.d_grid_mm, self.min_count], float),
                      meta=np.frombuffer(json.dumps(self.meta).encode(), dtype=np.uint8))
        if self.inside is not None:
            arrays["inside"] = self.inside
        np.savez(buf, **arrays)
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> "HeightGrid":
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            scalars = z["scalars"]
            return cls(z["height_mm"], z["count"], float(scalars[0]), z["origin_mm"], int(scalars[1]),
                       z["inside"] if "inside" in z.files else None, json.loads(bytes(z["meta"]).decode()))

    def save(self, path: str | Path) -> None:
        path = Path(path)
        from .atomic import write_bytes

        write_bytes(path, self.to_bytes())

    @classmethod
    def load(cls, path: str | Path) -> "HeightGrid":
        return cls.from_bytes(Path(path).read_bytes())


def derived_meta(meta: dict, **change) -> dict:
    """The meta of a grid made from one with `meta` (a cut, a rotation, a shift): `change` recorded in it, and a
    `source_hash` derived from the parent's and the change. `source_hash` names what a grid holds, and caches key on
    it (CPD's pair cache): a placement window kept the whole part's hash once, so every window and the part shared
    one cached answer. The derived key is a pure function of the parent's key and the change, so it is the same
    in every run; the part's own hash stays in `part_hash` for display, never as a cache key."""
    out = dict(meta, **change)
    if meta.get("source_hash"):
        blob = json.dumps({"of": str(meta["source_hash"]), **change}, sort_keys=True)
        out["source_hash"] = "derived-" + hashlib.sha256(blob.encode()).hexdigest()[:32]
        out.setdefault("part_hash", str(meta["source_hash"]))
    return out


def reaches_outside(open_: np.ndarray) -> np.ndarray:
    """Open cells connected (4-neighbours) to the outside of the array: the array padded with one ring of open
    cells, labelled, and the component of that ring kept. What is open but not reaching outside is enclosed by the
    part (a hole, or on a scan a patch nobody saw)."""
    from scipy import ndimage

    padded = np.pad(open_, 1, constant_values=True)
    labels, _ = ndimage.label(padded)
    return (labels == labels[0, 0])[1:-1, 1:-1]


def place_mask(mask: np.ndarray, src: HeightGrid, dst: HeightGrid) -> np.ndarray:
    """A per-cell mask of grid `src` placed onto grid `dst` of the same lattice (cells outside `src` False,
    cells outside `dst` dropped): a cut, a display window and the full grid share cell centres."""
    out = np.zeros(dst.shape, bool)
    off = np.rint((np.asarray(src.origin_mm) - np.asarray(dst.origin_mm)) / dst.d_grid_mm).astype(int)
    ox, oy = int(off[0]), int(off[1])  # src cell (0, 0) sits at dst index (oy, ox)
    sy, sx = mask.shape
    dy, dx = dst.shape
    y0, y1 = max(0, oy), min(dy, oy + sy)
    x0, x1 = max(0, ox), min(dx, ox + sx)
    if y0 < y1 and x0 < x1:
        out[y0:y1, x0:x1] = mask[y0 - oy : y1 - oy, x0 - ox : x1 - ox]
    return out


def from_heights(height_mm: np.ndarray, d_grid_mm: float = 1.0, origin_mm=(0.0, 0.0), min_count: int = 1,
                 meta: dict | None = None) -> HeightGrid:
    """A grid straight from a height array (NaN = permeable), for tests and hand-made shapes."""
    h = np.asarray(height_mm, float)
    count = np.where(np.isnan(h), 0, min_count).astype(np.int32)
    ny, nx = h.shape
    o = np.asarray(origin_mm, float)
    m = {"builder": "heights", "xy_bounds_mm": [o[0], o[1], o[0] + (nx - 1) * d_grid_mm, o[1] + (ny - 1) * d_grid_mm]}
    m.update(meta or {})
    return HeightGrid(h, count, float(d_grid_mm), o, min_count, None, m)
