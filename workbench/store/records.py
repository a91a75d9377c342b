"""What the store gives out: small frozen dataclasses, one per kind of row, instead of dicts and tuples.

Each has `to_dict()`, the plain dict the CLI's JSON and the exports have always written (same keys, same order),
so a record's shape is written down here once and its JSON does not change with the dataclass. Fields a record
carries for the code but that never went into JSON (an attempt's `object_id`, a result's `a_tmax_mm2`) stay out
of `to_dict`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class Dataset:
    id: int
    name: str
    description: str
    created: str
    n_objects: int | None = None  # only from `Store.list_datasets`

    def to_dict(self) -> dict:
        d = asdict(self)
        if self.n_objects is None:
            del d["n_objects"]
        return d


@dataclass(frozen=True)
class Object:
    """An object of a dataset and where its geometry file is (`geometry`: absolute; `geometry_file`: relative
    to the store's directory)."""

    id: int
    dataset_id: int
    name: str
    category: str
    split: str
    geometry_hash: str
    geometry_file: str
    notes: str
    recipe: dict | None  # the generator and parameters that built it, if generated
    created: str
    dataset: str
    geometry: str

    @classmethod
    def from_row(cls, row, root: Path) -> "Object":
        d = dict(row)
        return cls(id=d["id"], dataset_id=d["dataset_id"], name=d["name"], category=d["category"], split=d["split"],
                   geometry_hash=d["geometry_hash"], geometry_file=d["geometry_file"], notes=d["notes"],
                   recipe=json.loads(d["recipe"]) if d.get("recipe") else None, created=d["created"],
                   dataset=d["dataset"], geometry=str(root / d["geometry_file"]))

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Attempt:
    """One raw pull-off attempt: the set Δp, the force, and the Δp the gauge read (None when not noted)."""

    id: int
    gripper: str
    dp_bar: float
    force_n: float
    timestamp: str
    operator: str
    dp_reached_bar: float | None
    object: str
    dataset: str
    object_id: int

    def to_dict(self) -> dict:
        d = asdict(self)
        del d["object_id"]
        return d


@dataclass(frozen=True)
class Result:
    """C_combined of one (object, gripper): the Eq. 1 fit of its attempts (`source` "attempts", with R², SE and
    the A_tmax the fit was made with), else the directly registered value (`source` its origin, e.g. "paper")."""

    object: str
    gripper: str
    dataset: str
    category: str
    split: str
    geometry_hash: str
    geometry_file: str
    object_id: int
    dataset_id: int
    c_direct: float | None
    direct_source: str | None
    c_fit: float | None
    r2: float | None
    se: float | None
    n_attempts: int
    updated: str
    c_combined: float | None
    source: str
    a_tmax_mm2: float | None = None  # None: no fit, or a fit stored before migration 5

    @classmethod
    def from_row(cls, row) -> "Result":
        """From a row of `Store.results`' query (every field but the two derived ones, by name)."""
        d = dict(row)
        if d["n_attempts"]:
            d["c_combined"], d["source"] = d["c_fit"], "attempts"
        else:
            d["c_combined"], d["source"] = d["c_direct"], d["direct_source"] or "direct"
            d["r2"] = d["se"] = None
        return cls(**d)

    def to_dict(self) -> dict:
        d = asdict(self)
        del d["a_tmax_mm2"]
        return d


@dataclass(frozen=True)
class MethodAnswer:
    """One method's answer in a stored assessment."""

    method: str
    c_combined: float | None
    c_low: float | None
    c_high: float | None
    force_n: float | None
    graspable: bool | None
    decision: str | None
    error: str | None

    @classmethod
    def from_row(cls, row) -> "MethodAnswer":
        d = dict(row)
        d.pop("assessment_id", None)
        d["graspable"] = None if d["graspable"] is None else bool(d["graspable"])
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Assessment:
    """One assessment on record (workbench.history): the part, how it was judged, and every method's answer."""

    id: int
    created: str
    operator: str
    source: str
    file: str
    file_name: str
    geometry_hash: str
    geometry_file: str | None
    units: dict | None
    pose: dict | None
    gripper: str
    calibration: str
    dp_bar: float | None
    versions: dict | None
    options: dict | None
    summary: dict | None
    methods: tuple[MethodAnswer, ...] = ()

    JSON_FIELDS = ("units", "pose", "versions", "options", "summary")

    @classmethod
    def from_row(cls, row, methods=()) -> "Assessment":
        d = dict(row)
        for k in cls.JSON_FIELDS:
            d[k] = json.loads(d[k]) if d[k] else None
        return cls(**d, methods=tuple(methods))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["methods"] = [m.to_dict() for m in self.methods]
        return d
