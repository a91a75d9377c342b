"""CAD parts as they arrive: STEP/IGES/3MF/glTF/zip, the unit the file declares, bodies, and the face the gripper
meets (--approach, resting poses), with known answers from fixtures made by a CAD kernel (tests/data)."""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from workbench import assess, cache, geometry, gripper, poses
from workbench.errors import GeometryError, WorkbenchError
from workbench.grid import GridParams

DATA = Path(__file__).parent / "data"
PLATE_MM = (200.0, 150.0, 6.0)  # tests/data/make_cad_fixtures.py: a plate with two through-holes and a pocket


def grid(geom):
    return cache.grid_for(geom, GridParams(), use_cache=False)


def same_grid(a, b):
    assert a.height_mm.shape == b.height_mm.shape
    assert np.array_equal(np.isnan(a.height_mm), np.isnan(b.height_mm))
    assert np.nanmax(np.abs(a.height_mm - b.height_mm)) < 1e-5
    assert np.array_equal(a.count, b.count)


@pytest.fixture(scope="module")
def plate_mm():
    """The fixture plate in mm as one consistently wound mesh (pocket on its +z face)."""
    g = geometry.load(DATA / "plate_in.stl", units="in")
    return trimesh.Trimesh(g.vertices, g.faces, process=True)


# --- units from the file ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["plate_in.step", "plate_in.igs"])
def test_a_cad_file_in_inches_reads_as_its_stl_read_with_units_in(name):
    cad = geometry.load(DATA / name)
    stl = geometry.load(DATA / "plate_in.stl", units="in")
    assert cad.units == {"unit": "in", "source": "file"}
    assert stl.units == {"unit": "in", "source": "option"}
    assert cad.extent_mm == pytest.approx(PLATE_MM, abs=1e-4)
    same_grid(grid(cad), grid(stl))
    n_total, n_perm = grid(cad).count_in_disc(150)
    assert (n_total, n_perm) == grid(stl).count_in_disc(150)


def test_units_option_overrides_the_file_with_a_warning():
    with pytest.warns(geometry.UnitsWarning) as caught:
        g = geometry.load(DATA / "plate_in.step", units="mm")
    assert any("declares its unit as in" in str(w.message) for w in caught)
    assert g.units == {"unit": "mm", "source": "option"}
    assert g.extent_mm == pytest.approx(np.array(PLATE_MM) / 25.4, abs=1e-5)
    assert g.content_hash != geometry.load(DATA / "plate_in.step").content_hash


def test_step_and_iges_unit_records_are_read():
    from workbench.readers import iges_length_unit, step_length_unit

    assert step_length_unit((DATA / "plate_in.step").read_text()) == "in"
    assert step_length_unit((DATA / "two_bodies.step").read_text()) == "mm"
    assert iges_length_unit((DATA / "plate_in.igs").read_text()) == "in"


def _3mf_with_unit(mesh, path, unit):
    mesh.export(path)
    with zipfile.ZipFile(path) as z:
        items = {n: z.read(n) for n in z.namelist()}
    model = next(n for n in items if n.endswith(".model"))
    items[model] = re.sub(rb'unit="[a-z]+"', f'unit="{unit}"'.encode(), items[model], count=1)
    with zipfile.ZipFile(path, "w") as z:
        for n, data in items.items():
            z.writestr(n, data)


def test_3mf_with_unit_inch(plate_mm, tmp_path):
    inch = plate_mm.copy()
    inch.vertices = inch.vertices / 25.4
    _3mf_with_unit(inch, tmp_path / "plate.3mf", "inch")
    g = geometry.load(tmp_path / "plate.3mf")
    assert g.units == {"unit": "in", "source": "file"}
    assert g.extent_mm == pytest.approx(PLATE_MM, abs=1e-4)
    same_grid(grid(g), grid(geometry.load(DATA / "plate_in.stl", units="in")))


def test_glb_is_metres_with_y_up(tmp_path):
    box = trimesh.creation.box((0.2, 0.003, 0.1))  # glTF: metres, +y up, so 3 mm thick along y
    box.export(tmp_path / "plate.glb")
    g = geometry.load(tmp_path / "plate.glb")
    assert g.units == {"unit": "m", "source": "file"}
    assert g.extent_mm == pytest.approx([200, 100, 3], abs=1e-3)


# --- bodies and zips ---------------------------------------------------------------------------------------------

def test_multibody_step_merges_by_default_and_body_picks_one(cli):
    from workbench.readers import STEP_TOLERANCE_MM as tol

    merged = geometry.load(DATA / "two_bodies.step")
    assert merged.extent_mm == pytest.approx([115, 40, 20], abs=2 * tol)
    assert geometry.load(DATA / "two_bodies.step", body=1).extent_mm == pytest.approx([50, 40, 10], abs=1e-4)
    # the Ø30 cylinder's polygon lies within the tessellation tolerance of its circle, on each side
    coarse = geometry.load(DATA / "two_bodies.step", body=2)
    assert coarse.extent_mm == pytest.approx([30, 30, 20], abs=2 * tol)
    fine = geometry.load(DATA / "two_bodies.step", body=2, tolerance_mm=0.002)
    assert fine.extent_mm == pytest.approx([30, 30, 20], abs=0.004) and len(fine.faces) > len(coarse.faces)
    with pytest.raises(GeometryError, match="has 2 bodies"):
        geometry.load(DATA / "two_bodies.step", body=3)
    r = cli("info", DATA / "two_bodies.step", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert [b["index"] for b in info["bodies"]] == [1, 2]
    assert info["bodies"][0]["extent_mm"] == pytest.approx([50, 40, 10], abs=1e-4)
    assert info["bodies"][1]["extent_mm"] == pytest.approx([30, 30, 20], abs=2 * tol)
    assert info["units"] == {"unit": "mm", "source": "file"}


def test_multibody_3mf(tmp_path):
    a = trimesh.creation.box((50, 40, 10))
    b = trimesh.creation.box((30, 30, 20))
    b.apply_translation((100, 0, 5))
    trimesh.Scene([a, b]).export(tmp_path / "two.3mf")
    assert [x["triangles"] for x in geometry.bodies(geometry.read(tmp_path / "two.3mf"))] == [12, 12]
    assert geometry.load(tmp_path / "two.3mf", body=2).extent_mm == pytest.approx([30, 30, 20])
    assert geometry.load(tmp_path / "two.3mf").extent_mm == pytest.approx([140, 40, 20])  # -25 .. 115


def test_a_part_in_a_zip_reads_as_the_part(tmp_path):
    with zipfile.ZipFile(tmp_path / "part.zip", "w") as z:
        z.write(DATA / "plate_in.stl", "drawings/plate_in.stl")
        z.writestr("README.txt", "from design")
    g = geometry.load(tmp_path / "part.zip", units="in")
    same_grid(grid(g), grid(geometry.load(DATA / "plate_in.stl", units="in")))
    with zipfile.ZipFile(tmp_path / "step.zip", "w") as z:
        z.write(DATA / "plate_in.step", "plate.step")
    assert geometry.load(tmp_path / "step.zip").units == {"unit": "in", "source": "file"}


# --- the face the gripper meets --------------------------------------------------------------------------------

# the rotation that writes the part with this axis up (the inverse of the approach's)
WRITE_UP = {a: np.array(poses._AXIS_ROTATIONS[a], dtype=float).T for a in poses.AXES}


@pytest.fixture(scope="module")
def six_ways(plate_mm, tmp_path_factory):
    d = tmp_path_factory.mktemp("six")
    out = {}
    for axis, r in WRITE_UP.items():
        m = plate_mm.copy()
        m.vertices = m.vertices @ r.T
        m.export(d / f"plate_{axis}.stl")
        out[axis] = d / f"plate_{axis}.stl"
    return out


@pytest.mark.parametrize("axis", sorted(poses.AXES))
def test_the_plate_written_with_any_axis_up_grids_the_same_with_that_approach(six_ways, axis):
    ref = grid(geometry.load(six_ways["+z"]))
    g = geometry.load(six_ways[axis], approach=axis)
    assert g.pose["name"] == axis and g.pose["approach"] == list(map(float, poses.AXES[axis]))
    same_grid(grid(g), ref)
    assert ref.count_in_disc(150)[1] > 1000  # the two holes are in the disc: the counts say something


@pytest.mark.parametrize("axis", sorted(poses.AXES))
def test_stable_finds_the_face_down_pose_first(six_ways, axis):
    """The pocketed face up (the solid face on the table) is the most likely rest: its centre of mass is nearer
    the solid face, which so subtends the larger solid angle."""
    g = geometry.load(six_ways[axis], approach="stable")
    assert g.pose["name"] == "stable:1" and g.pose["approach"] == list(map(float, poses.AXES[axis]))
    assert 0.3 < g.pose["probability"] < 0.5
    same_grid(grid(g), grid(geometry.load(six_ways["+z"])))
    second = geometry.load(six_ways[axis], approach="stable:2")
    assert second.pose["approach"] == list(map(float, -np.array(poses.AXES[axis])))
    assert second.pose["probability"] < g.pose["probability"]


def test_c_is_the_same_with_the_matching_approach(six_ways):
    g = gripper.get("default")
    cs = {}
    for axis in ("+z", "-x", "+y"):
        res = assess.assess(geometry.load(six_ways[axis], approach=axis), g, ["acs", "permeability"])
        assert res["pose"]["name"] == axis and res["units"]["source"] == "assumed"
        cs[axis] = res["predictions"]["acs"].c_combined
    assert cs["-x"] == pytest.approx(cs["+z"], abs=1e-9) and cs["+y"] == pytest.approx(cs["+z"], abs=1e-9)


def test_box_resting_probabilities_match_the_quasi_static_model():
    """A 356 x 356 x 3 tray: each big face 49.6 % (trimesh.poses gives the same), each edge 0.19 %."""
    box = trimesh.creation.box((356, 356, 3))
    found = poses.resting_poses(geometry.Geometry(np.asarray(box.vertices, float), np.asarray(box.faces)))
    assert [p.probability for p in found[:2]] == pytest.approx([0.4962, 0.4962], abs=1e-4)
    assert found[0].approach == (0.0, 0.0, 1.0)  # ties: the file's own +z first
    assert sum(p.probability for p in found) == pytest.approx(1.0)


def test_a_vector_approach_turns_that_direction_to_z():
    p = poses.resolve(None, "1,1,0")
    assert p.matrix @ np.array([1, 1, 0]) / np.sqrt(2) == pytest.approx([0, 0, 1])
    assert np.linalg.det(p.matrix) == pytest.approx(1.0)
    with pytest.raises(WorkbenchError, match="zero length"):
        poses.parse("0,0,0")


def test_a_rotated_training_object_is_another_part_to_the_caches(six_ways):
    with pytest.warns(geometry.PoseWarning, match="--approach \\+y or stable"):
        plain = geometry.load(six_ways["+y"])
    turned = geometry.load(six_ways["+y"], approach="+y")
    assert plain.content_hash == geometry.file_hash(six_ways["+y"])
    assert turned.content_hash != plain.content_hash
    assert geometry.load(six_ways["+y"], approach="stable").content_hash == turned.content_hash


# --- the CLI --------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tray(tmp_path_factory):
    d = tmp_path_factory.mktemp("tray")
    box = trimesh.creation.box((356, 3, 356))  # the tray, modelled with +y up
    box.export(d / "tray.stl")
    return d / "tray.stl"


def test_predict_warns_when_the_files_z_is_probably_wrong_and_poses_lists_both_faces(cli, tray):
    r = cli("predict", tray, "-m", "permeability", "--json")
    assert r.returncode == 0, r.stderr
    assert "--approach +y or stable" in r.stderr
    res = json.loads(r.stdout)[0]
    assert res["pose"]["name"] == "+z" and any("--approach +y" in w for w in res["warnings"])
    assert res["grid"]["s_a_permeability_porous"] > 0.9  # the default answer does not change silently
    r = cli("predict", tray, "-m", "permeability", "--json", "--approach", "+y")
    assert r.returncode == 0 and "approach" not in r.stderr
    assert json.loads(r.stdout)[0]["grid"]["s_a_permeability_porous"] == 0.0
    r = cli("predict", tray, "-m", "permeability", "--poses", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)[0]
    assert [round(p["pose"]["probability"], 3) for p in out["poses"]] == [0.496, 0.496]
    assert [abs(p["pose"]["approach"][1]) for p in out["poses"]] == [1.0, 1.0]
    assert out["poses"][0]["face_up_mm"][:2] == pytest.approx([356, 356])
    assert out["best"] == 0


BAD_CLI = [
    (["--approach", "0,0,0"], "zero length"),
    (["--approach", "sideways"], "use +z, -z"),
    (["--approach", "stable:9"], "resting pose"),
    (["--body", "2"], "has 1 body"),
]


@pytest.mark.parametrize("args,words", BAD_CLI)
def test_bad_approach_and_body_are_one_line_exit_2(cli, tray, args, words):
    r = cli("predict", tray, "-m", "permeability", *args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr


def test_bad_cad_files_are_one_line_exit_2(cli, tmp_path):
    (tmp_path / "broken.step").write_text("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#1 = NONSENSE(;\nENDSEC;\n"
                                          "END-ISO-10303-21;\n")
    (tmp_path / "notstep.step").write_text("solid nothing\n")
    with zipfile.ZipFile(tmp_path / "none.zip", "w") as z:
        z.writestr("drawing.pdf", "%PDF-1.4")
    with zipfile.ZipFile(tmp_path / "notes.zip", "w") as z:
        z.writestr("notes.txt", "no part here")
    with zipfile.ZipFile(tmp_path / "two.zip", "w") as z:
        z.write(DATA / "plate_in.stl", "a.stl")
        z.write(DATA / "plate_in.stl", "b.stl")
    trimesh.PointCloud(np.random.default_rng(0).random((500, 3)) * 100).export(tmp_path / "cloud.ply")
    cases = {"broken.step": ("", "OpenCASCADE"), "notstep.step": ("", "not a STEP file"),
             "none.zip": ("", "holds no part"), "two.zip": ("", "holds 2 parts"),
             "notes.zip": ("", "notes.txt in the zip: no points"),
             "cloud.ply": ("stable", "point cloud")}
    for name, (approach, words) in cases.items():
        extra = ["--approach", approach] if approach else []
        r = cli("predict", tmp_path / name, "-m", "permeability", *extra)
        lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
        assert r.returncode == 2, (name, r.stderr)
        assert len(lines) == 1 and words in lines[0] and name in lines[0], (name, r.stderr)


def test_stable_on_an_open_mesh_uses_the_convex_hull_and_says_so():
    box = trimesh.creation.box((100, 60, 10))
    open_box = geometry.Geometry(np.asarray(box.vertices, float), np.asarray(box.faces)[:-2])  # no bottom
    notes: list[str] = []
    found = poses.resting_poses(open_box, notes)
    assert "convex hull" in notes[0]
    assert found[0].probability == pytest.approx(found[1].probability, abs=1e-6)
    assert {abs(found[0].approach[2]), abs(found[1].approach[2])} == {1.0}


def test_a_real_cad_export_reads_in_its_declared_unit_with_its_named_bodies(cli):
    """A third-party STEP (Onshape, via CadQuery's tests): metres as a conversion-based unit, two named solids."""
    r = cli("info", DATA / "red_cube_blue_cylinder.step", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["units"] == {"unit": "m", "source": "file"}
    assert info["extent_mm"] == pytest.approx([25, 10, 10], abs=0.1)
    assert sorted(b["name"] for b in info["bodies"]) == ["blue_cylinder", "red_cube"]
    assert all(b["extent_mm"] == pytest.approx([10, 10, 10], abs=0.1) for b in info["bodies"])
    assert info["poses"][0]["probability"] > 0.2 and r.stdout.lstrip().startswith("{")  # no kernel chatter


# --- a pose survey shares what no pose changes ------------------------------------------------------------------

@pytest.mark.filterwarnings("ignore::workbench.geometry.PoseWarning")  # two touching boxes: not one closed solid
def test_a_pose_survey_answers_each_pose_as_predicting_it_alone_and_reads_the_training_set_once(monkeypatch,
                                                                                                 tmp_path):
    """`predict --poses` on an L bracket (five resting poses of 2 % or more): each row is what `--approach
    stable:N` answers for that pose on its own, while the training set (and the gripper's fit key) is read once
    for the whole survey, not once per method and pose."""
    from test_calibrate import synthetic_training
    from workbench import training as training_mod
    from workbench.methods import Method

    class TopHeight(Method):  # needs training, answers from the pose's own grid
        name = "top-height"
        needs_training = True

        def fit(self, training, gripper, progress=None):
            return {"c": [o.c_combined for o in training]}

        def predict(self, grid, gripper, state, dp_bar=None):
            covered = grid.count_in_disc(gripper.diameter_mm)
            return self.answer(min(1.0, (covered[0] - covered[1]) / max(covered[0], 1) * max(state["c"])),
                               gripper, dp_bar, {"top_mm": float(np.nanmax(grid.height_mm))})

    reads = []
    synthetic = synthetic_training()
    monkeypatch.setattr(training_mod, "training_set", lambda g, *a, **k: reads.append(1) or synthetic)
    base = trimesh.creation.box((120, 80, 6))
    rib = trimesh.creation.box((120, 6, 30))
    rib.apply_translation((0, 37, 18))
    part = tmp_path / "bracket.stl"
    trimesh.util.concatenate([base, rib]).export(part)
    g = gripper.get("default")
    methods = [TopHeight(), assess.instantiate(["acs"])[0], assess.instantiate(["permeability"])[0]]

    survey = assess.assess_poses(part, g, methods)
    assert len(survey["poses"]) == 5 and len(reads) == 1

    def without_seconds(preds):
        return {k: {kk: vv for kk, vv in v.items() if kk != "seconds"} for k, v in preds.items()}

    for n, row in enumerate(survey["poses"], 1):
        alone = assess.assess(geometry.load(part, approach=f"stable:{n}", check_pose=False), g, methods)
        assert row["pose"] == alone["pose"] and row["grid"] == alone["grid"]
        assert without_seconds(row["predictions"]) == without_seconds(
            {k: {kk: vv for kk, vv in v.to_dict().items() if kk != "method"} for k, v in alone["predictions"].items()})
    assert len(reads) == 1 + 5  # and each assessment on its own once


def test_the_kernels_glb_read_with_numpy_is_trimeshs_reading_and_anything_else_goes_to_trimesh():
    """STEP/IGES come back from OpenCASCADE as GLB; its plain layout (one triangle list per named, unplaced node)
    is read without trimesh, body for body and bit for bit as trimesh reads it; a node with a placement is left to
    trimesh."""
    import io

    from workbench import cadkernel, readers

    for name, kind in (("two_bodies.step", "step"), ("red_cube_blue_cylinder.step", "step"), ("plate_in.igs", "iges")):
        glb = cadkernel.tessellate(str(DATA / name), kind, readers.STEP_TOLERANCE_MM, readers.STEP_ANGLE_RAD, True)
        fast = readers._kernel_glb_meshes(glb)
        slow = readers._scene_meshes(trimesh.load(io.BytesIO(glb), file_type="glb", process=False, force="scene"))
        assert fast is not None and [n for n, _ in fast] == [n for n, _ in slow]
        for (_, a), (_, b) in zip(fast, slow):
            assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box((10, 10, 10)), node_name="placed",
                       transform=trimesh.transformations.translation_matrix((5, 0, 0)))
    assert readers._kernel_glb_meshes(scene.export(file_type="glb")) is None
