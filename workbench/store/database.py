"""`Store`: every query of the workspace database, the one place with SQL. It gives out the records of
`records.py`, never sqlite rows or dicts.

C_combined of an (object, gripper) pair: the Eq. 1 fit of its raw attempts when it has any, else a directly
registered value (as the paper's Appendix A gives them). Deleting every attempt falls back to the direct value.
"""

from __future__ import annotations

import functools

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from .. import validation
from ..errors import WorkbenchError
from ..methods import TrainingObject, TrainingSet
from ..results import FitResult, fit_c_combined
from .records import Assessment, Attempt, Dataset, MethodAnswer, Object, Result
from .transactions import Database, default_operator, now as _now

SPLITS = ("training", "validation", "unlabelled")
PAPER_DATASET = "paper-training"


def _gripper(g):
    from .. import gripper as gripper_mod

    if isinstance(g, gripper_mod.Gripper):
        return g
    return gripper_mod.get(str(g))


def _gripper_name(g) -> str:
    return g if isinstance(g, str) else g.name


class _NewAttempt(NamedTuple):
    """A checked row of `add_entries`, before it is written: `operator` is the one stored, `given_operator` (and
    `timestamp`) what the row itself said, for matching it against attempts already stored. A named tuple, not a
    dataclass: a CSV import makes one per row (20k rows: a tenth of a second less)."""

    object_id: int
    gripper: object  # the Gripper: its Δp range checked the row, its A_tmax refits the pair
    dp_bar: float
    force_n: float
    operator: str
    timestamp: str | None
    given_operator: str | None
    dp_reached_bar: float | None


@dataclass(frozen=True)
class _DirectValue:
    object_id: int
    gripper: str
    c_combined: float
    source: str


class Store(Database):
    """The SQLite store: datasets, objects (geometry files kept under their content hash), raw pull-off attempts,
    C_combined per (object, gripper) and the assessments on record. Use as a context manager, or call `close()`."""

    # -- datasets ------------------------------------------------------------------------------------------
    def add_dataset(self, name: str, description: str = "") -> Dataset:
        name = (name or "").strip()
        if not name:
            raise WorkbenchError("a dataset needs a name")
        with self.transaction() as c:
            row = c.execute("SELECT id FROM datasets WHERE name = ?", (name,)).fetchone()
            if row is None:
                c.execute("INSERT INTO datasets (name, description, created) VALUES (?, ?, ?)",
                          (name, description, _now()))
            elif description:
                c.execute("UPDATE datasets SET description = ? WHERE id = ?", (description, row["id"]))
        return self.get_dataset(name)

    def get_dataset(self, name: str) -> Dataset:
        rows = self._q("SELECT * FROM datasets WHERE name = ?", (name,))
        if not rows:
            known = [d.name for d in self.list_datasets()]
            raise WorkbenchError(f"unknown dataset {name!r} (known: {', '.join(known) or 'none'}; the shipped "
                                 f"one is built with `workbench dataset build {PAPER_DATASET}`)")
        return Dataset(**dict(rows[0]))

    def list_datasets(self) -> list[Dataset]:
        rows = self._q("""SELECT d.*, COUNT(o.id) AS n_objects FROM datasets d LEFT JOIN objects o
                          ON o.dataset_id = d.id GROUP BY d.id ORDER BY d.name""")
        return [Dataset(**dict(r)) for r in rows]

    def delete_dataset(self, name: str) -> int:
        ds = self.get_dataset(name)
        with self.transaction() as c:
            n = c.execute("SELECT COUNT(*) FROM objects WHERE dataset_id = ?", (ds.id,)).fetchone()[0]
            c.execute("DELETE FROM datasets WHERE id = ?", (ds.id,))
        return n

    # -- objects -------------------------------------------------------------------------------------------
    def add_object(self, dataset: str, name: str, geometry_path: str | Path, category: str = "",
                   split: str = "training", notes: str = "", replace: bool = False, validate: bool = True,
                   recipe: dict | None = None, _move: bool = False) -> Object:
        """Register an object with a copy of its geometry file. An existing object of that name in the dataset
        is an error unless `replace` (which keeps its results) or the geometry is the same file content."""
        name = (name or "").strip()
        if not name:
            raise WorkbenchError("an object needs a name")
        if split not in SPLITS:
            raise WorkbenchError(f"split must be one of {', '.join(SPLITS)}, not {split!r}")
        src = Path(geometry_path)
        if validate:
            from .. import geometry

            geometry.load(src)  # GeometryError names the file and the problem
        elif not src.is_file():
            raise WorkbenchError(f"{src}: file does not exist")
        ds = self.get_dataset(dataset)
        recipe_json = json.dumps(recipe, sort_keys=True) if recipe is not None else None
        with self.transaction() as c:
            # inside the transaction: a refused write removes the file it brought, and no other writer can
            # start using a file that a rollback here is about to remove
            h, rel = self._store_geometry(src, move=_move)
            row = c.execute("SELECT id, geometry_hash FROM objects WHERE dataset_id = ? AND name = ?",
                            (ds.id, name)).fetchone()
            if row is None:
                c.execute("""INSERT INTO objects (dataset_id, name, category, split, geometry_hash, geometry_file,
                             notes, recipe, created) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                          (ds.id, name, category, split, h, rel, notes, recipe_json, _now()))
            elif row["geometry_hash"] != h and not replace:
                raise WorkbenchError(f"dataset {dataset!r} already has an object {name!r} with another geometry "
                                     "(replace it explicitly, or choose another name)")
            else:
                c.execute("""UPDATE objects SET category = ?, split = ?, geometry_hash = ?, geometry_file = ?,
                             notes = ?, recipe = ? WHERE id = ?""",
                          (category, split, h, rel, notes, recipe_json, row["id"]))
        return self.get_object(name, dataset)

    def _object_rows(self, name: str | None = None, dataset: str | None = None) -> list:
        sql = """SELECT o.*, d.name AS dataset FROM objects o JOIN datasets d ON d.id = o.dataset_id"""
        cond, args = [], []
        if name is not None:
            cond.append("o.name = ?")
            args.append(name)
        if dataset is not None:
            cond.append("d.name = ?")
            args.append(dataset)
        if cond:
            sql += " WHERE " + " AND ".join(cond)
        return self._q(sql + " ORDER BY d.name, o.id", args)

    def get_object(self, name: str, dataset: str | None = None) -> Object:
        if dataset is not None:
            self.get_dataset(dataset)
        rows = self._object_rows(name, dataset)
        if not rows:
            import difflib

            names = sorted({r["name"] for r in self._object_rows(None, dataset)})
            near = difflib.get_close_matches(name, names, n=3)
            where = f" in dataset {dataset!r}" if dataset else ""
            hint = f" (did you mean {', '.join(repr(n) for n in near)}?)" if near else ""
            raise WorkbenchError(f"unknown object {name!r}{where}{hint}")
        if len(rows) > 1:
            raise WorkbenchError(f"object {name!r} is in several datasets "
                                 f"({', '.join(r['dataset'] for r in rows)}): name the dataset")
        return Object.from_row(rows[0], self.root)

    def find_objects(self, name: str, dataset: str | None = None) -> list[Object]:
        """Every object of this name (in `dataset`, if given); empty when there is none."""
        return [Object.from_row(r, self.root) for r in self._object_rows(name, dataset)]

    def list_objects(self, dataset: str | None = None) -> list[Object]:
        if dataset is not None:
            self.get_dataset(dataset)
        return [Object.from_row(r, self.root) for r in self._object_rows(None, dataset)]

    def geometry_path(self, object_name: str, dataset: str | None = None) -> Path:
        return Path(self.get_object(object_name, dataset).geometry)

    def delete_object(self, object_name: str, dataset: str | None = None) -> None:
        obj = self.get_object(object_name, dataset)
        with self.transaction() as c:
            c.execute("DELETE FROM objects WHERE id = ?", (obj.id,))

    # -- results -------------------------------------------------------------------------------------------
    def _check_attempt(self, label, row, g) -> tuple[float, float]:
        try:
            dp, force = row
        except (TypeError, ValueError):
            raise WorkbenchError(f"row {label}: expected a pressure difference in bar and a force in N, "
                                 f"got {row!r}") from None
        return validation.attempt(dp, force, g, f"row {label}")

    @staticmethod
    def _check_reached(label, value, g) -> float | None:
        """The reached Δp of an attempt: empty, or a number in [0, dp_max_bar] of the gripper."""
        if value in (None, ""):
            return None
        try:
            reached = float(value)
        except (TypeError, ValueError):
            raise WorkbenchError(f"row {label}: reached Δp {value!r} is not a number") from None
        if not math.isfinite(reached) or not 0 <= reached <= g.dp_max_bar:
            raise WorkbenchError(f"row {label}: reached Δp = {reached:g} bar is outside [0, {g.dp_max_bar:g}] bar, "
                                 f"the range of gripper {g.name!r}")
        return reached

    def add_attempts(self, object_name: str, gripper_name, attempts, operator: str | None = None,
                     dataset: str | None = None, row_numbers: list | None = None) -> FitResult:
        """Register raw attempts [(dp_bar, force_n) or (dp_bar, force_n, dp_reached_bar), ...] and refit C_combined. Every row is checked first; a bad
        one raises a WorkbenchError naming its row number (1-based, or `row_numbers[i]`) and nothing is stored."""
        if isinstance(gripper_name, str):
            gripper_name = validation.name(gripper_name, "gripper name")  # "" never means the default gripper
        rows = list(attempts)
        labels = list(row_numbers) if row_numbers is not None else list(range(1, len(rows) + 1))
        entries = [{"object": object_name, "gripper": gripper_name, "dp_bar": r[0] if len(r) > 0 else None,
                    "force_n": r[1] if len(r) > 1 else None, "dp_reached_bar": r[2] if len(r) > 2 else None,
                    "operator": operator, "line": lab, "_raw": r[:2]}
                   for lab, r in zip(labels, rows)]
        if not rows:
            raise WorkbenchError("no attempts given")
        fits = self.add_entries(entries, dataset=dataset)
        return next(iter(fits.values()))

    def add_entries(self, entries: list[dict], dataset: str | None = None, gripper_default="default",
                    operator: str | None = None, skip_stored: bool = False, stats: dict | None = None) -> dict:
        """Register many rows at once, all or nothing: each a dict with `object`, `gripper`, and either
        `dp_bar` + `force_n` (an attempt, optionally with the `dp_reached_bar` its gauge read) or `c_combined` (a
        direct value), optional `dataset`, `operator`,
        `timestamp`, `source` and `line` (its row number for messages). `dataset` (the argument) overrides the
        rows' own. Returns {(object, gripper): FitResult or the direct value}.

        `skip_stored` (file imports): an attempt already stored for its (object, gripper) is skipped, not stored
        twice. Identity: the same Δp and force (exact floats; an export writes them with repr) and, when the
        row gives them, the same timestamp and operator. Matching is one to one, so a file whose rows repeat a
        value stores as many copies as it holds, minus the copies already stored. A direct value equal to the
        stored one (value and source) is skipped too. `stats`, if given, receives `added`, `skipped` (rows) and
        `pairs` (sorted (dataset, object, gripper) of every row)."""
        if isinstance(gripper_default, str):
            gripper_default = validation.name(gripper_default, "gripper name")
        objs: dict = {}
        grips: dict = {}
        attempts: list = []
        directs: list = []
        for i, e in enumerate(entries, start=1):
            label = e.get("line", i)
            oname = e.get("object")
            if not oname:
                raise WorkbenchError(f"row {label}: no object named")
            dsname = dataset or e.get("dataset") or None
            try:
                if (dsname, oname) not in objs:
                    objs[(dsname, oname)] = self.get_object(oname, dsname)
                gname = e.get("gripper") or gripper_default
                gkey = _gripper_name(gname)
                if gkey not in grips:
                    grips[gkey] = _gripper(gname)
            except WorkbenchError as exc:
                raise WorkbenchError(f"row {label}: {exc}") from None
            obj, g = objs[(dsname, oname)], grips[gkey]
            c = e.get("c_combined")
            has_attempt = e.get("dp_bar") not in (None, "") or e.get("force_n") not in (None, "")
            if c not in (None, "") and has_attempt:
                raise WorkbenchError(f"row {label}: give dp_bar and force_n, or c_combined, not both")
            if c not in (None, ""):
                c = validation.c_combined(c, f"row {label}")
                directs.append(_DirectValue(obj.id, g.name, c, validation.text(e.get("source"), "source") or "direct"))
                continue
            raw = e.get("_raw", (e.get("dp_bar"), e.get("force_n")))
            dp, force = self._check_attempt(label, raw, g)
            given_op = validation.text(e.get("operator"), "operator") or None
            reached = self._check_reached(label, e.get("dp_reached_bar"), g)
            attempts.append(_NewAttempt(obj.id, g, dp, force, given_op or operator or default_operator(),
                                        e.get("timestamp") or None, given_op, reached))
        now = _now()
        out = {}
        names = {o.id: (o.dataset, o.name) for o in objs.values()}
        with self.transaction() as c:
            new = self._unstored(c, attempts) if skip_stored else attempts
            c.executemany("""INSERT INTO attempts (object_id, gripper, dp_bar, force_n, timestamp, operator,
                             dp_reached_bar) VALUES (?, ?, ?, ?, ?, ?, ?)""",
                          [(oid, g.name, dp, f, ts or now, op, reached)
                           for oid, g, dp, f, op, ts, _, reached in new])  # _NewAttempt's fields, in order
            n_same = 0
            for d in directs:
                oid, gname, cval, source = d.object_id, d.gripper, d.c_combined, d.source
                out[(names[oid][1], gname)] = cval
                if skip_stored and tuple(c.execute(
                        "SELECT c_direct, direct_source FROM results WHERE object_id = ? AND gripper = ?",
                        (oid, gname)).fetchone() or ()) == (cval, source):
                    n_same += 1  # the same direct value is already stored: nothing to write
                    continue
                c.execute("""INSERT INTO results (object_id, gripper, c_direct, direct_source, updated)
                             VALUES (?, ?, ?, ?, ?)
                             ON CONFLICT (object_id, gripper) DO UPDATE SET c_direct = excluded.c_direct,
                             direct_source = excluded.direct_source, updated = excluded.updated""",
                          (oid, gname, cval, source, now))
            for oid, g in {(a.object_id, a.gripper.name): (a.object_id, a.gripper) for a in attempts}.values():
                out[(names[oid][1], g.name)] = self._refit(c, oid, g.name, g.a_tmax_mm2)
        if stats is not None:
            stats["added"] = len(new) + len(directs) - n_same
            stats["skipped"] = len(attempts) - len(new) + n_same
            stats["pairs"] = sorted({(*names[a.object_id], a.gripper.name) for a in attempts}
                                    | {(*names[d.object_id], d.gripper) for d in directs})
        return out

    @staticmethod
    def _unstored(c, attempts: list[_NewAttempt]) -> list[_NewAttempt]:
        """The attempts not already stored (see `add_entries`), in their order; inside the caller's transaction.
        Stored attempts are indexed by value (and by value, time and operator), so a file of n rows onto m stored
        ones takes O(n + m), not O(n m)."""
        from collections import defaultdict, deque

        exact: dict = defaultdict(deque)  # (oid, gripper, dp, f, ts, op) -> stored ids, oldest first
        by_value: dict = defaultdict(list)  # (oid, gripper, dp, f) -> [(id, ts, op)], oldest first
        for oid, gname in {(a.object_id, a.gripper.name) for a in attempts}:
            for sid, sdp, sf, sts, sop in c.execute(
                    "SELECT id, dp_bar, force_n, timestamp, operator FROM attempts WHERE object_id = ? AND gripper = ?"
                    " ORDER BY id", (oid, gname)).fetchall():
                exact[(oid, gname, sdp, sf, sts, sop)].append(sid)
                by_value[(oid, gname, sdp, sf)].append((sid, sts, sop))
        used: set = set()
        start: dict = defaultdict(int)  # per value: the candidates before it are all used
        keep = [True] * len(attempts)
        # rows that name their timestamp and operator are matched first, so a vaguer row cannot take their match
        vague = [(a.timestamp is None) + (a.given_operator is None) for a in attempts]
        for i in sorted(range(len(attempts)), key=vague.__getitem__):
            oid, g, dp, f, _, ts, op, _ = attempts[i]  # _NewAttempt's fields, in order
            match = None
            if ts is not None and op is not None:
                q = exact.get((oid, g.name, dp, f, ts, op))
                while q:
                    sid = q.popleft()
                    if sid not in used:
                        match = sid
                        break
            else:
                key = (oid, g.name, dp, f)
                cands = by_value.get(key, ())
                k = start[key]
                while k < len(cands) and cands[k][0] in used:
                    k += 1
                start[key] = k
                for sid, sts, sop in cands[k:]:
                    if sid not in used and (ts is None or ts == sts) and (op is None or op == sop):
                        match = sid
                        break
            if match is not None:
                used.add(match)
                keep[i] = False
        return [a for a, k in zip(attempts, keep) if k]

    def _refit(self, c, object_id: int, gripper_name: str, a_tmax_mm2) -> FitResult | None:
        """Recompute the fit of a pair from all its attempts (Eq. 1 with `a_tmax_mm2`, a number or a callable
        giving it, asked only when attempts remain), inside the caller's transaction."""
        rows = c.execute("SELECT dp_bar, force_n FROM attempts WHERE object_id = ? AND gripper = ?",
                         (object_id, gripper_name)).fetchall()
        now = _now()
        if not rows:
            c.execute("""UPDATE results SET c_fit = NULL, r2 = NULL, se = NULL, n_attempts = 0, updated = ?
                         WHERE object_id = ? AND gripper = ?""", (now, object_id, gripper_name))
            c.execute("DELETE FROM results WHERE object_id = ? AND gripper = ? AND c_direct IS NULL",
                      (object_id, gripper_name))
            return None
        a_tmax = float(a_tmax_mm2() if callable(a_tmax_mm2) else a_tmax_mm2)
        fit = fit_c_combined([r[0] for r in rows], [r[1] for r in rows], a_tmax)
        validation.fitted_c(fit.c_combined, f"{gripper_name}")
        c.execute("""INSERT INTO results (object_id, gripper, c_fit, r2, se, n_attempts, a_tmax_mm2, updated)
                     VALUES (?, ?, ?, ?, ?, ?, ?, ?)
                     ON CONFLICT (object_id, gripper) DO UPDATE SET c_fit = excluded.c_fit, r2 = excluded.r2,
                     se = excluded.se, n_attempts = excluded.n_attempts, a_tmax_mm2 = excluded.a_tmax_mm2,
                     updated = excluded.updated""",
                  (object_id, gripper_name, fit.c_combined, fit.r2, fit.se, fit.n_attempts, a_tmax, now))
        return fit

    def set_c_combined(self, object_name: str, gripper_name, c: float, source: str = "paper",
                       dataset: str | None = None) -> Result:
        """Register a directly known C_combined (used while the pair has no attempts)."""
        obj = self.get_object(object_name, dataset)
        g = _gripper(validation.name(gripper_name, "gripper name") if isinstance(gripper_name, str) else gripper_name)
        c = validation.c_combined(c)
        with self.transaction() as conn:
            conn.execute("""INSERT INTO results (object_id, gripper, c_direct, direct_source, updated)
                            VALUES (?, ?, ?, ?, ?)
                            ON CONFLICT (object_id, gripper) DO UPDATE SET c_direct = excluded.c_direct,
                            direct_source = excluded.direct_source, updated = excluded.updated""",
                         (obj.id, g.name, c, source or "direct", _now()))
        return self.results(object=obj.name, gripper=g.name, dataset=obj.dataset)[0]

    def results(self, object: str | None = None, gripper=None, dataset: str | None = None) -> list[Result]:
        """One row per (object, gripper) with a C_combined."""
        sql = """SELECT o.name AS object, r.gripper, d.name AS dataset, o.category, o.split, o.geometry_hash,
                        o.geometry_file, o.id AS object_id, d.id AS dataset_id,
                        r.c_direct, r.direct_source, r.c_fit, r.r2, r.se, r.n_attempts, r.updated, r.a_tmax_mm2
                 FROM results r JOIN objects o ON o.id = r.object_id JOIN datasets d ON d.id = o.dataset_id"""
        cond, args = [], []
        for col, val in (("o.name", object), ("r.gripper", None if gripper is None else _gripper_name(gripper)),
                         ("d.name", dataset)):
            if val is not None:
                cond.append(f"{col} = ?")
                args.append(val)
        if cond:
            sql += " WHERE " + " AND ".join(cond)
        return [Result.from_row(r) for r in self._q(sql + " ORDER BY d.name, o.id, r.gripper", args)]

    # the columns in `Attempt`'s field order: a row is the record's positional arguments
    _ATTEMPTS = """SELECT a.id, a.gripper, a.dp_bar, a.force_n, a.timestamp, a.operator, a.dp_reached_bar,
                          o.name AS object, d.name AS dataset, a.object_id
                   FROM attempts a JOIN objects o ON o.id = a.object_id JOIN datasets d ON d.id = o.dataset_id"""

    def attempts(self, object_name: str, gripper_name=None, dataset: str | None = None) -> list[Attempt]:
        obj = self.get_object(object_name, dataset)
        # one object's: no join, its name and dataset are known (a CSV import reads back every attempt of it)
        sql = ("SELECT id, gripper, dp_bar, force_n, timestamp, operator, dp_reached_bar FROM attempts "
               "WHERE object_id = ?")
        args: list = [obj.id]
        if gripper_name is not None:
            sql += " AND gripper = ?"
            args.append(_gripper_name(gripper_name))
        return [Attempt(*r, obj.name, obj.dataset, obj.id) for r in self._q(sql + " ORDER BY id", args)]

    def all_attempts(self, dataset: str | None = None) -> list[Attempt]:
        sql, args = self._ATTEMPTS, []
        if dataset is not None:
            sql += " WHERE d.name = ?"
            args.append(dataset)
        return [Attempt(*r) for r in self._q(sql + " ORDER BY a.id", args)]

    def delete_attempt(self, attempt_id: int) -> None:
        self.delete_attempts([attempt_id])

    def get_attempts(self, attempt_ids) -> list[Attempt]:
        """The attempts with these ids, in the order given; an unknown id is an error."""
        ids = list(dict.fromkeys(validation.record_id(a) for a in attempt_ids))
        rows = {r["id"]: Attempt(*r) for r in self._q(
            self._ATTEMPTS + f" WHERE a.id IN ({','.join('?' * len(ids))})", ids)}
        missing = [str(a) for a in ids if a not in rows]
        if missing:
            raise WorkbenchError(f"no attempt with id {', '.join(missing)}")
        return [rows[a] for a in ids]

    def delete_attempts(self, attempt_ids, object_id: int | None = None) -> int:
        """Delete attempts by id and refit their pairs, all or nothing: every id must exist (and, with
        `object_id`, belong to that object) before anything is deleted. Returns the number deleted."""
        with self.transaction() as c:
            rows = self.get_attempts(attempt_ids)
            if object_id is not None:
                obj = c.execute("""SELECT o.name, d.name FROM objects o JOIN datasets d ON d.id = o.dataset_id
                                   WHERE o.id = ?""", (object_id,)).fetchone()
                for r in rows:
                    if r.object_id != object_id:
                        raise WorkbenchError(f"attempt {r.id} belongs to {r.dataset}/{r.object}, not "
                                             f"{obj[1]}/{obj[0]}: nothing deleted")
            c.executemany("DELETE FROM attempts WHERE id = ?", [(r.id,) for r in rows])
            for oid, gname in {(r.object_id, r.gripper) for r in rows}:
                # the rest is refitted with the A_tmax of the stored fit: the gripper file may be gone or edited
                stored = c.execute("SELECT a_tmax_mm2 FROM results WHERE object_id = ? AND gripper = ?",
                                   (oid, gname)).fetchone()
                a_tmax = stored[0] if stored and stored[0] is not None else (lambda g=gname: _gripper(g).a_tmax_mm2)
                self._refit(c, oid, gname, a_tmax)
        return len(rows)

    def delete_results(self, object_name: str, gripper_name, dataset: str | None = None) -> int:
        """Delete every attempt and the C_combined of a pair; returns the number of attempts deleted."""
        obj = self.get_object(object_name, dataset)
        gname = _gripper_name(gripper_name)
        with self.transaction() as c:
            n = c.execute("DELETE FROM attempts WHERE object_id = ? AND gripper = ?", (obj.id, gname)).rowcount
            k = c.execute("DELETE FROM results WHERE object_id = ? AND gripper = ?", (obj.id, gname)).rowcount
        if not n and not k:
            raise WorkbenchError(f"object {obj.name!r} has no results for gripper {gname!r}")
        return n

    # -- training sets -------------------------------------------------------------------------------------
    def training_objects(self, gripper, dataset: str | None = None, split: str = "training") -> TrainingSet:
        """The objects of `split` with a C_combined for the gripper, one per geometry: objects with the same
        geometry hash (an exported dataset imported again, a part registered twice) are one object, the first
        registered (oldest dataset, then oldest object) with a C_combined; the copies are dropped, not averaged,
        so a round trip never weighs a geometry twice."""
        from .. import geometry

        gname = _gripper_name(gripper)
        rows = [r for r in self.results(gripper=gname, dataset=dataset)
                if r.split == split and r.c_combined is not None]
        rows.sort(key=lambda r: (r.dataset_id, r.object_id))
        items, seen = [], set()
        for r in rows:
            if r.geometry_hash in seen:
                continue
            seen.add(r.geometry_hash)
            path = self.root / r.geometry_file
            items.append(TrainingObject(r.object, r.category, float(r.c_combined), r.geometry_hash,
                                        functools.partial(geometry.load, path), split))
        return TrainingSet(items, dataset or "all")

    def same_geometry(self, geometry_hash: str) -> list[Object]:
        """Objects whose geometry has this content hash, oldest first."""
        return [Object.from_row(r, self.root) for r in self._q(
            """SELECT o.*, d.name AS dataset FROM objects o JOIN datasets d ON d.id = o.dataset_id
               WHERE o.geometry_hash = ? ORDER BY d.id, o.id""", (geometry_hash,))]

    # -- assessments (workbench.history) --------------------------------------------------------------------
    def add_assessment(self, row: dict, methods: list[dict], geometry_path: str | Path | None = None) -> int:
        """Store one assessment and its methods' answers in one transaction; the part's file is kept under its
        content hash (as objects' are), so the assessment can be reopened after the original has moved."""
        cols = ("created", "operator", "source", "file", "file_name", "geometry_hash", "units", "pose", "gripper",
                "calibration", "dp_bar", "versions", "options", "summary")
        with self.transaction() as c:
            rel = None
            if geometry_path is not None and Path(geometry_path).is_file():
                _, rel = self._store_geometry(Path(geometry_path))
            vals = [row.get(k) for k in cols]
            vals[0] = vals[0] or _now()
            vals[1] = vals[1] or default_operator()
            cur = c.execute(f"INSERT INTO assessments ({', '.join(cols)}, geometry_file) "
                            f"VALUES ({', '.join('?' * len(cols))}, ?)", (*vals, rel))
            aid = int(cur.lastrowid)
            c.executemany("""INSERT INTO assessment_methods (assessment_id, method, c_combined, c_low, c_high, force_n,
                             graspable, decision, error) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                          [(aid, m["method"], m.get("c_combined"), m.get("c_low"), m.get("c_high"), m.get("force_n"),
                            None if m.get("graspable") is None else int(bool(m["graspable"])), m.get("decision"),
                            m.get("error")) for m in methods])
        return aid

    def assessments(self, part: str | None = None, since: str | None = None, geometry_hash: str | None = None,
                    gripper: str | None = None, ids=None) -> list[Assessment]:
        """Assessments, oldest first, each with its `methods`' answers; `part` matches the file name, the
        path as given or the start of the content hash; `since` is an ISO date or time (UTC)."""
        sql, cond, args = "SELECT * FROM assessments", [], []
        if part:
            cond.append("(file_name = ? OR file = ? OR geometry_hash LIKE ?)")
            args += [part, part, part.lower() + "%"]
        if since:
            cond.append("created >= ?")
            args.append(since)
        if geometry_hash:
            cond.append("geometry_hash = ?")
            args.append(geometry_hash)
        if gripper:
            cond.append("gripper = ?")
            args.append(gripper)
        if ids is not None:
            ids = [int(i) for i in ids]
            cond.append(f"id IN ({','.join('?' * len(ids))})" if ids else "0")
            args += ids
        if cond:
            sql += " WHERE " + " AND ".join(cond)
        rows = self._q(sql + " ORDER BY created, id", args)
        answers: dict = {r["id"]: [] for r in rows}
        for i in range(0, len(rows), 500):  # SQLite's bound-parameter limit
            chunk = [r["id"] for r in rows[i:i + 500]]
            for m in self._q(f"""SELECT * FROM assessment_methods WHERE assessment_id IN ({','.join('?' * len(chunk))})
                                 ORDER BY rowid""", chunk):
                answers[m["assessment_id"]].append(MethodAnswer.from_row(m))
        return [Assessment.from_row(r, answers[r["id"]]) for r in rows]

    def get_assessment(self, assessment_id: int) -> Assessment:
        rows = self.assessments(ids=[assessment_id])
        if not rows:
            raise WorkbenchError(f"no assessment with id {assessment_id}")
        return rows[0]

    def measured(self, gripper: str | None = None) -> list[Result]:
        """Every (object, gripper) with a C_combined, for scoring assessments of the same content hash."""
        return [r for r in self.results(gripper=gripper) if r.c_combined is not None]

    # -- upkeep (workbench doctor) -------------------------------------------------------------------------
    def integrity_check(self) -> str:
        """SQLite's integrity check: "ok", or its first complaint."""
        return self._q("PRAGMA integrity_check")[0][0]

    def foreign_key_problems(self) -> list[tuple[str, int, str]]:
        """(table, rowid, referenced table) of every row whose reference is missing."""
        return [(r[0], r[1], r[2]) for r in self._q("PRAGMA foreign_key_check")]

    def checkpoint(self) -> None:
        """Fold the write-ahead log into the database file (after a repair)."""
        self._q("PRAGMA wal_checkpoint(TRUNCATE)")


def geometry_files(conn) -> list[str]:
    """Every geometry file (relative to the workspace) a database refers to: its objects' and, once the
    assessments table exists, the copies of assessed parts. `conn`: a store's or any sqlite3 connection (a
    backup's, read-only)."""
    files = [r[0] for r in conn.execute("SELECT geometry_file FROM objects").fetchall()]
    if conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'assessments'").fetchone():
        files += [r[0] for r in conn.execute("SELECT DISTINCT geometry_file FROM assessments "
                                             "WHERE geometry_file IS NOT NULL").fetchall()]
    return files


def inspect_file(db: Path) -> tuple[str, int, list[str]]:
    """A database file opened read-only, never migrated (a backup): its integrity check, number of objects and
    geometry files. sqlite3.DatabaseError when it is not a database."""
    import sqlite3

    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        ok = con.execute("PRAGMA integrity_check").fetchone()[0]
        n_objects = con.execute("SELECT COUNT(*) FROM objects").fetchone()[0]
        return ok, n_objects, geometry_files(con)
    finally:
        con.close()


def backup_file(src: Path, dst: Path) -> tuple[int, int, list[str]]:
    """SQLite's online backup of the database at `src` into `dst` (a snapshot at one transaction boundary while
    others write): the copy's number of objects and attempts, and its geometry files."""
    import sqlite3

    s, d = sqlite3.connect(src, timeout=30), sqlite3.connect(dst)
    try:
        s.backup(d)
    finally:
        s.close()
    try:
        n_objects = d.execute("SELECT COUNT(*) FROM objects").fetchone()[0]
        n_attempts = d.execute("SELECT COUNT(*) FROM attempts").fetchone()[0]
        return n_objects, n_attempts, geometry_files(d)
    finally:
        d.close()

