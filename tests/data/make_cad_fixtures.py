"""Write the CAD fixtures in this folder with a real CAD kernel (gmsh's OpenCASCADE), once; the small files it
writes are committed, so the tests need no kernel of their own beyond the reader's.

    pip install --target /tmp/gmshpkg gmsh   # ~40 MB wheel; its libgmsh.so must sit in /tmp/gmshpkg/lib
    PYTHONPATH=/tmp/gmshpkg python tests/data/make_cad_fixtures.py

* plate_in.step / plate_in.stl / plate_in.igs: a 200 × 150 × 6 mm plate with two 40 × 40 mm through-holes and
  a 3 mm deep 30 × 50 mm pocket, off-centre, modelled in inches. gmsh writes STEP and IGES in its model's numbers
  labelled millimetres and cannot be told otherwise, so the unit record is then relabelled inch (STEP: the
  conversion-based unit every CAD system writes, INCH = 25.4 mm; IGES: unit flag 1, "INCH"); the STL is gmsh's
  surface mesh of the same model, in the same inch numbers (STL has no unit: read it with --units in), wound
  outward as a CAD system's STL is.
  Every edge lies a quarter millimetre off the lattice (cell centres and borders at multiples of 0.5 mm), away from the raster builder's sample points, so both files grid exactly.
* two_bodies.step: a 50 × 40 × 10 mm box and a Ø30 × 20 mm cylinder beside it, in millimetres.
"""

from __future__ import annotations

import re
from pathlib import Path

import gmsh

HERE = Path(__file__).parent
IN = 25.4


def plate(occ):
    s = 1 / IN
    body = occ.addBox(0.25 * s, 0.25 * s, 0, 200 * s, 150 * s, 6 * s)
    holes = [occ.addBox(20.25 * s, 30.25 * s, -1 * s, 40 * s, 40 * s, 8 * s),
             occ.addBox(120.25 * s, 80.25 * s, -1 * s, 40 * s, 40 * s, 8 * s)]
    pocket = occ.addBox(30.25 * s, 90.25 * s, 3 * s, 50 * s, 30 * s, 4 * s)
    occ.cut([(3, body)], [(3, h) for h in holes] + [(3, pocket)])


def step_to_inch(path: Path) -> None:
    text = path.read_text()
    m = re.search(r"#(\d+) = \( LENGTH_UNIT\(\) NAMED_UNIT\(\*\) SI_UNIT\(\.MILLI\.,\.METRE\.\) \);", text)
    ids = [int(x) for x in re.findall(r"^#(\d+)", text, flags=re.M)]
    a, b, c = max(ids) + 1, max(ids) + 2, max(ids) + 3
    unit = m.group(1)
    text = text.replace(m.group(0), f"#{unit} = ( CONVERSION_BASED_UNIT('INCH',#{a}) LENGTH_UNIT() NAMED_UNIT(#{b}) );")
    extra = (f"#{a} = LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#{c});\n"
             f"#{b} = DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.);\n"
             f"#{c} = ( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) );\n")
    i = text.index("ENDSEC;", text.index("DATA;"))
    path.write_text(text[:i] + extra + text[i:])


def iges_to_inch(path: Path) -> None:
    """Unit flag 2 (MM) -> 1 (INCH) in the global section, re-flowed into 72-column records at delimiters."""
    lines = path.read_text().splitlines()
    g = [ln for ln in lines if len(ln) >= 73 and ln[72] == "G"]
    text = "".join(ln[:72].rstrip() if not ln[:72].rstrip().endswith(",") else ln[:72].rstrip() for ln in g)
    if ",2,2HMM," not in text:
        raise SystemExit("no millimetre unit flag in the IGES global section")
    text = text.replace(",2,2HMM,", ",1,4HINCH,", 1)
    records, cur = [], ""
    for token in re.findall(r"[^,;]*[,;]", text):
        if len(cur) + len(token) > 72:
            records.append(cur)
            cur = ""
        cur += token
    records.append(cur)
    new_g = [r.ljust(72) + f"G{i:07d}" for i, r in enumerate(records, 1)]
    first = lines.index(g[0])
    lines[first:first + len(g)] = new_g
    t = lines[-1]
    lines[-1] = re.sub(r"G\s*\d+", f"G{len(new_g):7d}", t, count=1)
    path.write_text("\n".join(lines) + "\n")


def orient_stl(path: Path) -> None:
    """gmsh winds each surface by its own parametrisation; an STL from CAD is wound outward (trimesh fixes it)."""
    import trimesh

    mesh = trimesh.load(path, process=True)
    trimesh.repair.fix_normals(mesh)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    mesh.export(path)


def main() -> None:
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("plate")
    plate(gmsh.model.occ)
    gmsh.model.occ.synchronize()
    gmsh.write(str(HERE / "plate_in.step"))
    gmsh.write(str(HERE / "plate_in.igs"))
    gmsh.model.mesh.generate(2)
    gmsh.option.setNumber("Mesh.Binary", 1)
    gmsh.write(str(HERE / "plate_in.stl"))
    gmsh.model.remove()
    gmsh.model.add("two")
    gmsh.model.occ.addBox(0, 0, 0, 50, 40, 10)
    gmsh.model.occ.addCylinder(100, 20, 0, 0, 0, 20, 15)
    gmsh.model.occ.synchronize()
    gmsh.write(str(HERE / "two_bodies.step"))
    gmsh.finalize()
    orient_stl(HERE / "plate_in.stl")
    step_to_inch(HERE / "plate_in.step")
    iges_to_inch(HERE / "plate_in.igs")


if __name__ == "__main__":
    main()
