"""The plugin passes the workbench's conformance kit, and answers what it should for a part it knows."""

import pytest

from workbench import testing
from workbench_coverage import Coverage


@testing.parametrize_with_checks([Coverage])
def test_conforms(method, check):
    check(method)


def test_a_plate_covering_the_disc_gets_k():
    m, state = testing.fitted(Coverage)
    geom, _ = testing.synthetic_parts()["plate"]  # 180 mm square: covers the 150 mm disc
    from workbench import cache

    with testing.workspace():
        p = m.predict(cache.grid_for(geom, m.grid_params()), testing.default_gripper(), state)
    assert p.details["covered"] == 1.0 and p.c_combined == pytest.approx(state["k"])
