"""Calibrate a method to a gripper: fit it on the gripper's training set and store the learned state in the
gripper's `[methods.NAME]` table. A new membrane is new results plus one `workbench calibrate`.

`calibrate` only computes; `accept` writes. A method's `fit` may put bulky diagnostics under a "report" key of its
state: they are returned to the caller and never stored. Ctrl-C (KeyboardInterrupt) or `Cancelled` from the
progress callback propagates out of `calibrate` before anything is written, so no half calibration exists.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

from . import assess, gripper as gripper_mod
from .errors import MethodError, WorkbenchError
from .gripper import training_hint


@dataclass
class CalibrationResult:
    method: str
    gripper: str
    state: dict  # what is stored in [methods.NAME]
    report: dict = field(default_factory=dict)  # diagnostics: curves, fitted values (never stored)
    n_objects: int = 0
    objects: list = field(default_factory=list)
    dataset: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"method": self.method, "gripper": self.gripper, "dataset": self.dataset,
                "n_objects": self.n_objects, "objects": self.objects, "state": self.state, "report": self.report,
                "seconds": self.seconds}


def _method(method_name: str, fast: bool):
    (method,) = assess.instantiate([method_name])
    if not method.stores_state:
        raise MethodError(f"{method_name}: this method keeps no calibration in the gripper "
                          f"(it is fitted on the training set when needed)")
    if fast:
        method = type(method)(**method.fast_params())
    return method


def calibrate(method_name: str, gripper, dataset: str | None = None, progress=None, fast: bool = False,
              objects=None) -> CalibrationResult:
    """Fit `method_name` on the gripper's training objects (from `dataset`, or every dataset); write nothing.
    `objects` overrides the store's training set (tests)."""
    from .validate import split_objects

    if isinstance(gripper, str):
        gripper = gripper_mod.get(gripper)
    method = _method(method_name, fast)
    if objects is None:
        from . import training

        objects = training.training_set(gripper, dataset)
    train, _ = split_objects(objects)
    if not train:
        raise WorkbenchError(f"no training objects with measured C_combined for gripper {gripper.name!r}"
                             + (f" in dataset {dataset!r}" if dataset else "")
                             + f" ({training_hint(gripper.name)})")
    t0 = time.perf_counter()
    fitted = method.fit(train, gripper, progress=progress)
    report = copy.deepcopy(fitted.get("report", {})) if isinstance(fitted, dict) else {}
    state = copy.deepcopy(method.storable(fitted))
    return CalibrationResult(method.name, gripper.name, state, report, len(train), train.names,
                             dataset or getattr(objects, "name", ""), time.perf_counter() - t0)


def accept(result: CalibrationResult, gripper=None):
    """Store the calibration in the gripper's `[methods.NAME]` table (in the workspace); returns the path."""
    if gripper is None or isinstance(gripper, str):
        gripper = gripper_mod.get(gripper or result.gripper)
    if gripper.name != result.gripper:
        raise WorkbenchError(f"calibration is for gripper {result.gripper!r}, not {gripper.name!r}")
    gripper.methods = {**gripper.methods, result.method: copy.deepcopy(result.state)}
    path = gripper_mod.save(gripper)
    return path
