"""Rigid CPD of one cloud onto another over z-rotations, and the residual that the similarity is made from.

The answer for a pair is the symmetric nearest-neighbour RMS distance (mm) between the two clouds at the scoring
resolution after the best rigid registration found over the z-rotations of the source. Two searches give it:

* `register_reference`: the slow reference — CPD at `reference_mm` (2 mm) from every one of the n rotations.
* `register_pair`: coarse-to-fine — skip start rotations that the clouds' symmetry makes equivalent, rank the rest
  by a registration-free distance (centroids matched) at the coarse resolution, run CPD at the coarse resolution
  (5 mm) from the best `coarse_rotations` of them, keep the pose with the smaller residual on the 3 mm clouds;
  optionally (`refine`) run CPD once more at 3 mm from that pose and sigma^2.
* `screen_pair`: one CPD of 10 mm clouds, for the first ranking of a pool (only its best objects are registered).

Both end with the same `polish` (symmetric ICP on the 3 mm clouds) before scoring, so that they are scored at the
local minimum of the residual in the basin CPD found, whatever resolution CPD ran at.

Scale is fixed to 1 (rustcpd `scale=False`): all clouds are cut to the same disc, and a part's size and curvature
are what the gripper feels — a 100 mm cylinder scaled up is a 150 mm cylinder, which grips differently.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .clouds import Cloud, jittered, rotation_z, voxel_downsample


@dataclass(frozen=True)
class CPDParams:
    n_rotations: int = 12  # query rotations about z (paper 3.2)
    coarse_rotations: int = 2  # start rotations registered at the coarse resolution (fast search)
    outlier_weight: float = 0.0  # CPD w (pycpd's default)
    max_iterations: int = 100
    tolerance: float = 1e-3  # rustcpd's tolerance on the change of its objective
    refine: bool = False  # CPD once more on the 3 mm clouds from the best coarse pose (changed rms < 0.1 mm)
    reference_mm: float = 2.0  # resolution of the slow reference

    def key(self) -> dict:
        return {"n_rotations": self.n_rotations, "coarse_rotations": self.coarse_rotations,
                "outlier_weight": self.outlier_weight, "max_iterations": self.max_iterations,
                "tolerance": self.tolerance, "refine": self.refine, "scale": False}


@dataclass
class PairResult:
    rms_mm: float  # symmetric nearest-neighbour RMS after registration, at the scoring resolution
    rotation_deg: float  # the start rotation of the source that gave it
    matrix: np.ndarray  # source points @ matrix + translation = registered source
    translation: np.ndarray
    registrations: int  # CPD runs spent
    seconds: float = 0.0


def nn_rms(a_mm: np.ndarray, b_mm: np.ndarray, b_tree=None) -> float:
    """Symmetric nearest-neighbour RMS distance between two clouds: sqrt of the mean of both directions' mean
    squared distance, so a part missing a region and a part with an extra one are penalised alike."""
    from scipy.spatial import cKDTree

    if len(a_mm) == 0 or len(b_mm) == 0:
        return math.inf
    b_tree = b_tree or cKDTree(b_mm)
    d_ab = b_tree.query(a_mm)[0]
    d_ba = cKDTree(a_mm).query(b_mm)[0]
    return math.sqrt(0.5 * (np.mean(d_ab**2) + np.mean(d_ba**2)))


def pose_rms(src: Cloud, tgt: Cloud, m: np.ndarray, t: np.ndarray, which: str = "points") -> float:
    """`nn_rms(src @ m + t, tgt)` for a rigid pose (m a rotation) from the two clouds' own k-d trees, built once
    per cloud: the source-to-target distances from the target's tree, the target-to-source ones from the source's
    tree with the target moved back by the inverse pose (a rotation keeps distances). No tree of the moved source
    is built for every pose scored, which was half the cost of a pair."""
    a, b = getattr(src, f"{which}_mm"), getattr(tgt, f"{which}_mm")
    if len(a) == 0 or len(b) == 0:
        return math.inf
    d_ab = tgt.distance_tree(which).query(a @ m + t)[0]
    d_ba = src.distance_tree(which).query((b - t) @ m.T)[0]
    return math.sqrt(0.5 * (np.mean(d_ab**2) + np.mean(d_ba**2)))


def rigid_cpd(target_mm: np.ndarray, source_mm: np.ndarray, p: CPDParams, sigma2: float | None = None,
              parallel: bool = True):
    """Rigid CPD with the scale fixed to 1: (R, t, sigma2, iterations) with source @ R + t ~ target.
    parallel=True: rustcpd then releases the GIL, so registrations in two threads use both cores (with
    parallel=False two threads run one after the other)."""
    import rustcpd

    res = rustcpd.register_rigid(jittered(target_mm), jittered(source_mm, 1), scale=False, sigma2=sigma2,
                                 max_iterations=p.max_iterations, tolerance=p.tolerance,
                                 outlier_weight=p.outlier_weight, parallel=parallel)
    return np.asarray(res.rotation), np.asarray(res.translation), float(res.sigma2), int(res.iterations)


def start_angles(src: Cloud, tgt: Cloud, n: int) -> list[float]:
    """The rotations that are distinct: turning either cloud by its symmetry gives the same registration."""
    g = math.gcd(math.gcd(src.symmetry, tgt.symmetry), n)
    return [360.0 * i / n for i in range(g)]


def cheap_distances(src: Cloud, tgt: Cloud, angles: list[float], which: str = "coarse") -> np.ndarray:
    """Registration-free distance per start rotation: the clouds with their centroids matched (where CPD's
    first, wide-sigma^2 step puts them)."""
    a, b = getattr(src, f"{which}_mm"), getattr(tgt, f"{which}_mm")
    out = np.full(len(angles), math.inf)
    if len(a) == 0 or len(b) == 0:
        return out
    shift = b.mean(axis=0) - a.mean(axis=0)
    for i, ang in enumerate(angles):
        out[i] = pose_rms(src, tgt, rotation_z(ang), shift, which)
    return out


def nearest(cloud: Cloud, which: str, q_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance to and index of each query point's nearest neighbour among the cloud's `which` points, exactly
    as scipy's k-d tree (`Cloud.tree`) answers: the two nearest from the faster distance tree, and where they are
    equally near (a tie, whose winner depends on the tree) scipy's choice. Otherwise the nearest is unique, and
    any exact tree finds the same one."""
    sq, idx = cloud.distance_tree(which).query(q_mm, k=2, sqr_dists=True)
    d, j = np.sqrt(sq[:, 0]), idx[:, 0].astype(np.intp)
    tie = sq[:, 0] == sq[:, 1]
    if tie.any():
        d[tie], j[tie] = cloud.tree(which).query(q_mm[tie])
    return d, j


def kabsch(p_mm: np.ndarray, q_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t (row vectors) minimising sum |p R + t - q|^2 over matched pairs."""
    pc, qc = p_mm.mean(axis=0), q_mm.mean(axis=0)
    u, _, vt = np.linalg.svd((p_mm - pc).T @ (q_mm - qc))
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    r = u @ np.diag([1.0, 1.0, d]) @ vt
    return r, qc - pc @ r


def polish(src: Cloud, tgt: Cloud, m: np.ndarray, t: np.ndarray, which: str = "refine",
           max_iterations: int = 30, tol_mm: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric ICP from a CPD pose: nearest neighbours both ways, one rigid fit on all pairs, repeated.
    It walks down to the local minimum of the very residual that is scored, so the score no longer depends on the
    resolution CPD ran at (5 mm fast, 2 mm reference): CPD chooses the basin, the polish settles in it.
    Both directions' neighbours come from the clouds' own trees (see `pose_rms`, `nearest`)."""
    src_mm, tgt_mm = getattr(src, f"{which}_mm"), getattr(tgt, f"{which}_mm")
    last = math.inf
    for _ in range(max_iterations):
        d1, j1 = nearest(tgt, which, src_mm @ m + t)
        d2, j2 = nearest(src, which, (tgt_mm - t) @ m.T)
        rms = math.sqrt(0.5 * (np.mean(d1**2) + np.mean(d2**2)))
        if last - rms < tol_mm:
            break
        last = rms
        m, t = kabsch(np.concatenate([src_mm, src_mm[j2]]), np.concatenate([tgt_mm[j1], tgt_mm]))
    return m, t


def _compose(m1, t1, m2, t2):
    """(x @ m1 + t1) @ m2 + t2 = x @ (m1 m2) + (t1 m2 + t2)."""
    return m1 @ m2, t1 @ m2 + t2


def _empty(n_reg=0) -> PairResult:
    return PairResult(math.inf, 0.0, np.eye(3), np.zeros(3), n_reg)


def screen_pair(src: Cloud, tgt: Cloud, p: CPDParams) -> float:
    """A cheap, registered distance for the first ranking of a pool: CPD of the screening clouds (10 mm) from the
    best start rotation by the registration-free distance, scored on the coarse clouds (5 mm)."""
    if min(len(src.screen_mm), len(tgt.screen_mm)) < 3:
        return math.inf
    angles = start_angles(src, tgt, p.n_rotations)
    angle = angles[int(np.argmin(cheap_distances(src, tgt, angles, "screen")))]
    rz = rotation_z(angle)
    r, t, _, _ = rigid_cpd(tgt.screen_mm, src.screen_mm @ rz, p)
    m, t = _compose(rz, np.zeros(3), r, t)
    return pose_rms(src, tgt, m, t, "coarse")


def register_pair(src: Cloud, tgt: Cloud, p: CPDParams, parallel: bool = True) -> PairResult:
    """Coarse-to-fine search (module docstring). parallel: rustcpd's own threads (`rigid_cpd`); its answers are
    the same either way (checked on every pair of the paper set's matrix)."""
    t0 = time.perf_counter()
    if min(len(src.coarse_mm), len(tgt.coarse_mm)) < 3:
        return _empty()
    angles = start_angles(src, tgt, p.n_rotations)
    cheap = cheap_distances(src, tgt, angles)
    best, n_reg = None, 0
    for i in np.argsort(cheap, kind="stable")[: p.coarse_rotations]:
        rz = rotation_z(angles[i])
        r, t, s2, _ = rigid_cpd(tgt.coarse_mm, src.coarse_mm @ rz, p, parallel=parallel)
        n_reg += 1
        m, t = _compose(rz, np.zeros(3), r, t)
        d = pose_rms(src, tgt, m, t, "refine")  # which pose: judged at 3 mm
        if best is None or d < best[0]:
            best = (d, angles[i], m, t, s2)
    _, angle, m, t, s2 = best
    m, t = polish(src, tgt, m, t)
    rms = pose_rms(src, tgt, m, t)
    if p.refine:  # optional: CPD again on the refine clouds, from the coarse pose and variance
        r2, t2, _, _ = rigid_cpd(tgt.refine_mm, src.refine_mm @ m + t, p, sigma2=max(s2, 1e-4), parallel=parallel)
        n_reg += 1
        m2, tt2 = _compose(m, t, r2, t2)
        m2, tt2 = polish(src, tgt, m2, tt2)
        rms2 = pose_rms(src, tgt, m2, tt2)
        if rms2 < rms:  # the search looks for the best pose: a refinement is kept only when it helps
            rms, m, t = rms2, m2, tt2
    return PairResult(rms, angle, m, t, n_reg, time.perf_counter() - t0)


def register_reference(src: Cloud, tgt: Cloud, p: CPDParams, parallel: bool = True,
                       use_symmetry: bool = False) -> PairResult:
    """The slow reference: CPD at p.reference_mm from every start rotation, scored like the fast search.
    use_symmetry: start rotations that the clouds' symmetry makes equivalent are registered once (the benchmark
    on full grids, where one 2 mm registration takes seconds)."""
    t0 = time.perf_counter()
    a = voxel_downsample(src.points_mm, p.reference_mm)
    b = voxel_downsample(tgt.points_mm, p.reference_mm)
    if min(len(a), len(b)) < 3:
        return _empty()
    best = None
    angles = start_angles(src, tgt, p.n_rotations) if use_symmetry else \
        [360.0 * i / p.n_rotations for i in range(p.n_rotations)]
    for angle in angles:
        rz = rotation_z(angle)
        r, t, _, _ = rigid_cpd(b, a @ rz, p, parallel=parallel)
        m, t = _compose(rz, np.zeros(3), r, t)
        m, t = polish(src, tgt, m, t)
        rms = pose_rms(src, tgt, m, t)
        if best is None or rms < best.rms_mm:
            best = PairResult(rms, angle, m, t, 0)
    best.registrations = len(angles)
    best.seconds = time.perf_counter() - t0
    return best
