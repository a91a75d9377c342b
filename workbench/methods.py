"""What a prediction method is, and what it answers. Methods live in plugins; the core only knows this contract.

Like a scikit-learn estimator: keyword hyperparameters in `__init__` (settings), `fit` learns and returns the
learned state (kept apart from the settings, JSON/TOML-serialisable where the method wants it stored in the
gripper's calibration), `predict` answers for one grid. Every optional part of the contract is a method of
`Method` with a default and a docstring; docs/plugins.md is the written form and `workbench.testing` checks it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

from .grid import GridParams, HeightGrid


# Keys of `Prediction.details` that the core, the CLI and the TUI read (a method may add any other key; numbers
# among them are shown as the method's figures).
SUMMARY = "summary"  # str: one line the CLI table and the TUI show instead of the method's numbers
MASK_PREFIX = "mask_"  # mask_<layer>: bool array on the method's grid, a picture layer in the TUI; not in JSON
# written by the core (assess.finish), never by a method:
GATE = "gate"  # {"passed", "s_a_permeability_porous", "max"[, "ungated_c_combined"]}
VERDICT = "verdict"  # "point" | "conservative": which C decided `graspable`
INTERVAL_LEVEL = "interval_level"  # coverage of the conformal interval (e.g. 0.9)


@dataclass
class Prediction:
    method: str
    c_combined: float | None  # None for a method that only classifies
    dp_bar: float
    force_n: float | None
    graspable: bool | None
    details: dict = field(default_factory=dict)
    interval: list[float] | None = None  # [low, high] of C_combined
    error: str | None = None
    # "grasp" | "test" | "reject" from the interval against the gripper's threshold (workbench.decisions);
    # None when the method gave no C. `graspable` stays the point verdict.
    decision: str | None = None
    seconds: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready; `mask_*` details (per-cell pictures for the TUI's layers) stay out of it."""
        d = asdict(self)
        d["details"] = {k: v for k, v in d["details"].items() if not k.startswith(MASK_PREFIX)}
        return _jsonable(d)


def prediction_field(p, key: str, default=None):
    """A field of a prediction, whether a `Prediction` or its dict (`to_dict`, JSON read back, a report's row):
    the core's decision, recommendation and history code reads both."""
    return p.get(key, default) if isinstance(p, dict) else getattr(p, key, default)


def _jsonable(obj):
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


@dataclass
class TrainingObject:
    """One object with a measured C_combined for a gripper; its grids come from the cache when they can."""

    name: str
    category: str
    c_combined: float
    geometry_hash: str
    load_geometry: Callable
    split: str = "training"

    def grid(self, params: GridParams) -> HeightGrid:
        from . import cache

        grid = cache.cached_grid(self.geometry_hash, params)
        if grid is None:
            geom = self.load_geometry()
            geom.content_hash = self.geometry_hash
            grid = cache.grid_for(geom, params)
        return grid


def _same_geometry(a, b) -> bool:
    ha, hb = getattr(a, "geometry_hash", None), getattr(b, "geometry_hash", None)
    return bool(ha) and ha == hb


class TrainingSet(list):
    """A list of TrainingObject with a name; `without(obj)` for leave-one-out."""

    def __init__(self, items=(), name: str = ""):
        super().__init__(items)
        self.name = name

    def without(self, held) -> "TrainingSet":
        """The set without `held`: an object (it, and any object with the same geometry, so a copy of the part
        under another name cannot stay behind in a leave-one-out fold) or a name (every object of that name)."""
        if isinstance(held, str):
            return TrainingSet([o for o in self if o.name != held], self.name)
        return TrainingSet([o for o in self if o is not held and not _same_geometry(o, held)], self.name)

    @property
    def names(self) -> list[str]:
        return [o.name for o in self]

    def fingerprint(self) -> str:
        import hashlib

        h = hashlib.sha256()
        for o in sorted(self, key=lambda o: o.name):
            h.update(f"{o.name}|{o.geometry_hash}|{o.c_combined!r};".encode())
        return h.hexdigest()[:16]


class Method:
    """Base class for methods. A subclass sets `name` and `description` and implements `predict`; everything
    else has a default that suits a method without training on the default grid.

    Lifecycle, as the core drives it (`assess.predict_one`, `validate`, `calibrate`):
    1. `cls(**hyperparameters)`: unknown names raise TypeError; `default_params()` lists them all.
    2. state: `stored_state(gripper)` (a calibration) or, if `needs_training`, `fit(training, gripper)` (cached
       by the core per hyperparameters, physical gripper and training set).
    3. grids: `grid_requests(gripper, state)` if it returns a mapping (the method then gets a dict of grids by
       those names), else the one grid of `grid_params(gripper, state)`; the core builds or loads them.
    4. `predict(grid, gripper, state, dp_bar)` -> `Prediction` (use `answer`), or raise a WorkbenchError.
    """

    name: str = ""
    description: str = ""
    needs_training: bool = False  # True: predict needs a state from fit (or the gripper's stored calibration)
    stores_state: bool = False  # True: the fitted state is small and lives in the gripper's calibration table
    # where it is listed (CLI tables, the TUI), ties by name: 0 pre-filters, 10 the paper's methods, 20 methods
    # beyond it, 90 methods that combine others. Entry-point order is an accident of how plugins were installed.
    order: int = 50

    def __init__(self, **params):
        unknown = set(params) - set(self.default_params())
        if unknown:
            raise TypeError(f"{self.name}: unknown hyperparameter(s) {', '.join(sorted(unknown))}")
        self.params = {**self.default_params(), **params}

    @classmethod
    def default_params(cls) -> dict:
        """Every hyperparameter with its default; `__init__` accepts exactly these names."""
        return {}

    @classmethod
    def fast_params(cls) -> dict:
        """Hyperparameters for `--fast` (validate, calibrate): a smaller search with the same kind of answer. The
        default is the method's defaults, for a method that is fast already."""
        return {}

    def get_params(self) -> dict:
        return dict(self.params)

    def grid_params(self, gripper=None, state: dict | None = None) -> GridParams:
        """The one grid `predict` wants (always a GridParams); the core builds (or loads) it before `predict`.
        A calibrated method reads its grid size from `state`."""
        return GridParams()

    def grid_requests(self, gripper, state: dict | None) -> dict[str, GridParams] | None:
        """For a method that needs several grids (one that combines others): name -> GridParams; `predict` then
        receives a dict of grids by the same names. None (the default): the one grid of `grid_params`."""
        return None

    def stored_state(self, gripper) -> dict | None:
        """The state kept in the gripper's calibration (`stores_state`), or None to fit."""
        return gripper.calibration(self.name) if self.stores_state else None

    def storable(self, state: dict) -> dict:
        """The part of a fitted state that `calibrate` writes to the gripper's [methods.NAME] table (small,
        TOML-able); the default is all of it but the "report" diagnostics."""
        return {k: v for k, v in state.items() if k != "report"}

    def fit(self, training: TrainingSet, gripper, progress=None) -> dict:
        """Learn a state from objects with measured C_combined (never the one being predicted: validate leaves it
        out). `progress(done, total, text)` may be called; raising `Cancelled` from it stops the fit."""
        return {}

    def predict(self, grid: HeightGrid, gripper, state: dict | None, dp_bar: float | None = None) -> Prediction:
        """The answer for one part: a Prediction from `answer(c, gripper, dp_bar, details)`. A part the method
        cannot judge raises a WorkbenchError with a sentence for the operator."""
        raise NotImplementedError

    def predict_positions(self, grid: HeightGrid, gripper, state: dict | None, centres_mm, dp_bar=None) -> list:
        """Predict with the gripper centred at each (x, y); placement calls this. The default cuts the disc at
        each centre and calls `predict`; a method may override it with something faster."""
        out = []
        for x, y in centres_mm:
            try:
                out.append(self.predict(grid.cut(gripper.diameter_mm, (float(x), float(y))), gripper, state, dp_bar))
            except Exception as exc:  # noqa: BLE001 - one position's failure is that position's
                out.append(Prediction(self.name, None, dp_bar or gripper.dp_max_bar, None, None, error=str(exc)))
        return out

    # helper for subclasses
    def answer(self, c: float | None, gripper, dp_bar: float | None, details: dict | None = None,
               graspable: bool | None = None, interval=None) -> Prediction:
        dp = gripper.dp_max_bar if dp_bar is None else dp_bar
        if c is not None:
            c = float(min(max(c, 0.0), 1.0))  # C_combined lies in [0, 1] (paper, 2.2)
        force = None if c is None else gripper.force_n(c, dp)
        if graspable is None and c is not None:
            graspable = c >= gripper.threshold_c
        return Prediction(self.name, c, dp, force, graspable, details or {}, interval)
