"""The fit cache behind `validate`: a fit made before is read back, anything that could change it is refitted."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from test_calibrate import synthetic_training
from workbench import fits_cache, gripper as gripper_mod
from workbench.methods import Method


class Slow(Method):
    """A fit slow enough to be kept: the mean C of its objects times `scale`, and a count of real fits."""

    name = "slow-mean"
    needs_training = True
    calls = 0

    @classmethod
    def default_params(cls):
        return {"scale": 1.0}

    def fit(self, training, gripper, progress=None):
        Slow.calls += 1
        time.sleep(fits_cache.MIN_SECONDS + 0.01)
        return {"mean": self.params["scale"] * float(np.mean([o.c_combined for o in training])),
                "diameter_mm": gripper.diameter_mm, "array": np.arange(3.0)}


@pytest.fixture(autouse=True)
def _own_workspace(fresh_home):
    Slow.calls = 0


def test_the_same_fit_again_is_read_not_refitted():
    train, g = synthetic_training(4), gripper_mod.get("default")
    first = fits_cache.caching(Slow()).fit(train, g)
    again = fits_cache.caching(Slow()).fit(train, g)  # another instance, as the next `validate` makes
    assert Slow.calls == 1
    assert again["mean"] == first["mean"] and np.array_equal(again["array"], first["array"])


@pytest.mark.parametrize("change", ["params", "objects", "measured", "physics"])
def test_whatever_the_fit_depends_on_refits(change):
    train, g = synthetic_training(4), gripper_mod.get("default")
    fits_cache.caching(Slow()).fit(train, g)
    m = Slow()
    if change == "params":
        m = Slow(scale=2.0)
    elif change == "objects":
        train = train.without(train[0].name)
    elif change == "measured":
        train = type(train)([dataclasses.replace(train[0], c_combined=train[0].c_combined + 0.01), *train[1:]])
    else:
        g = dataclasses.replace(g, diameter_mm=g.diameter_mm + 10, a_tmax_mm2=None)
    state = fits_cache.caching(m).fit(train, g)
    assert Slow.calls == 2
    assert state["mean"] == Slow(**m.get_params()).fit(train, g)["mean"]  # what a plain fit of the change gives


def test_edited_code_refits(monkeypatch):
    train, g = synthetic_training(4), gripper_mod.get("default")
    fits_cache.caching(Slow()).fit(train, g)
    monkeypatch.setitem(fits_cache._code_keys, Slow.__module__.split(".")[0], "another-version")
    fits_cache.caching(Slow()).fit(train, g)
    assert Slow.calls == 2


def test_a_damaged_file_is_a_miss_and_fast_fits_are_not_kept(fresh_home):
    train, g = synthetic_training(4), gripper_mod.get("default")
    fits_cache.caching(Slow()).fit(train, g)
    files = list((fresh_home / "cache" / "fits").glob("*.pkl"))
    assert len(files) == 1
    files[0].write_bytes(b"not a pickle")
    assert fits_cache.caching(Slow()).fit(train, g)["mean"] == pytest.approx(np.mean([o.c_combined for o in train]))
    assert Slow.calls == 2

    class Quick(Method):
        name = "quick"

        def fit(self, training, gripper, progress=None):
            return {"n": len(training)}

    assert fits_cache.caching(Quick()).fit(train, g) == {"n": 4}
    assert len(list((fresh_home / "cache" / "fits").glob("*.pkl"))) == 1  # only Slow's
