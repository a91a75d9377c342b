"""Two top views of the test part overlapping over a given length, mostly on its flat top: how far off the
registration lands, its fitness, its free-space share and the true pose's (the figures of docs/scans.md), and
whether the view is refused. Accuracy, not speed: CPU seconds per registration are given for reference.

    PYTHONPATH=.:plugins .venv/bin/python benchmarks/bench_stitch_overlap.py [--seeds 11,12,13] [--overlaps 60,100,120]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_scans import part  # noqa: E402
from common import report  # noqa: E402


def _truth() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", (4, -3, 30), degrees=True).as_matrix()
    t[:3, 3] = (25.0, -15.0, 5.0)
    return t


def two_views(overlap_mm: float, seed: int):
    """As tests/test_stitch_free_space.py: the left and right ends of the 160 mm part seen from above, the second
    turned and moved by `_truth()`, 0.05 mm noise."""
    import trimesh

    from workbench import stitch

    mesh = part()
    rng = np.random.default_rng(seed)
    out = []
    for d, s in (((0.4, 0.2, 1), 21), ((-0.4, -0.2, 1), 22)):
        pts, fi = trimesh.sample.sample_surface(mesh, 120_000, seed=s)
        d = np.asarray(d, float) / np.linalg.norm(d)
        out.append(np.asarray(pts)[mesh.face_normals[fi] @ d > 0.2])
    left, right = out
    left, right = left[left[:, 0] < -10 + overlap_mm / 2], right[right[:, 0] > -10 - overlap_mm / 2]
    return (left + rng.normal(0, 0.05, left.shape),
            stitch.apply(_truth(), right) + rng.normal(0, 0.05, right.shape), right)


def main() -> None:
    from workbench import stitch

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="11,12,13")
    ap.add_argument("--overlaps", default="60,80,100,110,120,140")
    a = ap.parse_args()
    rows = []
    for overlap in map(int, a.overlaps.split(",")):
        for seed in map(int, a.seeds.split(",")):
            s0, s1, right = two_views(overlap, seed)
            t0 = time.process_time()
            r = stitch.register(s1, s0, seed=1)
            cpu = time.process_time() - t0
            back = stitch.apply(r.transform, stitch.apply(_truth(), right))
            verdict = "refused" if stitch.refusal(r, "scan0") else "stitched"
            rows.append({"overlap_mm": overlap, "seed": seed,
                         "off_mm": round(float(np.sqrt(((back - right) ** 2).sum(axis=1).mean())), 2),
                         "fitness": round(r.fitness, 3), "free_space": round(r.free_space, 3),
                         "true_pose_free_space": round(stitch.free_space_share(
                             stitch.apply(np.linalg.inv(_truth()), s1), s0), 3),
                         "verdict": verdict, "cpu_s": round(cpu, 2)})
    report("bench_stitch_overlap", rows)


if __name__ == "__main__":
    main()
