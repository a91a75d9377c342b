"""Where training sets come from: the results store (objects of split 'training' with a C_combined for the
gripper). A workspace without any dataset gets the shipped paper-training dataset built on first use
(`datasets.ensure_training_data`); a partly built dataset is never used."""

from __future__ import annotations

from .methods import TrainingSet


def training_set(gripper, dataset: str | None = None, progress=None) -> TrainingSet:
    from . import datasets

    return datasets.training_set(gripper, dataset, progress=progress)


def digest(name: str, c_combined: float) -> str:
    """An object's result as a fit saw it: its name and measured C (not its geometry's hash, which a rebuilt
    dataset or a new mesh reader changes while the result stays the one the fit saw)."""
    import hashlib

    return hashlib.sha256(f"{name}|{c_combined!r}".encode()).hexdigest()[:8]


def digests(training) -> list[str]:
    """What a calibration stores as `training_digests` (workbench/refit.py): every object's digest, sorted."""
    return sorted(digest(o.name, o.c_combined) for o in training)
