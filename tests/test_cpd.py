"""The CPD similarity method (paper 3.2, Eq. 7) on small, coarse grids: a 40 mm gripper disc."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from workbench import cache
from workbench.geometry import Geometry
from workbench.grid import GridParams
from workbench.gripper import Gripper
from workbench.methods import TrainingObject, TrainingSet

from workbench_cpd import CPD
from workbench_cpd.clouds import CloudParams, make_cloud, rotation_z, symmetry_steps, voxel_downsample
from workbench_cpd.registration import CPDParams, nn_rms, register_pair, register_reference
from workbench_cpd.pairs import Engine, PairCache, similarity

SIZE_MM = 60.0  # side of the test parts
DISC_MM = 40.0  # the test gripper's diameter
SMALL = dict(coarse_mm=3.0, refine_mm=2.0, screen_mm=5.0)  # the 40 mm disc: ~100 points at 3 mm


def gripper() -> Gripper:
    return Gripper(name="small", diameter_mm=DISC_MM, porous_diameter_mm=25.0)


def heightfield(f, n: int = 61) -> Geometry:
    """A mesh of the surface z = 5 + f(x, y) over a SIZE_MM square (the builders only see what faces +z)."""
    x = np.linspace(-SIZE_MM / 2, SIZE_MM / 2, n)
    X, Y = np.meshgrid(x, x)
    v = np.column_stack([X.ravel(), Y.ravel(), 5.0 + f(X, Y).ravel()])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return Geometry(v, faces)


def rotated(geom: Geometry, angle_deg: float) -> Geometry:
    return Geometry(geom.vertices @ rotation_z(angle_deg), geom.faces.copy())


# shape families of the paper's training set, at test size
SHAPES = {
    "plate": (lambda X, Y: 0 * X),
    "edge_vex_90": (lambda X, Y: np.clip(20 - np.abs(X), 0, 20)),
    "edge_vex_120": (lambda X, Y: np.clip(20 - np.abs(X) / math.tan(math.radians(60)), 0, 20)),
    "edge_cave_90": (lambda X, Y: np.clip(np.abs(X), 0, 20)),
    "cyl_vex_40": (lambda X, Y: np.sqrt(np.clip(400 - X**2, 0, None))),
    "cyl_vex_60": (lambda X, Y: np.sqrt(np.clip(900 - X**2, 0, None))),
    "cyl_cave_40": (lambda X, Y: 20 - np.sqrt(np.clip(400 - X**2, 0, None))),
    "cone_vex": (lambda X, Y: np.clip(20 - np.hypot(X, Y), 0, 20)),
    "cone_cave": (lambda X, Y: np.clip(np.hypot(X, Y), 0, 20)),
    "corrugated": (lambda X, Y: 3 * (1 + np.sin(2 * np.pi * X / 10))),
    "steps": (lambda X, Y: 4 * np.floor(X / 8)),
    "pyramid": (lambda X, Y: np.clip(20 - np.maximum(np.abs(X), np.abs(Y)), 0, 20)),
    "ramp_bump": (lambda X, Y: 0.2 * X + 6 * np.exp(-((X - 8) ** 2 + (Y + 6) ** 2) / 30)),  # no symmetry
}
C_VALUES = dict(zip(SHAPES, np.linspace(0.05, 0.37, len(SHAPES))))


def obj(name: str, geom: Geometry, c: float | None = None) -> TrainingObject:
    return TrainingObject(name, name.split("_")[0], C_VALUES.get(name, 0.2) if c is None else c,
                          cache.geometry_hash(geom), load_geometry=lambda: geom)


@pytest.fixture(scope="module")
def geoms():
    return {k: heightfield(f) for k, f in SHAPES.items()}


@pytest.fixture(scope="module")
def training(geoms):
    return TrainingSet([obj(k, g) for k, g in geoms.items()], "test-shapes")


def method(**kw) -> CPD:
    return CPD(**{**SMALL, **kw})


def cloud_of(geom, m: CPD | None = None, key=None):
    m = m or method()
    return make_cloud(cache.grid_for(geom, m.grid_params()), m.cloud_params(gripper()), key=key)


# ---------------------------------------------------------------------------------------------------------------
def test_similarity_is_one_for_zero_residual_and_decreases():
    s = similarity([0.0, 1.0, 5.0, math.inf], 5.0)
    assert s[0] == 1.0 and s[3] == 0.0
    assert s[0] > s[1] > s[2] > s[3]
    assert s[2] == pytest.approx(math.exp(-1))


def test_voxel_downsample_means_columns():
    pts = np.array([[0.1, 0.1, 1.0], [0.2, -0.2, 3.0], [5.0, 0.0, 7.0]])
    out = voxel_downsample(pts, 1.0)
    assert len(out) == 2
    assert sorted(out[:, 2].tolist()) == [2.0, 7.0]


def test_symmetry_of_known_shapes(geoms):
    m = method()
    expect = {"plate": 1, "cone_vex": 1, "edge_vex_90": 6, "cyl_vex_40": 6, "pyramid": 3, "ramp_bump": 12}
    for name, steps in expect.items():
        c = cloud_of(geoms[name], m)
        assert symmetry_steps(c.points_mm, 1.0, 12, 0.5) == steps, name


def test_identical_grids_give_similarity_one(geoms):
    """Two distinct objects with identical clouds register onto each other exactly: similarity 1 (computed, not
    short-cut by the key)."""
    for name in ("ramp_bump", "edge_vex_90", "steps"):
        a = cloud_of(geoms[name], key="a")
        b = cloud_of(geoms[name], key="b")
        r = register_pair(a, b, method().cpd_params())
        assert r.rms_mm < 0.02, name
        assert similarity(r.rms_mm, 5.0) > 0.996


def test_identical_part_is_its_own_top_neighbour(training, geoms):
    m = method()
    g = gripper()
    state = m.fit(training, g)
    for name in ("ramp_bump", "cone_cave", "corrugated"):
        pred = m.predict(cache.grid_for(geoms[name], m.grid_params()), g, state)
        top = pred.details["neighbours"][0]
        assert top["object"] == name and top["similarity"] == 1.0
        assert top["weight"] == max(n["weight"] for n in pred.details["neighbours"])


def test_rotated_copy_finds_its_original_first(training, geoms):
    """A part turned by an angle that is no multiple of the 30 degree start rotations still finds itself."""
    m = method()
    g = gripper()
    state = m.fit(training, g)
    for name, angle in (("ramp_bump", 40.0), ("edge_vex_120", 77.0), ("steps", 200.0)):
        geom = rotated(geoms[name], angle)
        pred = m.predict(cache.grid_for(geom, m.grid_params()), g, state)
        top = pred.details["neighbours"][0]
        assert top["object"] == name, (name, pred.details["neighbours"])
        assert top["similarity"] > 0.85


def test_weights_sum_to_one_and_give_eq7(training, geoms):
    m = method(k=5)
    g = gripper()
    state = m.fit(training.without("cyl_vex_60"), g)
    pred = m.predict(cache.grid_for(geoms["cyl_vex_60"], m.grid_params()), g, state)
    nb = pred.details["neighbours"]
    assert len(nb) == 5 and "cyl_vex_60" not in [n["object"] for n in nb]
    w = np.array([n["weight"] for n in nb])
    s = np.array([n["similarity"] for n in nb])
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(w, s / s.sum())
    assert list(s) == sorted(s, reverse=True)
    assert pred.c_combined == pytest.approx(float(w @ [n["c_combined"] for n in nb]))  # Eq. 7
    assert min(n["c_combined"] for n in nb) <= pred.c_combined <= max(n["c_combined"] for n in nb)


def test_prediction_uses_measured_c_of_neighbours(geoms):
    """Two families with very different C: a query from one family is predicted near that family's C."""
    g = gripper()
    m = method(k=2)
    ts = TrainingSet([obj("plate", geoms["plate"], 0.35), obj("corrugated", geoms["corrugated"], 0.35),
                      obj("edge_vex_90", geoms["edge_vex_90"], 0.02), obj("cone_vex", geoms["cone_vex"], 0.02)])
    state = m.fit(ts, g)
    flat = heightfield(lambda X, Y: 0.5 * (1 + np.sin(2 * np.pi * X / 15)))
    peaky = heightfield(lambda X, Y: np.clip(19 - np.abs(X) * 1.1, 0, 20))
    assert m.predict(cache.grid_for(flat, m.grid_params()), g, state).c_combined > 0.3
    assert m.predict(cache.grid_for(peaky, m.grid_params()), g, state).c_combined < 0.07


def test_matrix_computes_only_the_new_row(geoms, fresh_home):
    names = ["plate", "edge_vex_90", "cyl_vex_40", "cone_vex"]
    g = gripper()
    m = method(length_mm=5.0)  # a fixed length: this fit registers no pairs
    ts = TrainingSet([obj(n, geoms[n]) for n in names])
    clouds = m.fit(ts, g)["clouds"]
    eng = m.engine(g)
    rms, stats = eng.matrix(clouds)
    assert stats["computed"] == 6 and stats["pairs"] == 6
    assert np.allclose(rms, rms.T) and np.all(np.diag(rms) == 0)
    assert np.all(rms[~np.eye(4, dtype=bool)] > 0)
    # a second time: everything from the disk cache (a new engine, as a new process would have)
    rms2, stats2 = m.engine(g).matrix(clouds)
    assert stats2["computed"] == 0 and np.array_equal(rms, rms2)
    # continuous retraining (paper 4.2): one object more registers only its own row
    ts5 = TrainingSet([*ts, obj("steps", geoms["steps"])])
    clouds5 = m.fit(ts5, g)["clouds"]
    eng5 = m.engine(g)
    rms5, stats5 = eng5.matrix(clouds5)
    assert stats5["computed"] == 4 and eng5.computed == 4
    assert np.array_equal(rms5[:4, :4], rms)
    # a prediction for a part already in the cache registers nothing new
    pred = m.predict(cache.grid_for(geoms["steps"], m.grid_params()), g, m.fit(ts, g))
    assert pred.details["registered"] == 0
    # other CPD settings are other cache entries
    assert method(outlier_weight=0.1).engine(g).settings != eng.settings


def test_fit_choosing_the_length_registers_only_the_new_row(geoms, fresh_home):
    """With length_mm="loo" fit needs the object-to-object residuals: the first fit registers them all, a fit with
    one object more only that object's row, a leave-one-out fit nothing."""
    g = gripper()
    m = method(k=2, length_mm="loo")
    names = ["plate", "edge_vex_90", "cyl_vex_40", "cone_vex"]
    ts = TrainingSet([obj(n, geoms[n]) for n in names])
    settings = m.engine(g).settings
    pc = PairCache()
    st = m.fit(ts, g)
    assert pc.count(settings) == 6
    assert st["length_mm"] in st["length_selection"]["loo_rmse_c"]
    m.fit(TrainingSet([*ts, obj("steps", geoms["steps"])]), g)
    assert pc.count(settings) == 10
    m.fit(ts.without("plate"), g)
    assert pc.count(settings) == 10


def test_cached_clouds_are_reused(geoms, fresh_home):
    g = gripper()
    m = method()
    calls = []
    geom = geoms["pyramid"]

    def load():
        calls.append(1)
        return geom

    o = TrainingObject("pyramid", "pyramid", 0.1, cache.geometry_hash(geom), load_geometry=load)
    a = m.fit(TrainingSet([o]), g)["clouds"][0]
    b = m.fit(TrainingSet([o]), g)["clouds"][0]
    assert len(calls) <= 1
    assert np.array_equal(a.points_mm, b.points_mm) and a.symmetry == b.symmetry == 3


def test_fast_search_agrees_with_slow_reference(training, geoms):
    """Item 3 on small grids: for 3 queries from different families (each held out of the pool), the fast top-5
    shares >= 4 of 5 objects with the slow reference (CPD at 2 mm from every start rotation, on the whole pool) and
    C differs by < 0.02. Six start rotations (60 degrees) for both keep the reference's registrations quick.
    The queries are the ones that catch a broken fast search (each reference pair costs ~0.35 s CPU: 8 queries
    took 68 pairs, these 33). A shortlist taking the farthest, the first or the last candidates fails each of them;
    fewer start rotations (the first only, or half of them) fail on the pyramid; one coarse rotation instead of two
    fails on the concave cylinder; the ramp has no symmetry to lean on. The other families tried (plate, 120°
    edge, cone, corrugated, steps) caught none of these breakages that the three do not."""
    g = gripper()
    m = method(k=5, candidates=6, n_rotations=6, length_mm=5.0)  # the search is compared, at one length
    cp = m.cloud_params(g)
    p = CPDParams(n_rotations=6)
    clouds = {o.name: make_cloud(o.grid(m.grid_params()), cp, key=o.geometry_hash) for o in training}
    c_of = {o.name: o.c_combined for o in training}
    known = ReferenceAnswers(p)

    def reference(a, b):  # the similarity is symmetric: each unordered pair once, in the canonical order
        return known.rms_mm(*Engine.canonical(clouds[a], clouds[b]))

    queries = ["cyl_cave_40", "pyramid", "ramp_bump"]
    for q in queries:
        pool = training.without(q)
        fast = m.predict(cache.grid_for(geoms[q], m.grid_params()), g, m.fit(pool, g)).details["neighbours"]
        ref = sorted(((float(similarity(reference(q, o.name), 5.0)), o.name) for o in pool), reverse=True)[:5]
        w = np.array([s for s, _ in ref])
        c_ref = float((w / w.sum()) @ [c_of[n] for _, n in ref])
        c_fast = float(sum(n["weight"] * n["c_combined"] for n in fast))
        shared = {n["object"] for n in fast} & {n for _, n in ref}
        assert len(shared) >= 4, (q, fast, ref)
        assert abs(c_fast - c_ref) < 0.02, (q, c_fast, c_ref)
    known.save_if_asked()


REFERENCE_FILE = Path(__file__).parent / "data" / "cpd_reference_rms.json"
REFRESH_ENV = "WORKBENCH_TEST_WRITE_REFERENCE"


class ReferenceAnswers:
    """The slow reference's RMS for a pair of clouds: from tests/data/cpd_reference_rms.json when that file has
    the answer for exactly these points, these parameters and this reference code and its libraries (a pair's key
    hashes all of them), else registered here (0.35 CPU s a pair, 33 pairs: 13 s of the suite). Any change to the
    clouds, the reference, numpy, scipy, pykdtree or rustcpd misses the file and computes live: the answers used are
    always the reference's own. `WORKBENCH_TEST_WRITE_REFERENCE=1` writes the file from the answers computed."""

    def __init__(self, params: CPDParams):
        self.params = params
        self.code = _reference_code()
        self.stored = json.loads(REFERENCE_FILE.read_text()) if REFERENCE_FILE.exists() else {}
        self.used: dict[str, float] = {}

    def key(self, a, b) -> str:
        import hashlib

        h = hashlib.sha256(f"{self.code}|{self.params!r}".encode())
        for cloud in (a, b):
            for arr in (cloud.points_mm, cloud.coarse_mm, cloud.refine_mm, cloud.screen_mm):
                h.update(np.ascontiguousarray(arr, np.float64).tobytes())
            h.update(repr(cloud.symmetry).encode())
        return h.hexdigest()[:32]

    def rms_mm(self, a, b) -> float:
        k = self.key(a, b)
        if k not in self.used:
            stored = self.stored.get(k)
            self.used[k] = float.fromhex(stored) if stored else register_reference(a, b, self.params).rms_mm
        return self.used[k]

    def save_if_asked(self) -> None:
        if os.environ.get(REFRESH_ENV):
            REFERENCE_FILE.write_text(json.dumps({k: v.hex() for k, v in sorted(self.used.items())}, indent=0) + "\n")


def _reference_code() -> str:
    """The reference registration's code (its module and the clouds') and the libraries it computes with."""
    import hashlib
    import importlib.metadata
    import inspect

    from workbench_cpd import clouds, registration

    h = hashlib.sha256()
    for module in (registration, clouds):
        h.update(inspect.getsource(module).encode())
    for dist in ("numpy", "scipy", "pykdtree", "rustcpd"):
        h.update(f"{dist}={importlib.metadata.version(dist)}".encode())
    return h.hexdigest()


def test_nn_rms_of_shifted_plane():
    x, y = np.meshgrid(np.arange(-10, 11.0), np.arange(-10, 11.0))
    a = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    assert nn_rms(a, a + [0, 0, 2.0]) == pytest.approx(2.0)
    assert math.isinf(nn_rms(a, a[:0]))


def test_no_training_is_a_method_error(fresh_home):
    from workbench.errors import MethodError

    with pytest.raises(MethodError):
        method().fit(TrainingSet([]), gripper())


def test_pair_cache_roundtrip(tmp_path):
    from workbench_cpd.registration import PairResult

    pc = PairCache(tmp_path / "p.sqlite")
    pc.put("s", "a", "b", PairResult(1.5, 30.0, np.eye(3), np.zeros(3), 2))
    pc.put("s", "a", "c", PairResult(math.inf, 0.0, np.eye(3), np.zeros(3), 0))
    got = pc.get("s", [("a", "b"), ("a", "c"), ("a", "d")])
    assert got[("a", "b")] == (1.5, 30.0) and math.isinf(got[("a", "c")][0]) and ("a", "d") not in got
    assert pc.count("s") == 2 and pc.count("other") == 0


def test_commands_similar_and_matrix(geoms, training, fresh_home, tmp_path, monkeypatch):
    """`workbench similar FILE --json` and `workbench similarity-matrix --csv --png` on the test shapes."""
    import csv

    from click.testing import CliRunner

    import workbench.cli as wcli
    from workbench import gripper as gripper_mod, training as training_mod

    wcli._load_commands()
    small = training.without("ramp_bump")
    monkeypatch.setattr(training_mod, "training_set", lambda g, dataset=None: small)
    monkeypatch.setattr(gripper_mod, "get", lambda name: gripper())
    monkeypatch.setattr(CPD, "default_params", classmethod(lambda cls: {**_DEFAULTS, **SMALL}))
    part = tmp_path / "part.stl"
    import trimesh

    g = rotated(geoms["edge_vex_90"], 15.0)
    trimesh.Trimesh(g.vertices, g.faces).export(part)
    r = CliRunner().invoke(wcli.cli, ["similar", str(part), "--k", "3", "--json"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    nb = out["neighbours"]
    assert len(nb) == 3 and nb[0]["object"] == "edge_vex_90"
    assert {"object", "similarity", "c_combined", "weight"} <= set(nb[0])
    assert sum(n["weight"] for n in nb) == pytest.approx(1.0)
    csv_path, png_path = tmp_path / "m.csv", tmp_path / "m.png"
    r = CliRunner().invoke(wcli.cli, ["similarity-matrix", "--dataset", "test-shapes", "--csv", str(csv_path),
                                      "--png", str(png_path)], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    rows = list(csv.reader(csv_path.read_text().splitlines()))
    n = len(small)
    assert len(rows) == n + 1 and rows[0][1:] == small.names
    m = np.array([[float(v) for v in row[1:]] for row in rows[1:]])
    assert np.allclose(np.diag(m), 1.0) and np.allclose(m, m.T) and (m > 0).all() and (m <= 1).all()
    assert png_path.stat().st_size > 0
    assert f"{n * (n - 1) // 2} registered" in r.output


_DEFAULTS = CPD.default_params()


def strip_part() -> Geometry:
    """120 x 40 mm: flat for x < 0, corrugated (3 mm, 10 mm period) for x > 0; the test's 40 mm disc at x = -30 sees
    only the flat half, at x = +30 only the corrugation."""
    x, y = np.linspace(-60, 60, 121), np.linspace(-20, 20, 41)
    X, Y = np.meshgrid(x, y)
    Z = 5.0 + np.where(X < 0, 0.0, 3 * (1 + np.sin(2 * np.pi * X / 10)))
    v = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    idx = np.arange(X.size).reshape(X.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return Geometry(v, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]))


def test_placement_windows_are_queries_of_their_own(training, tmp_path, monkeypatch):
    """`place -m cpd` once gave every position the whole part's cached answer (a cut kept the part's key), and a
    later `predict` then got the first window's. Now the order does not matter and each window is itself."""
    from workbench import placement
    from workbench.assess import Options

    m, g = method(), gripper()
    state = m.fit(training, g)
    grid = cache.grid_for(strip_part(), m.grid_params())
    no_gate = Options(gate=False)
    monkeypatch.setenv("WORKBENCH_HOME", str(tmp_path / "place-first"))  # a pair cache of its own
    placed_first = placement.place(grid, m, g, state, step_mm=30, options=no_gate)
    whole_after = m.predict(grid, g, state)
    monkeypatch.setenv("WORKBENCH_HOME", str(tmp_path / "predict-first"))
    whole_first = m.predict(grid, g, state)
    placed_after = placement.place(grid, m, g, state, step_mm=30, options=no_gate)
    assert whole_after.c_combined == whole_first.c_combined
    assert whole_after.details["neighbours"] == whole_first.details["neighbours"]
    assert np.array_equal(placed_first.c_combined, placed_after.c_combined)
    xs = list(placed_first.x_mm)
    assert xs == [-60, -30, 0, 30, 60] and list(placed_first.y_mm) == [0]
    # the flat window's nearest object is the plate, the corrugated window's the corrugation
    flat = m.predict(grid.cut(DISC_MM, (-30.0, 0.0)), g, state)
    wavy = m.predict(grid.cut(DISC_MM, (30.0, 0.0)), g, state)
    assert flat.details["top_object"] == "plate" and flat.details["top_similarity"] > 0.99
    assert wavy.details["top_object"] == "corrugated"
    assert placed_first.c_combined[0, xs.index(-30)] == flat.c_combined
    assert placed_first.c_combined[0, xs.index(30)] == wavy.c_combined
    assert flat.c_combined != wavy.c_combined
