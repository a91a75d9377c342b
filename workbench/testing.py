"""Conformance checks for prediction methods: the same checks for the built-in plugins and for yours.

Like scikit-learn's `parametrize_with_checks`, one decorator turns every check into a pytest case:

    from workbench.testing import parametrize_with_checks
    from my_plugin import MyMethod

    @parametrize_with_checks([MyMethod])
    def test_my_method_conforms(method, check):
        check(method)

Without pytest, `check_method(MyMethod)` runs them all and raises AssertionError on the first that fails.

The checks fit on six synthetic parts with known C_combined (plate, squares, cylinder, ball, steps) for the
shipped `default` gripper, and predict for the same parts and for a grid without any part. They work in a
workspace of their own (a temporary folder), so they neither read nor change yours; fits are made once per
method class and process.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from typing import Callable

import numpy as np

from .errors import WorkbenchError
from .grid import GridParams, HeightGrid
from .methods import Method, Prediction, TrainingObject, TrainingSet

_workspace_dir: str | None = None
_fits: dict = {}
_parts: dict | None = None


@contextlib.contextmanager
def workspace():
    """Run inside the checks' own workspace (one temporary folder per process, so built grids are reused)."""
    global _workspace_dir
    if _workspace_dir is None:
        _workspace_dir = tempfile.mkdtemp(prefix="workbench-checks-")
    before = os.environ.get("WORKBENCH_HOME")
    os.environ["WORKBENCH_HOME"] = _workspace_dir
    try:
        yield _workspace_dir
    finally:
        if before is None:
            os.environ.pop("WORKBENCH_HOME", None)
        else:
            os.environ["WORKBENCH_HOME"] = before


def synthetic_parts() -> dict:
    """name -> (Geometry, C_combined): six simple parts with plausible C for the 150 mm default gripper."""
    global _parts
    if _parts is None:
        import trimesh

        from . import cache
        from .geometry import Geometry

        box = trimesh.creation.box
        move = trimesh.transformations.translation_matrix
        meshes = {
            "plate": (box((180, 180, 10)), 0.40),
            "square100": (box((100, 100, 10)), 0.28),
            "square70": (box((70, 70, 10)), 0.08),
            "cylinder": (trimesh.creation.cylinder(radius=75, height=40, sections=64), 0.25),
            "ball": (trimesh.creation.icosphere(subdivisions=3, radius=60), 0.12),
            "steps": (trimesh.util.concatenate([box((180, 90, 10), transform=move((0, 45, 0))),
                                                box((180, 90, 30), transform=move((0, -45, 10)))]), 0.05),
        }
        _parts = {}
        for name, (mesh, c) in meshes.items():
            g = Geometry(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), source=name)
            cache.geometry_hash(g)
            _parts[name] = (g, c)
    return _parts


def synthetic_training() -> TrainingSet:
    return TrainingSet([TrainingObject(name, "synthetic", c, g.content_hash, (lambda g=g: g))
                        for name, (g, c) in synthetic_parts().items()], "synthetic")


def default_gripper():
    from . import gripper

    with workspace():
        return gripper.get("default")


def fitted(cls: type) -> tuple[Method, dict | None]:
    """A default instance of `cls` and its state (fitted on the synthetic parts, or its stored calibration)."""
    if cls not in _fits:
        m, g = cls(), default_gripper()
        with workspace():
            _fits[cls] = (m, m.fit(synthetic_training(), g) if m.needs_training else m.stored_state(g))
    return _fits[cls]


def _expect(ok: bool, cls, what: str) -> None:
    if not ok:
        raise AssertionError(f"{getattr(cls, 'name', cls)!s}: {what}")


def check_prediction(p, method, gripper, dp_bar: float | None = None) -> None:
    """A valid answer: C in [0, 1] or None, the force of Eq. 1, a boolean verdict, an interval inside [0, 1],
    JSON-ready. `dp_bar`: the Δp the method was asked for (its answer must carry it)."""
    _expect(isinstance(p, Prediction), method, f"predict returned {type(p).__name__}, not a Prediction")
    _expect(p.method == method.name, method, f"Prediction.method is {p.method!r}")
    if p.c_combined is not None:
        _expect(0.0 <= p.c_combined <= 1.0, method, f"C_combined {p.c_combined} outside [0, 1]")
        _expect(p.force_n is not None and math.isfinite(p.force_n)
                and math.isclose(p.force_n, gripper.force_n(p.c_combined, p.dp_bar), rel_tol=1e-6, abs_tol=1e-9),
                method, f"force {p.force_n} N is not Eq. 1's for C = {p.c_combined} (use Method.answer)")
    _expect(p.graspable in (True, False), method, f"graspable is {p.graspable!r}, not a bool")
    _expect(0 < p.dp_bar <= gripper.dp_max_bar, method, f"Δp {p.dp_bar} outside (0, {gripper.dp_max_bar}]")
    if dp_bar is not None:
        _expect(p.dp_bar == dp_bar, method, f"asked for Δp {dp_bar} bar, answered for {p.dp_bar}")
    try:
        json.dumps(p.to_dict())
    except (TypeError, ValueError) as exc:
        raise AssertionError(f"{method.name}: details are not JSON-ready ({exc})") from None
    if p.interval is not None:
        lo, hi = p.interval
        _expect(0 <= lo <= hi <= 1, method, f"interval {p.interval} is not inside [0, 1]")


def grids_for(method, state, get_grid: Callable[[GridParams], HeightGrid]):
    """The grid(s) the method asks for, as the core hands them to `predict`."""
    from . import assess

    return assess.grids_for(method, default_gripper(), state, get_grid)


# -- the checks ------------------------------------------------------------------------------------------------
def check_declares_the_contract(cls: type) -> None:
    """A Method subclass with a name, a description, an order, and hyperparameters it validates."""
    _expect(isinstance(cls, type) and issubclass(cls, Method), cls, "is not a subclass of workbench.Method")
    _expect(bool(cls.name) and isinstance(cls.name, str), cls, "has no name")
    _expect(bool(cls.description), cls, "has no description (the CLI's `methods` and the TUI show it)")
    _expect(isinstance(cls.order, int), cls, "order must be an int")
    m = cls()
    _expect(m.get_params() == cls.default_params(), cls, "a default instance's params differ from default_params()")
    try:
        cls(no_such_hyperparameter=1)
    except TypeError:
        pass
    else:
        raise AssertionError(f"{cls.name}: an unknown hyperparameter must raise TypeError")
    fast = cls.fast_params()
    _expect(isinstance(fast, dict) and set(fast) <= set(cls.default_params()), cls,
            f"fast_params() names unknown hyperparameters: {sorted(set(fast) - set(cls.default_params()))}")
    cls(**fast)


def check_asks_for_grids(cls: type) -> None:
    """grid_params always one GridParams; grid_requests None or a mapping name -> GridParams."""
    m, state = fitted(cls)
    g = default_gripper()
    _expect(isinstance(m.grid_params(g, state), GridParams), cls, "grid_params must return a GridParams")
    req = m.grid_requests(g, state)
    _expect(req is None or (isinstance(req, dict) and req and all(isinstance(p, GridParams) for p in req.values())),
            cls, "grid_requests must return None or a non-empty dict of GridParams")


def check_fits_and_predicts(cls: type) -> None:
    """Fitted on the synthetic parts, it answers for each of them at Δp = 0.3 bar with a valid Prediction (or its
    own WorkbenchError); a stored state is small and TOML-able."""
    m, state = fitted(cls)
    g = default_gripper()
    if m.stores_state and state is not None:
        try:
            json.dumps(m.storable(state), default=float)
        except (TypeError, ValueError) as exc:
            raise AssertionError(f"{cls.name}: storable(state) cannot live in a TOML table ({exc})") from None
    from . import cache

    answered = 0
    with workspace():
        for geom, _ in synthetic_parts().values():
            grid = grids_for(m, state, lambda p, geom=geom: cache.grid_for(geom, p))
            try:
                p = m.predict(grid, g, state, dp_bar=0.3)
            except WorkbenchError:
                continue
            check_prediction(p, m, g, dp_bar=0.3)
            answered += 1
    _expect(answered > 0, cls, "answered for none of the six synthetic parts")


def check_handles_an_empty_grid(cls: type) -> None:
    """A part that misses the gripper entirely: not graspable, or the method's WorkbenchError; never a crash."""
    from .grid import from_heights

    m, state = fitted(cls)
    g = default_gripper()
    empty = grids_for(m, state, lambda p: from_heights(np.full((20, 20), np.nan), d_grid_mm=p.d_grid_mm))
    try:
        p = m.predict(empty, g, state)
    except WorkbenchError:
        return
    check_prediction(p, m, g)
    _expect(p.graspable is False, cls, "called an empty grid graspable")


CHECKS = (check_declares_the_contract, check_asks_for_grids, check_fits_and_predicts, check_handles_an_empty_grid)


def parametrize_with_checks(methods):
    """A pytest decorator: one case (`method`, `check`) per method class and check, with readable ids."""
    import pytest

    cases = [(cls, check) for cls in methods for check in CHECKS]
    ids = [f"{getattr(cls, 'name', cls.__name__) or cls.__name__}-{check.__name__}" for cls, check in cases]
    return pytest.mark.parametrize(("method", "check"), cases, ids=ids)


def check_method(cls: type) -> None:
    """Every check on `cls`, outside pytest."""
    for check in CHECKS:
        check(cls)
