"""Grid build + permeability prediction for a 200 mm x 200 mm part at 1 mm cells (issue 2's speed targets).

    .venv/bin/python benchmarks/bench_grid.py [--no-poisson]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import report, timeit  # noqa: E402


def wavy_part(n: int = 200) -> "Geometry":
    """A 200 x 200 mm corrugated heightfield solid, 1 mm vertex pitch (~80,000 top triangles)."""
    import trimesh

    from workbench.geometry import Geometry

    x, y = np.meshgrid(np.linspace(-100, 100, n + 1), np.linspace(-100, 100, n + 1))
    z = 10 + 3 * np.sin(2 * np.pi * x / 30) * np.cos(2 * np.pi * y / 45)
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    top = trimesh.Trimesh(v, f, process=False)
    base = trimesh.creation.box((200, 200, 5))
    base.apply_translation((0, 0, 2.5))
    m = trimesh.util.concatenate([top, base])
    return Geometry(np.asarray(m.vertices, float), np.asarray(m.faces), content_hash="bench-wavy")


def main(poisson: bool = True) -> None:
    os.environ.setdefault("WORKBENCH_HOME", tempfile.mkdtemp(prefix="wb-bench-"))
    import trimesh

    from workbench import builders, cache, gripper
    from workbench.geometry import Geometry
    from workbench.grid import GridParams, HeightGrid

    g = gripper.get("default")
    plate = trimesh.creation.box((200, 200, 10))
    parts = {"plate 200x200": Geometry(np.asarray(plate.vertices, float), np.asarray(plate.faces)),
             "wavy 200x200": wavy_part()}
    from workbench.assess import instantiate

    perm = instantiate(["permeability"])[0]
    rows = []
    for pname, geom in parts.items():
        settings = [("raster", GridParams(), 0.3), ("sampled uniform 300k", GridParams(builder="sampled"), 1.0)]
        if poisson:
            settings.append(("sampled poisson 300k", GridParams(builder="sampled", sampler="poisson"), None))
        for label, params, target in settings:
            def run():
                grid = builders.build(geom, params)
                return perm.predict(grid, g)

            best, med, pred = timeit(run, repeat=1 if "poisson" in label else 3)
            rows.append({"part": pname, "builder": label, "best_s": best, "median_s": med,
                         "target_s": target if target else "-", "ok": ("yes" if best < target else "NO") if target else "-",
                         "s_a_perm_porous": pred.details["s_a_permeability_porous"]})
        grid = cache.grid_for(geom, GridParams())
        path = cache.grid_path(cache.geometry_hash(geom), GridParams())
        best, med, _ = timeit(lambda: HeightGrid.load(path), repeat=20)
        rows.append({"part": pname, "builder": "cached grid load", "best_s": best, "median_s": med,
                     "target_s": 0.02, "ok": "yes" if med < 0.02 else "NO", "s_a_perm_porous": "-"})
    report("bench_grid", rows)


if __name__ == "__main__":
    main(poisson="--no-poisson" not in sys.argv)
