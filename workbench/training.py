"""Where training sets come from: the results store (objects of split 'training' with a C_combined for the
gripper). A workspace without any dataset gets the shipped paper-training dataset built on first use
(`datasets.ensure_training_data`); a partly built dataset is never used."""

from __future__ import annotations

from .methods import TrainingSet


def training_set(gripper, dataset: str | None = None, progress=None) -> TrainingSet:
    from . import datasets

    return datasets.training_set(gripper, dataset, progress=progress)
