"""Several partial scans of one part stitched into one cloud.

A fixed camera sees one side of a part; turning the part between shots gives views that overlap. Each further
view is registered to the views stitched so far: a global alignment from FPFH features matched with RANSAC
(no initial guess needed), refined by point-to-plane ICP on denser points (Rusu et al. 2009; open3d's pipeline).
A view whose ICP fitness (the share of its points with a partner within the match distance) or inlier RMSE is
poor did not register, and is refused with its numbers rather than merged into a wrong part. The merged cloud is
down-sampled on a voxel grid so overlaps are not denser than the rest.

Fitness alone cannot tell a view slid along a flat face from the right pose: sliding a flat top onto itself can
overlap more than the true pose does. The scans are taken from the side the gripper approaches (`up`), so each
one saw empty space above its surface; a pose that puts one view's points there (more than FREE_SPACE_TOL_MM
above the other's highest point in and around a column it saw) contradicts what the other camera saw. The candidate with
the best fitness among those that keep that free space is taken, and a view none of them fits is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import GeometryError

FEATURE_VOXEL_MM = 5.0  # features on a coarse copy; FPFH's 25 mm radius sees a part's features, not just a face
ICP_VOXEL_MM = 1.0  # refinement at the grid's cell size
MERGE_VOXEL_MM = 0.5  # half a cell: even density, and still >= 2 points per 1 mm cell where a view saw it
MIN_FITNESS = 0.3  # at least 30 % of a view must overlap what is already stitched
MAX_RMSE_MM = 1.5  # inlier RMSE above this at a 1 mm refinement: a wrong or sliding match
RANSAC_SEEDS = 4
AMBIGUOUS_FITNESS = 0.02  # another alignment within this fitness of the best...
AMBIGUOUS_MM = 5.0  # ...but this far away: the views alone cannot tell the two apart
FREE_SPACE_CELL_MM = 2.0  # columns along `up` on the 1 mm copies: about 4 points of the other view in each
FREE_SPACE_TOL_MM = 3.0  # above the other view's highest point near there by more than noise
MAX_FREE_SPACE = 0.05  # share of a view's points in the other's free space: right poses 0.000, slid >= 0.10


@dataclass(frozen=True)
class Registration:
    """One view's registration onto the views before it."""

    source: str
    transform: np.ndarray  # 4 x 4, the view's points into the first view's frame
    fitness: float
    rmse_mm: float
    points: int
    ambiguous: bool = False
    free_space: float = 0.0  # share of points in the free space the other views saw (`free_space_share`)

    def to_dict(self) -> dict:
        return {"source": self.source, "fitness": round(self.fitness, 4), "rmse_mm": round(self.rmse_mm, 4),
                "points": self.points, "ambiguous": self.ambiguous, "free_space": round(self.free_space, 4),
                "transform": self.transform.round(6).tolist()}


def _cloud(points: np.ndarray):
    import open3d as o3d  # slow import: only here

    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64))
    return pc


def _features(pc, voxel: float):
    import open3d as o3d

    down = pc.voxel_down_sample(voxel)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
    return down, fpfh


def _coarse(src_down, tgt_down, src_f, tgt_f, seed: int) -> list[np.ndarray]:
    """Candidate global alignments: fast global registration (Zhou et al. 2016) and RANSAC from RANSAC_SEEDS seeds.
    A part with large flat faces has many look-alike features, and one estimate alone can land in a wrong pose
    (RANSAC runs in parallel threads, so even a seeded one varies from run to run: several make a miss rare)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    dist = 1.5 * FEATURE_VOXEL_MM
    out = [reg.registration_fgr_based_on_feature_matching(
        src_down, tgt_down, src_f, tgt_f,
        reg.FastGlobalRegistrationOption(maximum_correspondence_distance=dist)).transformation]
    for k in range(RANSAC_SEEDS):
        o3d.utility.random.seed(seed * 7 + k)
        out.append(reg.registration_ransac_based_on_feature_matching(
            src_down, tgt_down, src_f, tgt_f, True, dist, reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
            reg.RANSACConvergenceCriteria(50_000, 0.999)).transformation)
    return out


def _icp(src, tgt, transform, distances, reg):
    for d in distances:
        fine = reg.registration_icp(src, tgt, d, transform, reg.TransformationEstimationPointToPlane(),
                                    reg.ICPConvergenceCriteria(1e-5, 1e-5, max_iteration=30))
        transform = fine.transformation
    return fine


def _above_share(a: np.ndarray, b: np.ndarray) -> float:
    """Share of `a`'s points, among those in a column (FREE_SPACE_CELL_MM square along z) where `b` has points,
    that lie more than FREE_SPACE_TOL_MM above b's highest point in that column and the 8 around it: where b's
    camera saw through to b's surface, so nothing of the part can be (both in a frame whose +z points to the
    cameras). The neighbours keep a column cut by a raised face's edge, where b's samples missed the sliver of
    the face inside it, from counting the other view's points on that sliver."""
    if not len(a) or not len(b):
        return 0.0
    lo = np.minimum(a[:, :2].min(axis=0), b[:, :2].min(axis=0))
    ka = np.floor((a[:, :2] - lo) / FREE_SPACE_CELL_MM).astype(np.int64) + 1
    kb = np.floor((b[:, :2] - lo) / FREE_SPACE_CELL_MM).astype(np.int64) + 1
    width = int(max(ka[:, 0].max(), kb[:, 0].max())) + 2
    ia, ib = ka[:, 0] + width * ka[:, 1], kb[:, 0] + width * kb[:, 1]
    order = np.argsort(ia)  # sorted queries: searchsorted walks the columns once instead of jumping about
    ia, za = ia[order], a[order, 2]
    cols, inv = np.unique(ib, return_inverse=True)
    top = np.full(len(cols), -np.inf)
    np.maximum.at(top, inv, b[:, 2])
    at = np.clip(np.searchsorted(cols, ia), 0, len(cols) - 1)
    seen = cols[at] == ia
    if not seen.any():
        return 0.0
    ia, highest = ia[seen], top[at[seen]]
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            j = ia + dx + width * dy
            at = np.clip(np.searchsorted(cols, j), 0, len(cols) - 1)
            highest = np.where(cols[at] == j, np.maximum(highest, top[at]), highest)
    return float((za[seen] > highest + FREE_SPACE_TOL_MM).sum() / seen.sum())


def free_space_share(source: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> float:
    """How much of either view lies in the free space the other one saw, seen from `up` (the side the scans were
    taken from, in the target's frame): the larger share of the two. Near 0 in the right pose (noise, a wall's
    top edge); a view slid along a flat face puts its raised features where the other saw the face below."""
    from .poses import rotation_to_z

    rot = rotation_to_z(np.asarray(up, dtype=float) / np.linalg.norm(up))
    s, t = source @ rot.T, target @ rot.T
    return max(_above_share(s, t), _above_share(t, s))


def register(source: np.ndarray, target: np.ndarray, seed: int = 0, up=(0.0, 0.0, 1.0),
             name: str = "") -> Registration:
    """`source`'s registration onto `target` (its transform, ICP fitness, inlier RMSE in mm, free-space share):
    each global candidate is refined on a coarse copy; of those that keep the free space the views saw
    (`free_space_share` <= MAX_FREE_SPACE) the best fitness is refined again at the cell size (when none does,
    the best fitness, whose share then says why it is refused). `ambiguous` when another kept candidate fits
    nearly as well in a pose more than a few millimetres away: the part looks alike there (a symmetry only small
    features break)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    src, tgt = _cloud(source), _cloud(target)
    src_down, src_f = _features(src, FEATURE_VOXEL_MM)
    tgt_down, tgt_f = _features(tgt, FEATURE_VOXEL_MM)
    mid = 2 * ICP_VOXEL_MM
    src_mid, tgt_mid = src.voxel_down_sample(mid), tgt.voxel_down_sample(mid)
    tgt_mid.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * mid, max_nn=30))
    src_fine, tgt_fine = src.voxel_down_sample(ICP_VOXEL_MM), tgt.voxel_down_sample(ICP_VOXEL_MM)
    fine_pts, tgt_pts = np.asarray(src_fine.points), np.asarray(tgt_fine.points)
    refined = [_icp(src_mid, tgt_mid, t, (4 * ICP_VOXEL_MM, mid), reg)
               for t in _coarse(src_down, tgt_down, src_f, tgt_f, seed)]
    free = [free_space_share(apply(np.asarray(r.transformation), fine_pts), tgt_pts, up) for r in refined]
    kept = [r.fitness >= MIN_FITNESS and f <= MAX_FREE_SPACE for r, f in zip(refined, free)]  # a pose off the
    # target keeps its free space too, so only one that overlaps counts
    order = sorted(range(len(refined)), key=lambda i: (not kept[i], -refined[i].fitness))
    best = refined[order[0]]
    probe = np.asarray(src_mid.points)
    ambiguous = any(refined[i].fitness >= best.fitness - AMBIGUOUS_FITNESS and kept[i]
                    and _rms_mm(apply(np.asarray(refined[i].transformation), probe),
                                apply(np.asarray(best.transformation), probe)) > AMBIGUOUS_MM
                    for i in order[1:])
    tgt_fine.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * ICP_VOXEL_MM, max_nn=30))
    fine = _icp(src_fine, tgt_fine, best.transformation, (ICP_VOXEL_MM,), reg)
    transform = np.asarray(fine.transformation)
    return Registration(name, transform, float(fine.fitness), float(fine.inlier_rmse), len(source), ambiguous,
                        free_space_share(apply(transform, fine_pts), tgt_pts, up))


def _rms_mm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def refusal(r: Registration, onto: str) -> str | None:
    """Why registration `r` (onto the scans named `onto`) is refused, with its numbers and what to do; None when
    it is kept."""
    if r.fitness < MIN_FITNESS or r.rmse_mm > MAX_RMSE_MM:
        return (f"does not register onto {onto}: fitness {r.fitness:.2f} (needs >= {MIN_FITNESS:g}), inlier RMSE "
                f"{r.rmse_mm:.2f} mm (needs <= {MAX_RMSE_MM:g}); do the scans overlap?")
    if r.free_space > MAX_FREE_SPACE:
        return (f"does not register consistently onto {onto}: its best pose (fitness {r.fitness:.2f}, inlier RMSE "
                f"{r.rmse_mm:.2f} mm) puts {r.free_space:.0%} of the points where the other scans saw empty space "
                f"above the part (needs <= {MAX_FREE_SPACE:.0%}): the views overlap too little or mostly on a flat "
                f"face, so the scan slides along it; rescan with more overlap (well over half) or with a feature "
                f"(an edge, a step) in the overlap")
    return None


def stitch(views: list[tuple[str, np.ndarray]], progress=None, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray,
                                                                                               list[Registration]]:
    """Merge `views` (name, points in mm) into one cloud in the first view's frame; the registrations say how
    well each view fitted. `up`: the side the scans were taken from, in the first view's frame (the approach).
    Raises GeometryError naming a view that does not register, or only in a pose that puts its points where the
    views before it saw empty space (views overlapping mostly on a flat face)."""
    if len(views) < 2:
        raise GeometryError(views[0][0] if views else "", "stitching needs at least two scans")
    first_name, first = views[0]
    regs = [Registration(first_name, np.eye(4), 1.0, 0.0, len(first))]
    merged = np.asarray(first, dtype=np.float64)
    for i, (name, pts) in enumerate(views[1:], 1):
        if progress:
            progress(i - 1, len(views) - 1, f"registering {name}")
        r = register(pts, merged, seed=i, up=up, name=name)
        problem = refusal(r, ", ".join(x.source for x in regs))
        if problem:
            raise GeometryError(name, problem)
        regs.append(r)
        merged = np.vstack([merged, apply(r.transform, pts)])
    if progress:
        progress(len(views) - 1, len(views) - 1, "merging")
    out = np.asarray(_cloud(merged).voxel_down_sample(MERGE_VOXEL_MM).points)
    return out, regs


def save_ply(points: np.ndarray, path) -> None:
    """The merged cloud as a binary PLY (atomically: a reader never sees half a file)."""
    import trimesh

    from .atomic import write_bytes

    write_bytes(path, trimesh.PointCloud(points).export(file_type="ply"))


def stitch_files(paths, units=None, outliers: bool = False, progress=None, up=(0.0, 0.0, 1.0)):
    """Read each scan (every point, in its own frame) and stitch them: (merged points in the first scan's frame,
    registrations, warnings, the first scan's Geometry). What `predict --stitch` and the TUI's "add scan" share;
    the approach and the top surface are applied to the merged cloud afterwards (`load_stitched`)."""
    from pathlib import Path

    from . import geometry

    views, noted, first = [], [], None
    for path in paths:
        g, n = geometry.load_noting(path, units, surface="all", outliers=outliers)
        if g.is_mesh:
            raise GeometryError(path, "--stitch takes point clouds (scans); this file is a mesh")
        views.append((Path(path).name, g.vertices))
        noted += [w for w in n if "covers more than the top surface" not in w]  # judged on the merged cloud
        first = first or g
    merged, regs = stitch(views, progress, up)
    return merged, regs, noted, first


def load_stitched(paths, units=None, approach: str = "+z", surface: str = "auto", outliers: bool = False,
                  progress=None):
    """Read each scan (every point, in its own frame), stitch them, then turn the merged cloud to `approach` and
    keep the surface the gripper meets: (Geometry, warnings, registrations)."""
    import hashlib
    import warnings

    from . import clouds, geometry, poses

    if poses.parse(approach)[0] == "stable":
        raise GeometryError(paths[0] if paths else "", "--approach stable needs a closed mesh; a stitched cloud "
                                                        "takes +z, -z, ±x, ±y or a vector")
    # the scans were taken from the side the gripper approaches: that side's empty space checks each pose
    up = poses.resolve(None, approach).approach
    merged, regs, noted, first = stitch_files(paths, units, outliers, progress, up)
    h = hashlib.sha256(np.ascontiguousarray(merged).tobytes()).hexdigest()
    geom = geometry.Geometry(merged, None, "+".join(str(p) for p in paths), h, units=dict(first.units))
    geom.meta["stitch"] = [r.to_dict() for r in regs]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom = geometry.validate(geom, geom.source, None)
        geom = poses.apply(geom, poses.resolve(geom, approach))
        clouds.prepare_geometry(geom, surface, False)
    noted += [str(w.message) for w in caught]
    noted += [f"{r.source}: registered ambiguously (the part looks alike in another pose): check the merged "
              f"cloud" for r in regs if r.ambiguous]
    return geom, noted, regs
