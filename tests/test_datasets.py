"""Manifests, building the shipped datasets, import/export, training sets, the dataset commands."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from workbench import datasets
from workbench.errors import WorkbenchError
from workbench.plugins import get_manager
from workbench.store import Store

# Appendix A of Wacker et al., Machines 2024, 12, 57, exactly as printed.
APPENDIX_A = {
    "Flat surface": 0.398, "Small flat surface 100 mm": 0.283, "Small flat surface 70 mm": 0.083,
    "Tetrahedron convex 90°": 0.008, "Tetrahedron concave 90°": 0.057,
    "Corrugated surface 30 mm": 0.028, "Structured beads 30 mm/ 0%": 0.226, "Structured beads 30 mm/ 20%": 0.341,
    "Edged corrugated surface 30 mm": 0.018, "Corrugated surface 10 mm": 0.035,
    "Structured beads 10 mm/ 0%": 0.341, "Structured beads 10 mm/ 20%": 0.355,
    "Edged corrugated surface 10 mm": 0.123,
    "Cylinder 200 mm convex": 0.309, "Cylinder 200 mm concave": 0.201, "Cylinder 150 mm convex": 0.277,
    "Cylinder 150 mm concave": 0.062, "Cylinder 100 mm convex": 0.253, "Cylinder 100 mm concave": 0.01,
    "Edge 120° convex": 0.242, "Edge 120° concave": 0.163, "Edge 90° convex": 0.184, "Edge 90° concave": 0.037,
    "Edge 60° convex": 0.069, "Edge 60° concave": 0.01,
    "Orb 200 mm convex": 0.207, "Orb 200 mm concave": 0.25, "Orb 150 mm convex": 0.177,
    "Orb 150 mm concave": 0.253, "Orb 100 mm convex": 0.076, "Orb 100 mm concave": 0.315,
}


def test_paper_manifest_has_the_31_objects_of_appendix_a():
    man = datasets.load_manifest("paper-training")
    assert man["name"] == "paper-training" and man["gripper"] == "default"
    got = {o["name"]: o["c_combined"] for o in man["objects"]}
    assert len(man["objects"]) == 31
    assert got == APPENDIX_A
    registered = get_manager().shapes()
    for o in man["objects"]:
        assert o["split"] == "training" and o["category"]
        assert o["shape"] in registered
        assert len(o["assumptions"]) > 20, f"{o['name']}: every dimension choice is written down"
        assert o["params"]["pedestal_height_mm"] > 0  # training objects stand on pedestals


def test_validation_manifest_has_the_families_and_no_values():
    man = datasets.load_manifest("validation")
    objs = man["objects"]
    assert all(o["c_combined"] is None and o["split"] == "validation" for o in objs)
    assert all(o["params"].get("pedestal_height_mm", 0) == 0 for o in objs)  # no pedestals in validation
    registered = get_manager().shapes()
    assert all(o["shape"] in registered for o in objs)
    by_shape = {}
    for o in objs:
        by_shape.setdefault(o["shape"], []).append(o["params"])
    assert {p["region"] for p in by_shape["perforated_plate"]} == {"under", "outside"}
    assert sorted(p["side_mm"] for p in by_shape["cuboid"]) == [60.0, 80.0, 100.0, 120.0]
    assert {(p["form"], p["angle_deg"]) for p in by_shape["cone"]} >= {("convex", 90.0), ("convex", 120.0),
                                                                       ("concave", 100.0)}
    assert {(p["form"], p["angle_deg"]) for p in by_shape["pyramid"]} >= {("convex", 90.0), ("convex", 120.0)}
    assert all(p["radius_mm"] > 0 for p in by_shape["step"]) and len(by_shape["step"]) == 2
    assert len(by_shape["egg_crate"]) >= 1
    assert sorted(p["diameter_mm"] for p in by_shape["cylinder"]) == [90.0, 120.0]


@pytest.fixture(scope="session")
def paper_built():
    """paper-training in the session workspace (shared, read-only for every test)."""
    with Store() as st:
        info = datasets.build_dataset("paper-training", st)
        return info, st.list_objects("paper-training")


def test_build_registers_geometry_and_values(paper_built):
    import trimesh

    info, objects = paper_built
    assert info["objects"] == 31 and info["gripper"] == "default"
    with Store() as st:
        res = {r.object: r for r in st.results(gripper="default", dataset="paper-training")}
    assert {k: v.c_combined for k, v in res.items()} == APPENDIX_A
    assert all(r.source == "paper" for r in res.values())
    for o in objects:
        path = Path(o.geometry)
        assert path.is_file() and path.suffix == ".stl"
        mesh = trimesh.load(path, force="mesh")
        assert mesh.is_watertight, o["name"]


def test_build_is_idempotent(paper_built):
    with Store() as st:
        before = [(o.name, o.geometry_hash) for o in st.list_objects("paper-training")]
        again = datasets.build_dataset("paper-training", st)
        assert again["built"] == 0 and again["unchanged"] == 31
        assert [(o.name, o.geometry_hash) for o in st.list_objects("paper-training")] == before


def test_training_set_from_the_store(paper_built):
    from workbench import gripper, training

    ts = training.training_set(gripper.get("default"))
    assert set(ts.names) >= set(APPENDIX_A)
    flat = next(o for o in ts if o.name == "Flat surface")
    assert flat.c_combined == 0.398 and flat.category == "flat"
    assert flat.load_geometry().content_hash == flat.geometry_hash
    assert training.training_set(gripper.get("default"), "paper-training").fingerprint() == \
        training.training_set(gripper.get("default"), "paper-training").fingerprint()


def test_first_use_builds_the_shipped_dataset(fresh_home, monkeypatch, tmp_path):
    # a stand-in shipped folder with a two-object paper-training, so the mechanism is tested quickly
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    (shipped / "paper-training.toml").write_text(textwrap.dedent("""
        name = "paper-training"
        gripper = "default"
        [[objects]]
        name = "Flat surface"
        category = "flat"
        c_combined = 0.398
        shape = "plate"
        [[objects]]
        name = "Small flat surface 70 mm"
        category = "flat"
        c_combined = 0.083
        shape = "disc"
        params = { diameter_mm = 70.0 }
    """))
    monkeypatch.setattr(datasets, "SHIPPED_DIR", shipped)
    from workbench import gripper, training

    assert datasets.first_use_needed()
    with pytest.raises(WorkbenchError, match="not built yet"):  # work done ahead of need never builds unseen
        datasets.training_set(gripper.get("default"), build=False)
    with Store() as st:
        assert st.list_datasets() == []
    calls = []
    ts = training.training_set(gripper.get("default"), progress=lambda d, t, m: calls.append((d, t)))
    assert sorted(ts.names) == ["Flat surface", "Small flat surface 70 mm"]
    assert calls[-1] == (2, 2)
    with Store() as st:
        assert [d.name for d in st.list_datasets()] == ["paper-training"]
    assert not datasets.first_use_needed()
    assert datasets.training_set(gripper.get("default"), build=False).names == ts.names


def test_recipe_change_rebuilds_only_that_object(fresh_home, monkeypatch, tmp_path):
    d = fresh_home / "datasets"
    d.mkdir()
    text = textwrap.dedent("""
        name = "mine"
        [[objects]]
        name = "a"
        shape = "cuboid"
        params = { side_mm = 40.0 }
        [[objects]]
        name = "b"
        shape = "cuboid"
        params = { side_mm = 50.0 }
    """)
    (d / "mine.toml").write_text(text)
    assert datasets.build_dataset("mine")["built"] == 2
    (d / "mine.toml").write_text(text.replace("50.0", "55.0"))
    out = datasets.build_dataset("mine")
    assert (out["built"], out["unchanged"]) == (1, 1)


def test_a_plugin_adds_a_shape_family(fresh_home):
    import trimesh

    from workbench.hookspecs import hookimpl

    class WedgePlugin:
        @hookimpl
        def workbench_register_shapes(self, register):
            register("wedge", lambda width_mm=50.0: trimesh.creation.box((width_mm, width_mm, 5.0)))

    pm = get_manager()
    plugin = WedgePlugin()
    pm.register(plugin, name="test-wedge")
    try:
        (fresh_home / "datasets").mkdir()
        (fresh_home / "datasets" / "wedges.toml").write_text(
            'name = "wedges"\n[[objects]]\nname = "w"\nshape = "wedge"\nparams = { width_mm = 30.0 }\n')
        datasets.build_dataset("wedges")
        with Store() as st:
            assert st.get_object("w", "wedges").recipe == {"shape": "wedge", "params": {"width_mm": 30.0}}
    finally:
        pm.unregister(plugin)


def test_manifest_errors():
    with pytest.raises(WorkbenchError, match="no manifest"):
        datasets.load_manifest("no-such-dataset")
    with pytest.raises(WorkbenchError, match="unknown shape generator 'blob'"):
        datasets.generate("blob", {})


@pytest.fixture
def lab_dir(tmp_path, shapes_dir):
    d = tmp_path / "lab"
    d.mkdir()
    for f in ("plate.stl", "square60.stl"):
        (d / f).write_bytes((shapes_dir / f).read_bytes())
    (d / "broken.stl").write_bytes(b"\x00" * 10)
    (d / "readme.md").write_text("not a geometry")
    (d / "cloud.xyz").write_text("".join(f"{x} {y} 3.0\n" for x in range(0, 50, 5) for y in range(0, 50, 5)))
    (d / "results.csv").write_text("object,gripper,dp_bar,force_n,c_combined,operator\n"
                                   "plate,default,0.21,140,,erin\nplate,default,0.42,280,,erin\n"
                                   "square60,default,,,0.05,\n")
    return d


def test_import_dir(fresh_home, lab_dir, cli):
    r = cli("dataset", "import", lab_dir, "--json", env={"WORKBENCH_HOME": str(fresh_home)})
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["dataset"] == "lab" and sorted(out["imported"]) == ["cloud", "plate", "square60"]
    skipped = {Path(s["file"]).name: s["error"] for s in out["skipped"]}
    assert set(skipped) == {"broken.stl", "readme.md"} and "unsupported" in skipped["readme.md"]
    with Store() as st:
        splits = {o.name: o.split for o in st.list_objects("lab")}
        assert splits == {"plate": "training", "square60": "training", "cloud": "unlabelled"}
        res = {r.object: r for r in st.results(dataset="lab")}
        assert res["plate"].n_attempts == 2 and res["square60"].c_combined == 0.05
        assert st.attempts("plate")[0].operator == "erin"
        assert st.get_object("cloud").geometry.endswith(".xyz")


def test_import_with_a_bad_results_row_stores_no_result(fresh_home, lab_dir):
    (lab_dir / "results.csv").write_text("object,dp_bar,force_n\nplate,0.2,100\nplate,0.2,-1\n")
    with pytest.raises(WorkbenchError, match="row 3"):
        datasets.import_dir(lab_dir)
    with Store() as st:
        assert st.results() == []


def test_export_and_import_round_trip(fresh_home, lab_dir, tmp_path):
    datasets.import_dir(lab_dir)
    with Store() as st:
        st.add_object("lab", "odd/name 20%", lab_dir / "plate.stl", category="flat", split="validation")
        st.set_c_combined("odd/name 20%", "default", 0.3, source="handbook")
    out = datasets.export_dataset("lab", tmp_path / "export")
    assert all(Path(o["geometry"]).is_file() and Path(o["geometry"]).parent == tmp_path / "export"
               for o in out["objects"])
    back = datasets.import_dir(tmp_path / "export", name="lab2")
    assert back["skipped"] == []
    with Store() as st:
        def view(ds):
            objs = {o.name: (o.category, o.split, o.geometry_hash) for o in st.list_objects(ds)}
            res = {(r.object, r.gripper): (r.c_combined, r.n_attempts, r.source)
                   for r in st.results(dataset=ds)}
            return objs, res

        assert view("lab2") == view("lab")
        ops = [(a.dp_bar, a.force_n, a.operator, a.timestamp) for a in st.attempts("plate", dataset="lab")]
        assert [(a.dp_bar, a.force_n, a.operator, a.timestamp)
                for a in st.attempts("plate", dataset="lab2")] == ops


def test_dataset_commands(cli, paper_built, tmp_path):
    r = cli("dataset", "show", "paper-training", "--json")
    assert r.returncode == 0, r.stderr
    objs = json.loads(r.stdout)["objects"]
    assert {o["name"]: o["c_combined"] for o in objs} == APPENDIX_A
    assert all(o["split"] == "training" and o["category"] for o in objs)
    r = cli("dataset", "list", "--json")
    rows = {d["name"]: d for d in json.loads(r.stdout)}
    assert rows["paper-training"]["built"] and rows["paper-training"]["n_objects"] == 31
    assert "validation" in rows
    r = cli("dataset", "export", "paper-training", "--out", tmp_path / "out", "--json")
    assert r.returncode == 0, r.stderr
    exported = json.loads(r.stdout)["objects"]
    assert len(exported) == 31 and all(Path(o["geometry"]).is_file() for o in exported)
    assert (tmp_path / "out" / "results.csv").is_file() and (tmp_path / "out" / "objects.csv").is_file()
    r = cli("dataset", "show", "nope")
    assert r.returncode == 2 and "unknown dataset 'nope'" in r.stderr


def test_import_is_all_or_nothing(fresh_home, shapes_dir, tmp_path, cli):
    d = tmp_path / "f"
    d.mkdir()
    (d / "sphA.stl").write_bytes((shapes_dir / "square60.stl").read_bytes())
    (d / "results.csv").write_text("object,c_combined\nsphA,0.2\nghost,0.2\n")
    r = cli("dataset", "import", d, env={"WORKBENCH_HOME": str(fresh_home)})
    assert r.returncode == 2 and "row 3: unknown object 'ghost'" in r.stderr
    with Store() as st:
        assert st.list_datasets() == [] and st.list_objects() == []
    geometry = fresh_home / "geometry"
    assert not geometry.exists() or not [p for p in geometry.rglob("*") if p.is_file()]  # no orphan file


def test_round_trip_import_keeps_one_copy_per_geometry(fresh_home, lab_dir, tmp_path, cli):
    from workbench import gripper, training

    env = {"WORKBENCH_HOME": str(fresh_home)}
    assert cli("dataset", "import", lab_dir, env=env).returncode == 0
    assert cli("dataset", "export", "lab", "--out", tmp_path / "exp1", env=env).returncode == 0
    r = cli("dataset", "import", tmp_path / "exp1", "--name", "rt", env=env)
    assert r.returncode == 0, r.stderr
    ts = training.training_set(gripper.get("default"))
    assert sorted(ts.names) == ["plate", "square60"]  # once each, the first registered copy
    assert len({o.geometry_hash for o in ts}) == len(ts)
    assert sorted(training.training_set(gripper.get("default"), "rt").names) == ["plate", "square60"]
    assert "rt/plate has the same geometry as lab/plate" in r.stderr


def test_export_refuses_a_folder_that_is_not_empty(fresh_home, lab_dir, tmp_path, cli):
    env = {"WORKBENCH_HOME": str(fresh_home)}
    assert cli("dataset", "import", lab_dir, env=env).returncode == 0
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    r = cli("dataset", "export", "lab", "--out", out, env=env)
    assert r.returncode == 2 and "not empty" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    (out / "notes.txt").unlink()
    assert cli("dataset", "export", "lab", "--out", out, env=env).returncode == 0  # an empty folder is fine
    (out / "stale.stl").write_bytes(b"x")  # a file of someone else's ...
    with open(out / "objects.csv", "a") as fh:  # ... planted in the export's objects.csv: never deleted by it
        fh.write("stale.stl,stale,,,\n")
    with Store() as st:
        st.delete_object("square60", "lab")
    r = cli("dataset", "export", "lab", "--out", out, "--force", env=env)
    assert r.returncode == 0, r.stderr
    # the earlier export's own files (its marker lists them) are replaced, square60's is gone, the planted one stays
    assert sorted(p.name for p in out.iterdir()) == [".workbench-export", "cloud.xyz", "dataset.json", "objects.csv",
                                                      "plate.stl", "results.csv", "stale.stl"]
