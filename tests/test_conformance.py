"""Every registered method passes the conformance kit plugin authors run (`workbench.testing`), and answers any
grid with a valid Prediction or the project's own error.

A method is a small estimator: keyword hyperparameters, `fit` learns a state, `predict` answers for a grid with
a valid Prediction (C in [0, 1] or None, finite force, a boolean verdict) or raises the project's own error.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from workbench import testing
from workbench.errors import WorkbenchError
from workbench.methods import Method
from workbench.plugins import get_manager

METHODS = sorted(get_manager().methods())
CLASSES = [get_manager().methods()[n] for n in METHODS]


@testing.parametrize_with_checks(CLASSES)
def test_method_conforms(method, check):
    check(method)


def test_the_kit_catches_a_method_breaking_the_contract():
    """The checks can fail: a force that is not Eq. 1's, a verdict on an empty grid, grids asked wrongly."""

    class WrongForce(Method):
        name = "wrong-force"
        description = "answers twice Eq. 1's force"

        def predict(self, grid, gripper, state=None, dp_bar=None):
            p = self.answer(0.3, gripper, dp_bar)
            p.force_n *= 2
            return p

    class GraspsAir(Method):
        name = "grasps-air"
        description = "graspable whatever it sees"

        def predict(self, grid, gripper, state=None, dp_bar=None):
            return self.answer(0.5, gripper, dp_bar)

    class DictGrid(Method):
        name = "dict-grid"
        description = "asks for several grids through grid_params"

        def grid_params(self, gripper=None, state=None):
            return {"a": super().grid_params()}

    with pytest.raises(AssertionError, match="wrong-force: force .* is not Eq. 1's"):
        testing.check_fits_and_predicts(WrongForce)
    with pytest.raises(AssertionError, match="grasps-air: called an empty grid graspable"):
        testing.check_handles_an_empty_grid(GraspsAir)
    with pytest.raises(AssertionError, match="dict-grid: grid_params must return a GridParams"):
        testing.check_asks_for_grids(DictGrid)
    with pytest.raises(AssertionError, match="has no description"):
        testing.check_declares_the_contract(type("Bare", (Method,), {"name": "bare"}))


heights = arrays(np.float64, st.tuples(st.integers(1, 90), st.integers(1, 90)),
                 elements=st.one_of(st.floats(-50, 80, allow_nan=False), st.just(np.nan)))


@pytest.mark.parametrize("cls", CLASSES, ids=METHODS)
# 10 random grids per method (was 25): the cushion's alone took two minutes of the suite; the fixed parts and the
# empty grid keep the cases a user meets, these look for crashes on odd shapes and resolutions
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(h=heights, d=st.sampled_from([1.0, 2.0, 3.0]))
def test_random_grids_give_valid_predictions_or_our_error(cls, h, d):
    from workbench.grid import from_heights

    m, state = testing.fitted(cls)
    g = testing.default_gripper()
    grid = testing.grids_for(m, state, lambda p: from_heights(h, d_grid_mm=d, origin_mm=(-h.shape[1] * d / 2,
                                                                                       -h.shape[0] * d / 2)))
    try:
        p = m.predict(grid, g, state)
    except WorkbenchError:
        return
    testing.check_prediction(p, m, g)
