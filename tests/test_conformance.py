"""One conformance test for every registered method: the same checks, whatever the method.

A method is a small estimator: keyword hyperparameters, `fit` learns a state, `predict` answers for a grid with
a valid Prediction (C in [0, 1] or None, finite force, a boolean verdict) or raises the project's own error.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from workbench import assess, cache, gripper
from workbench.errors import WorkbenchError
from workbench.geometry import Geometry
from workbench.methods import Method, Prediction, TrainingObject, TrainingSet
from workbench.plugins import get_manager

METHODS = sorted(get_manager().methods())


def _geom(mesh, name):
    g = Geometry(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), source=name)
    cache.geometry_hash(g)
    return g


def _parts():
    box = trimesh.creation.box
    return {
        "plate": (box((180, 180, 10)), 0.40),
        "square100": (box((100, 100, 10)), 0.28),
        "square70": (box((70, 70, 10)), 0.08),
        "cylinder": (trimesh.creation.cylinder(radius=75, height=40, sections=64), 0.25),
        "ball": (trimesh.creation.icosphere(subdivisions=3, radius=60), 0.12),
        "steps": (trimesh.util.concatenate([box((180, 90, 10), transform=trimesh.transformations.translation_matrix((0, 45, 0))),
                                            box((180, 90, 30), transform=trimesh.transformations.translation_matrix((0, -45, 10)))]), 0.05),
    }


@pytest.fixture(scope="module")
def training():
    items = []
    for name, (mesh, c) in _parts().items():
        g = _geom(mesh, name)
        items.append(TrainingObject(name, "synthetic", c, g.content_hash, (lambda g=g: g)))
    return TrainingSet(items, "synthetic")


@pytest.fixture(scope="module")
def queries():
    return {name: _geom(mesh, name) for name, (mesh, _) in _parts().items()}


def check_prediction(p, method, g):
    assert isinstance(p, Prediction)
    assert p.method == method.name
    if p.c_combined is not None:
        assert 0.0 <= p.c_combined <= 1.0
        assert math.isfinite(p.force_n) and p.force_n == pytest.approx(g.force_n(p.c_combined, p.dp_bar))
    assert p.graspable in (True, False)
    assert 0 < p.dp_bar <= g.dp_max_bar
    json.dumps(p.to_dict())  # always serialisable for the CLI's JSON
    if p.interval is not None:
        lo, hi = p.interval
        assert 0 <= lo <= hi <= 1


@pytest.mark.parametrize("name", METHODS)
def test_method_conforms(name, training, queries, fresh_home):
    cls = get_manager().methods()[name]
    assert issubclass(cls, Method) and cls.name == name and cls.description
    m = cls()
    assert m.get_params() == cls.default_params()
    with pytest.raises(TypeError):
        cls(no_such_hyperparameter=1)
    g = gripper.get("default")
    state = m.fit(training, g) if m.needs_training else m.stored_state(g)
    if m.stores_state:
        json.dumps(m.storable(state), default=float)  # small enough to live in a TOML table
    for qname, geom in queries.items():
        grid = assess.grids_for(m, g, state, lambda p, geom=geom: cache.grid_for(geom, p))
        try:
            p = m.predict(grid, g, state, dp_bar=0.3)
        except WorkbenchError:
            continue
        check_prediction(p, m, g)
        assert p.dp_bar == 0.3


@pytest.mark.parametrize("name", METHODS)
def test_method_handles_an_empty_grid(name, training, fresh_home):
    """A part that misses the gripper entirely: not graspable, or our error; never a crash."""
    from workbench.grid import from_heights

    m = get_manager().methods()[name]()
    g = gripper.get("default")
    state = m.fit(training, g) if m.needs_training else m.stored_state(g)
    empty = assess.grids_for(m, g, state, lambda p: from_heights(np.full((20, 20), np.nan), d_grid_mm=p.d_grid_mm))
    try:
        p = m.predict(empty, g, state)
    except WorkbenchError:
        return
    check_prediction(p, m, g)
    assert p.graspable is False


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402


@pytest.fixture(scope="module")
def fitted(training):
    g = gripper.get("default")
    out = {}
    for name in METHODS:
        m = get_manager().methods()[name]()
        out[name] = (m, m.fit(training, g) if m.needs_training else m.stored_state(g))
    return out


heights = arrays(np.float64, st.tuples(st.integers(1, 90), st.integers(1, 90)),
                 elements=st.one_of(st.floats(-50, 80, allow_nan=False), st.just(np.nan)))


@pytest.mark.parametrize("name", METHODS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(h=heights, d=st.sampled_from([1.0, 2.0, 3.0]))
def test_random_grids_give_valid_predictions_or_our_error(name, fitted, h, d):
    from workbench.grid import from_heights

    m, state = fitted[name]
    g = gripper.get("default")
    grid = assess.grids_for(m, g, state, lambda p: from_heights(h, d_grid_mm=d, origin_mm=(-h.shape[1] * d / 2,
                                                                                        -h.shape[0] * d / 2)))
    try:
        p = m.predict(grid, g, state)
    except WorkbenchError:
        return
    check_prediction(p, m, g)
