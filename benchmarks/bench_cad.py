"""CAD parts (issue 12's speed targets): STEP read + tessellation of a ~1 MB file <= 3 s; the resting poses of a
100k-triangle part <= 1 s; `predict --poses` with every method on a small part <= 3 x a single predict.

    PYTHONPATH=/tmp/gmshpkg .venv/bin/python benchmarks/bench_cad.py [--step FILE] [--only step|poses|predict]

Without --step, two ~1 MB STEP files are made with gmsh's OpenCASCADE when gmsh can be imported (see
tests/data/make_cad_fixtures.py); else those rows are left out and say why. Each STEP row gives the CPU seconds
of this process and of the kernel's (OpenCASCADE runs in a process of its own), and beside it the bare kernel
call (`to_glb_bytes` timed in a process of its own, none of our code): what is left to us is the difference.
`predict --poses` is timed twice: in this process with fits, grids and pair caches warm (the per-pose floor: each
pose is a part of its own to every method), and as the commands a user types, each a fresh process.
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
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1), os.dup2(devnull, 2)  # OpenCASCADE's writer prints its statistics on the terminal
    try:
        gmsh.write(str(path))
    finally:
        os.dup2(saved[0], 1), os.dup2(saved[1], 2)
        os.close(devnull)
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
    from workbench import cadkernel

    total = 0.0
    for pid in cadkernel.processes():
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


# the kernel call alone, in a process of its own: OpenCASCADE's core loaded, the file converted, nothing of ours
BARE = r"""
import json, os, sys, time
from workbench import cadkernel
out = os.dup(1)
devnull = os.open(os.devnull, os.O_WRONLY)
os.dup2(devnull, 1), os.dup2(devnull, 2)
c, t = time.process_time(), time.perf_counter()
cadkernel._load_core()
res = {"load": [time.process_time() - c, time.perf_counter() - t]}
for label, tol, angle in json.loads(sys.argv[2]):
    c, t = time.process_time(), time.perf_counter()
    glb = cadkernel._glb(sys.argv[1], "step", tol, angle, True)
    res[label] = [time.process_time() - c, time.perf_counter() - t, len(glb)]
os.write(out, json.dumps(res).encode())
"""


def bare_kernel(path: Path, settings: list) -> dict:
    """{label: [cpu s (all threads), wall s, GLB bytes]} and "load": [cpu, wall] of loading the core."""
    import json
    import subprocess

    r = subprocess.run([sys.executable, "-c", BARE, str(path), json.dumps(settings)], capture_output=True,
                       text=True, timeout=900)
    return json.loads(r.stdout)


def step_rows(files: list) -> list[dict]:
    from workbench import geometry, readers

    rows = []
    for kind, path in files:
        if path is None:
            rows.append({"what": "STEP read + tessellation", "size": "-", "best s": float("nan"),
                         "median s": float("nan"), "cpu s": float("nan"), "target s": 3.0,
                         "ok": "no gmsh: pass --step FILE or PYTHONPATH=/tmp/gmshpkg"})
            continue
        size = f"{path.stat().st_size / 1e6:.2f} MB"
        first = kind == files[0][0]
        if first:  # the first STEP of a session also starts the kernel's process
            c0, t0 = cpu_seconds(), time.perf_counter()
            geometry.load(path, check_pose=False)
            rows.append({"what": f"first STEP of a session (+ the kernel process: start, core load, first call), {kind}",
                         "size": size, "best s": time.perf_counter() - t0, "median s": float("nan"),
                         "cpu s": cpu_seconds() - c0, "target s": float("nan"), "ok": "-"})
        c0, k0 = cpu_seconds(), _kernel_cpu()
        repeat = 1 if kind == "holes" else 3
        best, med, g = timeit(lambda: geometry.load(path, check_pose=False), repeat=repeat)
        cpu, kcpu = (cpu_seconds() - c0) / repeat, (_kernel_cpu() - k0) / repeat
        rows.append({"what": f"STEP read + tessellation, {kind} ({len(g.faces)} triangles): ours + kernel",
                     "size": size, "best s": best, "median s": med, "cpu s": cpu, "target s": 3.0,
                     "ok": ("yes" if med <= 3.0 else "NO") + f" (kernel {kcpu:.2f} CPU s, ours {cpu - kcpu:.2f})"})
        bare = bare_kernel(path, [["ours", readers.STEP_TOLERANCE_MM, readers.STEP_ANGLE_RAD],
                                  ["coarse", 5.0, 1.0]])
        rows.append({"what": f"  bare kernel call at {readers.STEP_TOLERANCE_MM} mm / {readers.STEP_ANGLE_RAD} rad "
                             f"(core load {bare['load'][0]:.2f} CPU s apart)", "size": size,
                     "best s": bare["ours"][1], "median s": float("nan"), "cpu s": bare["ours"][0],
                     "target s": float("nan"), "ok": "floor"})
        rows.append({"what": "  bare kernel call at 5 mm / 1 rad: reading and healing, almost no tessellation",
                     "size": size, "best s": bare["coarse"][1], "median s": float("nan"), "cpu s": bare["coarse"][0],
                     "target s": float("nan"), "ok": "-"})
    return rows


def pose_rows() -> list[dict]:
    from bench_grid import wavy_part

    from workbench import poses

    rows = []
    for label, part in (("a corrugated plate", wavy_part(224)), ("worst case: an ellipsoid, every vertex on the "
                                                                 "hull", ellipsoid())):
        c0 = cpu_seconds()
        best, med, found = timeit(lambda: poses.resting_poses(part), repeat=3)
        rows.append({"what": f"resting poses, {label} ({len(part.faces)} triangles, {len(found)} poses)",
                     "size": "-", "best s": best, "median s": med, "cpu s": (cpu_seconds() - c0) / 3, "target s": 1.0,
                     "ok": "yes" if med <= 1.0 else "NO"})
    return rows


def bracket(tmp: Path) -> Path:
    """An L bracket: five resting poses of 2 % or more."""
    import trimesh

    small = tmp / "bracket.stl"
    b = trimesh.creation.box((120, 80, 6))
    rib = trimesh.creation.box((120, 6, 30))
    rib.apply_translation((0, 37, 18))
    trimesh.util.concatenate([b, rib]).export(small)
    return small


def predict_rows(tmp: Path) -> list[dict]:
    import subprocess

    from workbench import assess, geometry, gripper, poses

    small = bracket(tmp)
    g = gripper.get("default")
    meths = assess.instantiate(None)
    assess.assess(geometry.load(small, check_pose=False), g, meths)  # fits and training grids, once
    res = assess.assess_poses(small, g, meths)  # every pose's grids and pair residuals, once

    def single():
        return assess.assess(geometry.load(small, check_pose=False), g, meths)

    c0 = cpu_seconds()
    b1, m1, one = timeit(single, repeat=3)
    c1 = (cpu_seconds() - c0) / 3
    c0 = cpu_seconds()
    b2, m2, res = timeit(lambda: assess.assess_poses(small, g, meths), repeat=3)
    c2 = (cpu_seconds() - c0) / 3
    n = len(res["poses"])
    # the floor: every pose is a part of its own to every method, so a pose costs at least the methods' own time
    own = sum(p["seconds"] for r in res["poses"] for p in r["predictions"].values()) / n
    floor = own / one["seconds"]
    rows = [{"what": f"predict, all {len(meths)} methods, an L bracket, in this process (warm)", "size": "-",
             "best s": b1, "median s": m1, "cpu s": c1, "target s": float("nan"), "ok": "-"},
            {"what": f"predict --poses ({n} poses of ≥ {poses.POSES_MIN_PROBABILITY:.0%}), in this process (warm)",
             "size": "-", "best s": b2, "median s": m2, "cpu s": c2, "target s": 3 * m1,
             "ok": f"{'yes' if m2 <= 3 * m1 else 'NO'} ({c2 / c1:.1f} × in CPU, {c2 / c1 / n:.2f} × per pose; floor: "
                   f"the methods' own time per pose is {floor:.2f} × a predict's, wall)"}]

    def command(*extra):
        import resource

        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "workbench", "predict", str(small), "--no-record", *extra],
                       capture_output=True, check=True, timeout=600)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        return time.perf_counter() - t0, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime

    command()  # the fits cache on disk, as after a first session
    one = [command() for _ in range(2)]
    many = [command("--poses") for _ in range(2)]
    w1, u1 = min(t for t, _ in one), min(c for _, c in one)
    w2, u2 = min(t for t, _ in many), min(c for _, c in many)
    rows += [{"what": "workbench predict bracket.stl (a fresh process)", "size": "-", "best s": w1,
              "median s": float("nan"), "cpu s": u1, "target s": float("nan"), "ok": "-"},
             {"what": "workbench predict bracket.stl --poses (a fresh process)", "size": "-", "best s": w2,
              "median s": float("nan"), "cpu s": u2, "target s": 3 * w1,
              "ok": f"{'yes' if u2 <= 3 * u1 else 'NO'} ({u2 / u1:.1f} × in CPU, {w2 / w1:.1f} × wall)"}]
    return rows


def main(step: str | None, only: str | None) -> None:
    os.environ.setdefault("WORKBENCH_HOME", tempfile.mkdtemp(prefix="wb-bench-"))
    tmp = Path(tempfile.mkdtemp(prefix="wb-cad-"))
    rows = []
    if only in (None, "step"):
        files = [("given", Path(step))] if step else [(k, make_step(tmp / f"{k}.step", k)) for k in ("parts", "holes")]
        rows += step_rows(files)
    if only in (None, "poses"):
        rows += pose_rows()
    if only in (None, "predict"):
        rows += predict_rows(tmp)
    rows.append({"what": f"load average (1 min) on {os.cpu_count()} cores", "size": "-",
                 "best s": float(os.getloadavg()[0]), "median s": float("nan"), "cpu s": float("nan"),
                 "target s": float("nan"), "ok": "-"})
    report("bench_cad" if only is None else f"bench_cad_{only}", rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--step", default=None, help="a STEP file to time instead of the generated ones")
    ap.add_argument("--only", choices=["step", "poses", "predict"], default=None, help="one group of rows")
    a = ap.parse_args()
    main(a.step, a.only)
