"""Several partial scans of one part stitched into one cloud.

A fixed camera sees one side of a part; turning the part between shots gives views that overlap. Each further
view is registered to the views stitched so far: a global alignment from FPFH features matched with RANSAC
(no initial guess needed), refined by point-to-plane ICP on denser points (Rusu et al. 2009; open3d's pipeline).
A view whose ICP fitness (the share of its points with a partner within the match distance) or inlier RMSE is
poor did not register, and is refused with its numbers rather than merged into a wrong part. The merged cloud is
down-sampled on a voxel grid so overlaps are not denser than the rest.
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


@dataclass(frozen=True)
class Registration:
    """One view's registration onto the views before it."""

    source: str
    transform: np.ndarray  # 4 x 4, the view's points into the first view's frame
    fitness: float
    rmse_mm: float
    points: int
    ambiguous: bool = False

    def to_dict(self) -> dict:
        return {"source": self.source, "fitness": round(self.fitness, 4), "rmse_mm": round(self.rmse_mm, 4),
                "points": self.points, "ambiguous": self.ambiguous, "transform": self.transform.round(6).tolist()}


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


def register(source: np.ndarray, target: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float, float, bool]:
    """(4 x 4 transform taking `source` onto `target`, ICP fitness, inlier RMSE in mm, ambiguous): each global
    candidate is refined on a coarse copy, the best one again at the cell size. `ambiguous` when another
    candidate fits nearly as well in a pose more than a few millimetres away: the part looks alike there (a
    symmetry only small features break)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    src, tgt = _cloud(source), _cloud(target)
    src_down, src_f = _features(src, FEATURE_VOXEL_MM)
    tgt_down, tgt_f = _features(tgt, FEATURE_VOXEL_MM)
    mid = 2 * ICP_VOXEL_MM
    src_mid, tgt_mid = src.voxel_down_sample(mid), tgt.voxel_down_sample(mid)
    tgt_mid.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * mid, max_nn=30))
    refined = [_icp(src_mid, tgt_mid, t, (4 * ICP_VOXEL_MM, mid), reg)
               for t in _coarse(src_down, tgt_down, src_f, tgt_f, seed)]
    refined.sort(key=lambda r: -r.fitness)
    best = refined[0]
    probe = np.asarray(src_mid.points)
    ambiguous = any(r.fitness >= best.fitness - AMBIGUOUS_FITNESS
                    and _rms_mm(apply(np.asarray(r.transformation), probe),
                                apply(np.asarray(best.transformation), probe)) > AMBIGUOUS_MM
                    for r in refined[1:])
    src_fine, tgt_fine = src.voxel_down_sample(ICP_VOXEL_MM), tgt.voxel_down_sample(ICP_VOXEL_MM)
    tgt_fine.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * ICP_VOXEL_MM, max_nn=30))
    fine = _icp(src_fine, tgt_fine, best.transformation, (ICP_VOXEL_MM,), reg)
    return np.asarray(fine.transformation), float(fine.fitness), float(fine.inlier_rmse), ambiguous


def _rms_mm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(axis=1).mean()))


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def stitch(views: list[tuple[str, np.ndarray]], progress=None) -> tuple[np.ndarray, list[Registration]]:
    """Merge `views` (name, points in mm) into one cloud in the first view's frame; the registrations say how
    well each view fitted. Raises GeometryError naming a view that does not register."""
    if len(views) < 2:
        raise GeometryError(views[0][0] if views else "", "stitching needs at least two scans")
    first_name, first = views[0]
    regs = [Registration(first_name, np.eye(4), 1.0, 0.0, len(first))]
    merged = np.asarray(first, dtype=np.float64)
    for i, (name, pts) in enumerate(views[1:], 1):
        if progress:
            progress(i - 1, len(views) - 1, f"registering {name}")
        transform, fitness, rmse, ambiguous = register(pts, merged, seed=i)
        if fitness < MIN_FITNESS or rmse > MAX_RMSE_MM:
            raise GeometryError(name, f"does not register onto {', '.join(r.source for r in regs)}: fitness "
                                      f"{fitness:.2f} (needs >= {MIN_FITNESS:g}), inlier RMSE {rmse:.2f} mm "
                                      f"(needs <= {MAX_RMSE_MM:g}); do the scans overlap?")
        regs.append(Registration(name, transform, fitness, rmse, len(pts), ambiguous))
        merged = np.vstack([merged, apply(transform, pts)])
    if progress:
        progress(len(views) - 1, len(views) - 1, "merging")
    out = np.asarray(_cloud(merged).voxel_down_sample(MERGE_VOXEL_MM).points)
    return out, regs


def save_ply(points: np.ndarray, path) -> None:
    """The merged cloud as a binary PLY (atomically: a reader never sees half a file)."""
    import trimesh

    from .atomic import write_bytes

    write_bytes(path, trimesh.PointCloud(points).export(file_type="ply"))


def stitch_files(paths, units=None, outliers: bool = False, progress=None):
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
    merged, regs = stitch(views, progress)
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
    merged, regs, noted, first = stitch_files(paths, units, outliers, progress)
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
