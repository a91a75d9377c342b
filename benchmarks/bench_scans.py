"""Stitching three partial scans of 200,000 points each (issue 17 target: <= 10 s on 2 cores), and the top
surface of an all-round cloud.

    .venv/bin/python benchmarks/bench_scans.py
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402


def part():
    """An L-shaped block with a boss and a pad: asymmetric, as a registration test part must be."""
    import trimesh

    pieces = []
    for size, at in (((120, 80, 20), (0, 0, 10)), ((30, 20, 10), (-35, -20, 25)), ((40, 50, 12), (-80, 15, 6))):
        b = trimesh.creation.box(size)
        b.apply_translation(at)
        pieces.append(b)
    c = trimesh.creation.cylinder(radius=15, height=15)
    c.apply_translation((30, 15, 27.5))
    return trimesh.util.concatenate(pieces + [c])


def views(n_points: int = 200_000, seed: int = 1):
    """Three views from above at different tilts, each turned and shifted by a known transform, 0.1 mm noise."""
    import trimesh
    from scipy.spatial.transform import Rotation

    from workbench import stitch

    rng = np.random.default_rng(seed)
    mesh = part()
    out = []
    for i, d in enumerate([(0.5, 0, 1), (-0.5, 0.3, 1), (0, -0.6, 1)]):
        pts, fi = trimesh.sample.sample_surface(mesh, int(n_points * 2.2), seed=seed + i)
        d = np.asarray(d, float) / np.linalg.norm(d)
        p = np.asarray(pts)[mesh.face_normals[fi] @ d > 0.2][:n_points]
        t = np.eye(4)
        if i:
            t[:3, :3] = Rotation.from_euler("xyz", rng.uniform(-25, 25, 3), degrees=True).as_matrix()
            t[:3, 3] = rng.uniform(-40, 40, 3)
        out.append((f"scan{i}", stitch.apply(t, p) + rng.normal(0, 0.1, p.shape), p, t))
    return out


def main() -> None:
    from workbench import clouds, stitch

    vs = views()
    t0 = time.perf_counter()
    merged, regs = stitch.stitch([(name, pts) for name, pts, _, _ in vs])
    t_stitch = time.perf_counter() - t0
    err = max(float(np.sqrt(((stitch.apply(r.transform, stitch.apply(t, p)) - p) ** 2).sum(axis=1).mean()))
              for (_, _, p, t), r in zip(vs, regs))
    all_round = np.vstack([p for _, _, p, _ in vs])
    t0 = time.perf_counter()
    clouds.prepare(all_round)
    t_top = time.perf_counter() - t0
    load = os.getloadavg()[0]
    report("bench_scans", [
        {"work": "stitch 3 scans x 200k points (register, merge, down-sample)", "target_s": 10.0,
         "seconds": round(t_stitch, 2), "worst view error mm RMS": round(err, 3), "load": round(load, 1)},
        {"work": f"top surface of a {len(all_round)}-point cloud", "target_s": 1.0, "seconds": round(t_top, 2),
         "worst view error mm RMS": "-", "load": round(load, 1)},
    ])


if __name__ == "__main__":
    main()
