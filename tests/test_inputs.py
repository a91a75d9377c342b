"""Reading geometry: every format, units, and every bad-input case through the real CLI (exit 2, one line)."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from workbench import geometry
from workbench.errors import GeometryError


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    box = trimesh.creation.box((80, 80, 10))
    box.export(d / "box.stl")  # binary
    (d / "box_ascii.stl").write_text(trimesh.exchange.stl.export_stl_ascii(box))
    box.export(d / "box.obj")
    box.export(d / "box.ply")
    box.export(d / "box.off")
    x, y = np.meshgrid(np.arange(-40, 40, 0.5), np.arange(-40, 40, 0.5))
    pts = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 5.0)])
    trimesh.PointCloud(pts).export(d / "cloud.ply")
    np.savetxt(d / "cloud.xyz", pts, fmt="%.3f")
    np.savetxt(d / "cloud.csv", pts, fmt="%.3f", delimiter=",", header="x,y,z", comments="")
    with open(d / "cloud.pcd", "w") as fh:
        fh.write("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n")
        fh.write(f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA ascii\n")
        np.savetxt(fh, pts, fmt="%.3f")
    # bad inputs
    (d / "empty.stl").write_bytes(b"")
    (d / "random.stl").write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    (d / "random.ply").write_bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    (d / "random.obj").write_bytes(np.random.default_rng(2).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    nan = box.copy()
    (d / "nan.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (d / "inf.xyz").write_text("0 0 0\n1 inf 0\n0 1 0\n")
    (d / "nofaces.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (d / "zeroarea.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    stl_zero = b"\0" * 80 + struct.pack("<I", 0)
    (d / "nofaces.stl").write_bytes(stl_zero)
    trimesh.creation.box((0.08, 0.08, 0.01)).export(d / "metres.stl")
    return d


@pytest.mark.parametrize("name,is_mesh", [("box.stl", True), ("box_ascii.stl", True), ("box.obj", True),
                                          ("box.ply", True), ("box.off", True), ("cloud.ply", False),
                                          ("cloud.xyz", False), ("cloud.csv", False), ("cloud.pcd", False)])
def test_every_format_reads_in_mm(files, name, is_mesh):
    g = geometry.load(files / name)
    assert g.is_mesh == is_mesh
    assert g.extent_mm[0] == pytest.approx(80, abs=0.6)
    assert len(g.content_hash) == 64


def test_units_convert_and_tiny_parts_warn(files):
    with pytest.warns(geometry.UnitsWarning):
        geometry.load(files / "metres.stl")
    g = geometry.load(files / "metres.stl", units="m")
    assert g.extent_mm[0] == pytest.approx(80)
    assert geometry.load(files / "box.stl", units="in").extent_mm[0] == pytest.approx(80 * 25.4)
    assert geometry.load(files / "box.stl", units="cm").extent_mm[0] == pytest.approx(800)


def test_the_same_file_in_other_units_is_another_part_to_the_caches(files, cli, tmp_path):
    """The grid cache keys on the content hash: read in metres after mm (or the reverse), the part must not get
    the other reading's cached grid (an 80 mm square in metres covers most of the 95 mm porous area; read as mm it
    is a speck)."""
    env = {"WORKBENCH_HOME": str(tmp_path / "home")}

    def open_fraction(*units):
        r = cli("predict", files / "metres.stl", "-m", "permeability", "--json", *units, env=env)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)[0]["grid"]["s_a_permeability_porous"]

    assert open_fraction() == pytest.approx(1.0, abs=0.01)       # mm first: nearly all open
    assert open_fraction("--units", "m") < 0.2
    assert open_fraction() == pytest.approx(1.0, abs=0.01)
    mm, m = geometry.load(files / "box.stl"), geometry.load(files / "box.stl", units="m")
    assert mm.content_hash == geometry.file_hash(files / "box.stl") and m.content_hash != mm.content_hash


BAD = {
    "missing.stl": "does not exist",
    "empty.stl": "empty",
    "random.stl": "STL",
    "random.ply": "PLY",
    "random.obj": "",
    "nan.obj": "NaN",
    "inf.xyz": "NaN or infinite",
    "nofaces.obj": "no faces",
    "nofaces.stl": "no faces",
    "zeroarea.obj": "zero surface area",
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_library_error(files, name):
    with pytest.raises(GeometryError) as exc:
        geometry.load(files / name)
    assert name in str(exc.value)


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_through_cli_is_one_line_exit_2(files, cli, name):
    r = cli("predict", files / name, "--method", "permeability")
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert name in lines[0] and BAD[name] in lines[0]
    assert "Traceback" not in r.stderr


def test_predict_json_shape(files, cli):
    r = cli("predict", files / "box.stl", "--method", "permeability", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert isinstance(out, list) and len(out) == 1
    res = out[0]
    assert res["file"].endswith("box.stl") and res["gripper"] == "default"
    assert set(res["grid"]) >= {"d_grid_mm", "n_total", "n_perm", "s_a_permeability", "s_a_permeability_porous"}
    p = res["predictions"]["permeability"]
    assert set(p) >= {"c_combined", "force_n", "dp_bar", "graspable", "details"}
    # an 80 mm square leaves the 150 mm disc mostly open and covers only part of the 95 mm porous area
    assert res["grid"]["s_a_permeability"] == pytest.approx(1 - 81 * 81 / (np.pi * 75**2), abs=0.01)
    assert p["graspable"] is False
    assert isinstance(res["seconds"], float)


def test_predict_many_files_reports_bad_ones_and_goes_on(files, cli):
    r = cli("predict", files / "box.stl", files / "empty.stl", "--method", "permeability", "--json")
    assert r.returncode == 2
    out = json.loads(r.stdout)
    assert "predictions" in out[0] and "error" in out[1]


def test_bad_dp_and_unknown_names(files, cli):
    r = cli("predict", files / "box.stl", "--dp", "0.9")
    assert r.returncode == 2 and "outside" in r.stderr
    r = cli("predict", files / "box.stl", "--gripper", "nope")
    assert r.returncode == 2 and "unknown gripper" in r.stderr
    r = cli("predict", files / "box.stl", "--method", "nope")
    assert r.returncode == 2 and "unknown method" in r.stderr


def test_grid_png(files, cli, tmp_path):
    out = tmp_path / "g.png"
    r = cli("grid", files / "box.stl", "--png", out, "--json")
    assert r.returncode == 0, r.stderr
    from PIL import Image

    img = Image.open(out)
    assert img.width > 100
    assert json.loads(r.stdout)["s_a_permeability"] > 0.5


def test_cli_mistakes_are_one_line_errors_not_tracebacks_or_a_screen(cli, files, tmp_path):
    r = cli("nosuchcmd")  # a mistyped command is not a part to open in the TUI
    assert r.returncode == 2 and "No such command 'nosuchcmd'" in r.stderr
    r = cli(files / "box.stl")  # a part, but no terminal to show the TUI on (the tests have no tty)
    assert r.returncode == 2 and "needs a terminal" in r.stderr and "workbench predict" in r.stderr
    r = cli(files / "box.stl", "--units", "in")  # `workbench FILE` takes the units as `predict` does
    assert r.returncode == 2 and "needs a terminal" in r.stderr
    r = cli("grid", files / "box.stl", "--png", tmp_path / "no" / "such" / "dir" / "x.png")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    missing = tmp_path / "no" / "such" / "dir" / "x.png"
    assert r.stderr.strip().splitlines() == [f"workbench: error: No such file or directory: {missing}"]
    r = cli("grid", files / "box.stl", "--z-stat", "2")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--z-stat" in r.stderr


def test_a_stereo_cloud_with_nan_points_loads_without_them(tmp_path):
    x, y = np.meshgrid(np.arange(-40, 40, 0.5), np.arange(-40, 40, 0.5))
    pts = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 5.0)])
    pts[::7] = np.nan  # pixels without depth
    np.savetxt(tmp_path / "stereo.xyz", pts, fmt="%.3f")
    with pytest.warns(geometry.InputWarning, match="left out"):
        g = geometry.load(tmp_path / "stereo.xyz")
    assert len(g.vertices) == int(np.isfinite(pts).all(axis=1).sum()) and np.isfinite(g.vertices).all()


def test_predict_on_a_folder_without_parts_says_so(cli, tmp_path):
    (tmp_path / "notes.txt.md").write_text("not a part")
    r = cli("predict", tmp_path, "--json")
    assert r.returncode == 2 and "no parts in" in r.stderr and ".stl" in r.stderr


def test_a_warning_is_on_stderr_and_in_the_json_for_one_file_as_for_a_batch(cli, files, tmp_path):
    r = cli("predict", files / "metres.stl", "-m", "permeability", "--json",
            env={"WORKBENCH_HOME": str(tmp_path / "home")})
    assert r.returncode == 0 and "probably in metres" in r.stderr
    assert any("probably in metres" in w for w in json.loads(r.stdout)[0]["warnings"])


def test_jobs_must_be_at_least_one(cli, files):
    for cmd in ("predict", "place"):
        r = cli(cmd, files / "box.stl", "--jobs", "0")
        assert r.returncode == 2 and "--jobs" in r.stderr
