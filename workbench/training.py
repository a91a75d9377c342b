"""Where training sets come from. Until the results store exists this is the only provider; the store replaces
`training_set` with objects that have measured C_combined for the gripper."""

from __future__ import annotations

from .methods import TrainingSet


def training_set(gripper, dataset: str | None = None) -> TrainingSet:
    try:
        from . import store
    except ImportError:
        return TrainingSet()
    return store.training_set(gripper, dataset)
