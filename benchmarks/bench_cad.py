"""CAD parts (issue 12's speed targets): STEP read + tessellation of a ~1 MB file <= 3 s; the resting poses of a
100k-triangle part <= 1 s; `predict --poses` with every method on a small part <= 3 x a single predict.

    .venv/bin/python benchmarks/bench_cad.py [--step FILE]

Without --step, a ~1 MB STEP file (a 300 x 300 x 10 mm plate with 256 holes) is made with gmsh's OpenCASCADE
when gmsh can be imported (`PYTHONPATH=/tmp/gmshpkg`, see tests/data/make_cad_fixtures.py); else that row is
left out and says why.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import report, timeit  # noqa: E402


def make_step(path: Path, kind: str) -> Path | None:
    """`parts`: 36 plates of 35 x 35 x 5 mm with four Ø6 holes each, side by side (1.2 MB, a typical assembly of
    simple faces); `holes`: one 300 x 300 x 10 mm plate with 256 holes (1.0 MB, every hole a wire of one face,
    which the kernel's import heals in time growing with the square of the wires: the worst case)."""
    try:
        import gmsh
    except ImportError:
        return None
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    occ = gmsh.model.occ
    if kind == "parts":
        for i in range(6):
            for j in range(6):
                x, y = 40 * i, 40 * j
                b = occ.addBox(x, y, 0, 35, 35, 5)
                hs = [occ.addCylinder(x + 8 + 19 * a, y + 8 + 19 * c, -1, 0, 0, 7, 3) for a in (0, 1) for c in (0, 1)]
                occ.cut([(3, b)], [(3, h) for h in hs])
    else:
        n = 16
        body = occ.addBox(0, 0, 0, 300, 300, 10)
        holes = [occ.addCylinder(15 + 270 * i / (n - 1), 15 + 270 * j / (n - 1), -1, 0, 0, 12, 3)
                 for i in range(n) for j in range(n)]
        occ.cut([(3, body)], [(3, h) for h in holes])
    occ.synchronize()
    gmsh.write(str(path))
    gmsh.finalize()
    return path


def cpu_seconds() -> float:
    """This process's and its finished children's CPU time (the kernel runs in a child): on a shared, loaded
    machine it is the figure that says what the work costs, the wall time what the user waited."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime + _kernel_cpu()


def _kernel_cpu() -> float:
    """CPU time of the live OpenCASCADE process (it stays for the next file, so it is no finished child)."""
    from workbench import readers

    pool, total = readers._kernel_pool, 0.0
    for pid in list(getattr(pool, "_processes", None) or {}):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            pass
    return total


def ellipsoid(n_faces: int = 100_000):
    """A 200 x 120 x 40 mm ellipsoid of about n_faces triangles: every vertex on the hull (200,000 hull facets),
    the hardest case for the convex hull, which dominates."""
    import trimesh

    from workbench.geometry import Geometry

    k = int(np.sqrt(n_faces / 4))  # uv_sphere(count=[k, k]) has about 4 k² triangles
    m = trimesh.creation.uv_sphere(radius=1.0, count=[k, k])
    m.vertices *= [100, 60, 20]
    return Geometry(np.asarray(m.vertices, float), np.asarray(m.faces), source="ellipsoid", content_hash="bench-ell")


def main(step: str | None) -> None:
    os.environ.setdefault("WORKBENCH_HOME", tempfile.mkdtemp(prefix="wb-bench-"))
    from workbench import assess, geometry, gripper, poses

    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="wb-cad-"))
    files = [("given", Path(step))] if step else [(k, make_step(tmp / f"{k}.step", k)) for k in ("parts", "holes")]
    for kind, path in files:
        if path is None:
            rows.append({"what": "STEP read + tessellation", "size": "-", "best s": float("nan"),
                         "median s": float("nan"), "cpu s": float("nan"), "target s": 3.0,
                         "ok": "no gmsh: pass --step FILE"})
            continue
        c0 = cpu_seconds()
        repeat = 1 if kind == "holes" else 3
        best, med, g = timeit(lambda: geometry.load(path, check_pose=False), repeat=repeat)
        rows.append({"what": f"STEP read + tessellation, {kind} ({len(g.faces)} triangles)",
                     "size": f"{path.stat().st_size / 1e6:.2f} MB", "best s": best, "median s": med,
                     "cpu s": (cpu_seconds() - c0) / repeat, "target s": 3.0, "ok": "yes" if med <= 3.0 else "NO"})
    from bench_grid import wavy_part

    for label, part in (("a corrugated plate", wavy_part(224)), ("worst case: an ellipsoid, every vertex on the "
                                                                 "hull", ellipsoid())):
        c0 = cpu_seconds()
        best, med, found = timeit(lambda: poses.resting_poses(part), repeat=3)
        rows.append({"what": f"resting poses, {label} ({len(part.faces)} triangles, {len(found)} poses)",
                     "size": "-", "best s": best, "median s": med, "cpu s": (cpu_seconds() - c0) / 3, "target s": 1.0,
                     "ok": "yes" if med <= 1.0 else "NO"})
    # a small part, every method, fits warm (as in the second prediction of a session)
    import trimesh

    small = tmp / "bracket.stl"  # an L bracket: five resting poses of 3 % or more
    b = trimesh.creation.box((120, 80, 6))
    rib = trimesh.creation.box((120, 6, 30))
    rib.apply_translation((0, 37, 18))
    trimesh.util.concatenate([b, rib]).export(small)
    g = gripper.get("default")
    meths = assess.instantiate(None)
    assess.assess(geometry.load(small, check_pose=False), g, meths)  # fits and training grids, once

    def single():
        return assess.assess(geometry.load(small, check_pose=False), g, meths)

    def all_poses():
        return assess.assess_poses(small, g, meths)

    c0 = cpu_seconds()
    b1, m1, _ = timeit(single, repeat=3)
    c1 = (cpu_seconds() - c0) / 3
    c0 = cpu_seconds()
    b2, m2, res = timeit(all_poses, repeat=3)
    c2 = (cpu_seconds() - c0) / 3
    rows.append({"what": f"predict, all {len(meths)} methods, an L bracket", "size": "-", "best s": b1,
                 "median s": m1, "cpu s": c1, "target s": float("nan"), "ok": "-"})
    rows.append({"what": f"predict --poses ({len(res['poses'])} poses of ≥ {poses.POSES_MIN_PROBABILITY:.0%})",
                 "size": "-", "best s": b2, "median s": m2, "cpu s": c2, "target s": 3 * m1,
                 "ok": "yes" if m2 <= 3 * m1 else f"NO ({m2 / m1:.1f} ×, {m2 / m1 / len(res['poses']):.2f} × per pose)"})
    rows.append({"what": f"load average (1 min) on {os.cpu_count()} cores", "size": "-",
                 "best s": float(os.getloadavg()[0]), "median s": float("nan"), "cpu s": float("nan"),
                 "target s": float("nan"), "ok": "-"})
    report("bench_cad", rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--step", default=None, help="a STEP file to time instead of the generated one")
    main(ap.parse_args().step)
