"""Point clouds for CPD (paper 3.2): a height grid cut to the gripper disc, centred in x-y, minimum height at 0.

A `Cloud` holds the points at the scoring resolution (the grid's own, 1 mm by default) and voxel-downsampled copies
at the coarse and refine resolutions, plus its rotational symmetry about z (in rotation steps). Clouds of training
objects are cached on disk under `cache/cpd/clouds`, keyed by the geometry hash, the grid parameters, the disc
diameter and the cloud settings, so a fit after the first one only reads small npz files.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.atomic import atomic_path

CLOUD_VERSION = 2  # bump when the way a cloud is made changes: old cache files are then ignored
JITTER_MM = 1e-6  # rustcpd's k-d tree (kiddo) panics when > 32 points share one coordinate, as every lattice does


@dataclass
class Cloud:
    key: str  # identity of the geometry (its content hash, or a hash of the grid for hand-made grids)
    points_mm: np.ndarray  # (N, 3) at the scoring resolution
    coarse_mm: np.ndarray  # (N5, 3) voxel-downsampled to the coarse resolution
    refine_mm: np.ndarray  # (N3, 3) voxel-downsampled to the refine resolution
    screen_mm: np.ndarray  # (N10, 3) voxel-downsampled to the screening resolution
    symmetry: int  # smallest number of rotation steps that maps the cloud onto itself (n_rotations: none)
    _trees: dict = field(default_factory=dict, repr=False, compare=False)

    def tree(self, which: str = "points"):
        """scipy k-d tree of one of the point sets, built once: which of equally near neighbours the polish
        pairs a point with is this tree's choice (`registration.nearest`), so it keeps scipy's defaults.
        Distances, and neighbours that are nearest alone, come from `distance_tree`."""
        if which not in self._trees:
            from scipy.spatial import cKDTree

            self._trees[which] = cKDTree(getattr(self, f"{which}_mm"))
        return self._trees[which]

    def distance_tree(self, which: str = "points"):
        """k-d tree for nearest-neighbour *distances* only (the score, `registration.pose_rms`), built once.
        pykdtree: its queries take half the time of scipy's on these clouds (most of a registered pair's points
        are far from the other surface, which makes every query search wide), and a distance does not depend
        on the tree that found it: both compute the squared distance in the same order and take its square
        root, so the distances are the same to the bit (checked on every pair of the paper set's matrix)."""
        key = ("distance", which)
        if key not in self._trees:
            self._trees[key] = _pykdtree().KDTree(np.ascontiguousarray(getattr(self, f"{which}_mm"),
                                                                       dtype=np.float64), leafsize=32)
        return self._trees[key]

    def __getstate__(self):  # a pickled cloud (a worker's state) leaves its trees behind: rebuilt when asked
        state = self.__dict__.copy()
        state["_trees"] = {}
        return state


def _pykdtree():
    """pykdtree's module, its OpenMP pool pinned to one thread. The parallelism here is across pairs (threads,
    worker processes); a second level would oversubscribe the cores, and an OpenMP pool that has started its
    threads does not survive a fork (the workbench forks its workers). Its bundled OpenMP runtime reads
    OMP_NUM_THREADS once, when it is loaded: set for that moment only, so no other library sees it."""
    import sys

    if "pykdtree.kdtree" not in sys.modules:
        import os

        before = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = "1"
        try:
            import pykdtree.kdtree  # noqa: F401
        finally:
            if before is None:
                del os.environ["OMP_NUM_THREADS"]
            else:
                os.environ["OMP_NUM_THREADS"] = before
    return sys.modules["pykdtree.kdtree"]


def voxel_downsample(points_mm: np.ndarray, d_mm: float) -> np.ndarray:
    """Mean point of each d x d column in x-y (a height field has one surface per column): open3d's voxel
    downsampling in 2-D. Columns are centred on multiples of d, so the disc centre is a column centre."""
    if len(points_mm) == 0:
        return points_mm.copy()
    ij = np.floor(points_mm[:, :2] / d_mm + 0.5).astype(np.int64)
    # one integer per column, ordered as the (i, j) rows are: np.unique of rows sorts a structured view, ten
    # times slower, and every prediction downsamples its part's cloud three times
    ij -= ij.min(axis=0)
    _, inv, counts = np.unique(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1], return_inverse=True,
                               return_counts=True)
    inv = inv.ravel()
    out = np.zeros((len(counts), 3))
    for c in range(3):
        out[:, c] = np.bincount(inv, weights=points_mm[:, c], minlength=len(counts)) / counts
    return out


def jittered(points_mm: np.ndarray, seed: int = 0) -> np.ndarray:
    """The points moved by at most JITTER_MM (deterministic): breaks the ties of a lattice for rustcpd."""
    rng = np.random.default_rng(seed)
    return points_mm + rng.uniform(-JITTER_MM, JITTER_MM, points_mm.shape)


def rotation_z(angle_deg: float) -> np.ndarray:
    """Row-vector rotation matrix about z (points @ R)."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def disc_points(grid, diameter_mm: float) -> np.ndarray:
    """Paper 3.2: cut to the gripper diameter, centred in x-y, minimum height moved to 0; the surface cells."""
    return grid.cut(diameter_mm).normalised().to_points()


def grid_key(grid, points_mm: np.ndarray) -> str:
    """Identity of the cloud `points_mm` (from `disc_points`) of a grid: the key of its pair results. A whole
    part's grid: the content hash the core put in its meta (the same key as that part's training object). Any
    other grid (a placement window, a cut, a hand-made grid): a hash of the cloud's points, all that a pair result
    depends on besides the settings in the pair key; identical windows (the flat inside of a plate) share one
    result, different ones never do. (A cut once kept the part's hash: every placement window, and then the part
    itself, got one cached answer.)"""
    if grid.meta.get("source_hash") and grid.inside is None:
        return str(grid.meta["source_hash"])
    h = hashlib.sha256(np.ascontiguousarray(points_mm, dtype=np.float64).tobytes())
    h.update(repr(points_mm.shape).encode())
    return "cloud-" + h.hexdigest()[:32]


def symmetry_steps(points_mm: np.ndarray, d_grid_mm: float, n_rotations: int, tol_mm: float) -> int:
    """Smallest divisor s of n_rotations such that turning the cloud by s steps of 360/n_rotations maps it onto
    itself: the height field, looked up in its own x-y lattice, moves by less than tol_mm RMS and no surface point
    lands on an empty cell. A plate or a cone gives 1, an edge or a cylinder n_rotations/2, most parts n_rotations."""
    if len(points_mm) < 3:
        return n_rotations
    xy, z = points_mm[:, :2], points_mm[:, 2]
    lo = np.floor(xy.min(axis=0) / d_grid_mm + 0.5).astype(int)
    ij = np.floor(xy / d_grid_mm + 0.5).astype(int) - lo
    shape = ij.max(axis=0) + 1
    height = np.full(shape, np.nan)
    height[ij[:, 0], ij[:, 1]] = z
    r = np.hypot(xy[:, 0], xy[:, 1])
    inner = r <= r.max() - 1.5 * d_grid_mm  # points whose turned position stays inside the disc
    if not inner.any():  # a speck smaller than the margin: nothing to compare, so no symmetry to use
        return n_rotations
    for s in sorted(d for d in range(1, n_rotations) if n_rotations % d == 0):
        turned = xy[inner] @ rotation_z(360.0 * s / n_rotations)[:2, :2]
        tij = np.floor(turned / d_grid_mm + 0.5).astype(int) - lo
        ok = np.all((tij >= 0) & (tij < shape), axis=1)
        if not ok.all():
            continue
        zt = height[tij[:, 0], tij[:, 1]]
        if np.isnan(zt).mean() > 0.002:
            continue
        dz = zt - z[inner]
        if math.sqrt(np.nanmean(dz**2)) < tol_mm:
            return s
    return n_rotations


@dataclass(frozen=True)
class CloudParams:
    diameter_mm: float
    coarse_mm: float = 5.0
    refine_mm: float = 3.0
    screen_mm: float = 10.0
    n_rotations: int = 12
    symmetry_tol_mm: float = 0.5

    def key(self) -> dict:
        return {"v": CLOUD_VERSION, "diameter_mm": self.diameter_mm, "coarse_mm": self.coarse_mm,
                "refine_mm": self.refine_mm, "screen_mm": self.screen_mm, "n_rotations": self.n_rotations, "symmetry_tol_mm": self.symmetry_tol_mm}


def make_cloud(grid, p: CloudParams, key: str | None = None) -> Cloud:
    pts = disc_points(grid, p.diameter_mm)
    return Cloud(key or grid_key(grid, pts), pts, voxel_downsample(pts, p.coarse_mm), voxel_downsample(pts, p.refine_mm),
                 voxel_downsample(pts, p.screen_mm), symmetry_steps(pts, grid.d_grid_mm, p.n_rotations, p.symmetry_tol_mm))


def cloud_path(key: str, grid_params_key: str, p: CloudParams) -> Path:
    from workbench import workspace

    h = hashlib.sha256(json.dumps([key, grid_params_key, p.key()], sort_keys=True).encode()).hexdigest()[:24]
    return workspace.subdir("cache/cpd/clouds") / f"{h}.npz"


def cached_cloud(obj, grid_params, p: CloudParams) -> Cloud:
    """The cloud of a TrainingObject, from the disk cache when it has been made before."""
    path = cloud_path(obj.geometry_hash, grid_params.key(), p)
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                return Cloud(obj.geometry_hash, z["points"], z["coarse"], z["refine"], z["screen"],
                             int(z["symmetry"]))
        except Exception:  # a damaged cache file is rebuilt, never trusted
            path.unlink(missing_ok=True)
    cloud = make_cloud(obj.grid(grid_params), p, key=obj.geometry_hash)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, points=cloud.points_mm, coarse=cloud.coarse_mm, refine=cloud.refine_mm,
                 screen=cloud.screen_mm, symmetry=np.array(cloud.symmetry))
    return cloud
