"""A 5-million-triangle part: prediction time and peak memory (issue 8: within 4 GiB, with progress).

    .venv/bin/python benchmarks/bench_large.py [--triangles 5000000]
"""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402


def heightfield_stl(path: Path, n_triangles: int) -> None:
    """A 300 mm x 300 mm wavy heightfield with about n_triangles triangles, written as binary STL in chunks."""
    n = int(np.sqrt(n_triangles / 2))
    xs = np.linspace(-150, 150, n + 1)
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + np.uint32(2 * n * n).tobytes())
        for r in range(n):
            x0, x1 = xs[:-1], xs[1:]
            y0, y1 = np.full(n, xs[r]), np.full(n, xs[r + 1])

            def z(x, y):
                return 10 + 2 * np.sin(x / 7.0) * np.cos(y / 11.0)

            a = np.column_stack([x0, y0, z(x0, y0)])
            b = np.column_stack([x1, y0, z(x1, y0)])
            c = np.column_stack([x1, y1, z(x1, y1)])
            d = np.column_stack([x0, y1, z(x0, y1)])
            rec = np.zeros(2 * n, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            rec["v"][:n] = np.stack([a, b, c], axis=1)
            rec["v"][n:] = np.stack([a, c, d], axis=1)
            rec["n"][:, 2] = 1
            fh.write(rec.tobytes())


def main() -> None:
    n_tri = int(sys.argv[sys.argv.index("--triangles") + 1]) if "--triangles" in sys.argv else 5_000_000
    os.environ.setdefault("WORKBENCH_HOME", tempfile.mkdtemp(prefix="wb-bench-"))
    path = Path(tempfile.mkdtemp()) / "large.stl"
    heightfield_stl(path, n_tri)
    from workbench import assess, geometry, gripper
    from workbench.progress import rich_progress

    t0 = time.perf_counter()
    with rich_progress("large part", enabled=True) as progress:
        geom = geometry.load(path)
        t_load = time.perf_counter() - t0
        res = assess.assess(geom, gripper.get("default"), ["permeability"], progress=progress)
    total = time.perf_counter() - t0
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report("bench_large", [{"triangles": len(geom.faces), "load_s": t_load, "predict_total_s": total,
                            "peak_rss_mib": peak_mib, "limit_mib": 4096, "ok": "yes" if peak_mib < 4096 else "NO",
                            "s_a_perm": res["grid"]["s_a_permeability"]}])


if __name__ == "__main__":
    main()
