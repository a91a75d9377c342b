"""The Register screen's attempts of one (object, gripper): the saved history and the new attempts typed or
loaded from a CSV next to it, checked by the rules the store applies (workbench/validation.py) as they are
entered, and exactly what a save writes. The screen draws this and its workers do the I/O; nothing here reads a
file or the database."""

from __future__ import annotations

from dataclasses import dataclass, replace

from ...errors import WorkbenchError


@dataclass(frozen=True)
class Attempt:
    dp_bar: float
    force_n: float
    saved_id: int | None = None  # the store's id of a saved attempt; None for a new one
    timestamp: str = ""  # a saved attempt's, or a loaded row's own (kept when it is saved)
    operator: str = ""  # likewise; a new attempt without one is saved under the screen's operator
    dp_reached_bar: float | None = None  # the Δp the gauge read, when a loaded row gives it

    @property
    def saved(self) -> bool:
        return self.saved_id is not None


def _number(value, what: str, where: str) -> float:
    from ... import validation

    if isinstance(value, str):
        value = value.strip().replace(",", ".")  # a decimal comma typed in a field
    return validation.as_float(value, what, where)


class DraftAttempts:
    """Saved attempts first (as the store lists them), then the new ones in the order entered. `gripper` (a
    Gripper, or None while none is chosen or its file is unreadable) sets the ranges new attempts are checked
    against; without one only the gripper-free rules apply and the store checks the rest when saving."""

    def __init__(self, gripper=None):
        self.rows: list[Attempt] = []
        self.gripper = gripper
        self._saving: list[Attempt] = []  # new attempts a save is writing now (never saved twice)

    # ------------------------------------------------------------------ views
    @property
    def saved(self) -> list[Attempt]:
        return [a for a in self.rows if a.saved]

    @property
    def new(self) -> list[Attempt]:
        return [a for a in self.rows if not a.saved]

    @property
    def unsaved(self) -> list[Attempt]:
        """New attempts neither saved nor being saved."""
        busy = {id(a) for a in self._saving}
        return [a for a in self.rows if not a.saved and id(a) not in busy]

    @property
    def saving(self) -> bool:
        return bool(self._saving)

    def __len__(self) -> int:
        return len(self.rows)

    # ------------------------------------------------------------------ checking and editing
    def check(self, dp_bar, force_n, where: str = "") -> tuple[float, float]:
        """(Δp, force) as numbers if the store would take them for the gripper, else WorkbenchError with the
        reason: Δp in [MIN_DP_BAR, dp_max_bar], force finite, ≥ 0 and physical for the gripper."""
        from ... import validation

        dp, force = _number(dp_bar, "Δp", where), _number(force_n, "force", where)
        if self.gripper is not None:
            return validation.attempt(dp, force, self.gripper, where)
        at = f"{where}: " if where else ""
        if dp < validation.MIN_DP_BAR:
            raise WorkbenchError(f"{at}Δp = {dp:g} bar must be at least {validation.MIN_DP_BAR:g} bar")
        if force < 0:
            raise WorkbenchError(f"{at}force = {force:g} N must be >= 0")
        return dp, force

    def add(self, dp_bar, force_n) -> Attempt:
        dp, force = self.check(dp_bar, force_n)
        attempt = Attempt(dp, force)
        self.rows.append(attempt)
        return attempt

    def edit(self, index: int, dp_bar, force_n) -> Attempt:
        """A new attempt corrected in place; a saved one is refused (it is deleted and added again)."""
        old = self.rows[index]
        if old.saved:
            raise WorkbenchError("saved attempts are not edited: delete it and add the corrected one")
        dp, force = self.check(dp_bar, force_n)
        self.rows[index] = new = replace(old, dp_bar=dp, force_n=force)
        return new

    def remove(self, index: int) -> Attempt:
        """Drop a new attempt; a saved one is refused (deleting it is the store's, after asking)."""
        if self.rows[index].saved:
            raise WorkbenchError("a saved attempt is deleted from the database, not from the draft")
        return self.rows.pop(index)

    def discard_unsaved(self) -> int:
        dropped = {id(a) for a in self.unsaved}
        self.rows = [a for a in self.rows if id(a) not in dropped]
        return len(dropped)

    def show_saved(self, saved: list[Attempt]) -> None:
        """The history of the (object, gripper) shown, read again: the new attempts stay after it."""
        self.rows = list(saved) + self.new

    # ------------------------------------------------------------------ a results CSV
    def load_rows(self, rows: list[dict], object_name: str | None = None, dataset: str | None = None,
                  gripper_name: str | None = None, where: str = "") -> tuple[int, int, int]:
        """Rows of `results.read_results_csv` as new attempts, all or none: each checked like a typed one, a row
        naming another object, dataset or gripper than the one shown is refused. An attempt already saved (the
        store's rule for imports: same Δp and force, and the same timestamp and operator where the row gives
        them) is skipped, so a file exported from here or by `workbench results export` loads once. Rows of a
        directly known C_combined are left out (the draft holds attempts). Returns (added, skipped, direct)."""
        at = f"{where}: " if where else ""
        checked: list[Attempt] = []
        direct = 0
        for r in rows:
            line = f"{at}line {r.get('line', '?')}"
            for key, shown in (("object", object_name), ("dataset", dataset), ("gripper", gripper_name)):
                value = (r.get(key) or "").strip()
                if value and shown and value != shown:
                    raise WorkbenchError(f"{line}: {key} {value!r} is not {shown!r}, the one shown")
            if (r.get("c_combined") or "").strip():
                if (r.get("dp_bar") or "").strip() or (r.get("force_n") or "").strip():
                    raise WorkbenchError(f"{line}: give dp_bar and force_n, or c_combined, not both")
                direct += 1
                continue
            dp, force = self.check(r.get("dp_bar", ""), r.get("force_n", ""), line)
            reached_text = (r.get("dp_reached_bar") or "").strip()
            reached = _number(reached_text, "reached Δp", line) if reached_text else None
            checked.append(Attempt(dp, force, timestamp=(r.get("timestamp") or "").strip(),
                                   operator=(r.get("operator") or "").strip(), dp_reached_bar=reached))
        fresh = self._not_saved(checked)
        self.rows.extend(fresh)
        return len(fresh), len(checked) - len(fresh), direct

    def _not_saved(self, attempts: list[Attempt]) -> list[Attempt]:
        """`attempts` without those matching a saved one, one to one (a file repeating a value keeps as many
        copies as the history lacks); rows naming their time and operator are matched first."""
        free = list(self.saved)
        keep = [True] * len(attempts)
        order = sorted(range(len(attempts)), key=lambda i: (not attempts[i].timestamp) + (not attempts[i].operator))
        for i in order:
            a = attempts[i]
            for k, s in enumerate(free):
                if (s.dp_bar, s.force_n) == (a.dp_bar, a.force_n) and a.timestamp in ("", s.timestamp) \
                        and a.operator in ("", s.operator):
                    del free[k]
                    keep[i] = False
                    break
        return [a for a, k in zip(attempts, keep) if k]

    # ------------------------------------------------------------------ saving
    def begin_save(self) -> list[Attempt]:
        """The unsaved attempts, now being saved (a second save leaves them out); empty if a save runs."""
        if self._saving:
            return []
        self._saving = self.unsaved
        return list(self._saving)

    def save_done(self) -> None:
        """The attempts being saved are in the store: dropped here (the history, read again, has them);
        attempts entered meanwhile stay unsaved."""
        done = {id(a) for a in self._saving}
        self.rows = [a for a in self.rows if id(a) not in done]
        self._saving = []

    def save_failed(self) -> None:
        self._saving = []

    @staticmethod
    def entries(attempts: list[Attempt], object_name: str, dataset: str, gripper_name: str,
                operator: str) -> list[dict]:
        """What the store's `add_entries` receives for `attempts`: a loaded row keeps its own timestamp and
        operator (a re-exported file then matches the one loaded); the rest are saved now, by `operator`."""
        return [{"object": object_name, "dataset": dataset, "gripper": gripper_name, "dp_bar": a.dp_bar,
                 "force_n": a.force_n, "dp_reached_bar": a.dp_reached_bar, "operator": a.operator or operator,
                 "timestamp": a.timestamp or None, "line": k}
                for k, a in enumerate(attempts, 1)]

    # ------------------------------------------------------------------ the fit
    def fit(self):
        """Eq. 1 over every attempt shown (saved and new) with the gripper's A_tmax; None without attempts.
        Raises WorkbenchError when no gripper is chosen or the attempts cannot be fitted."""
        from ...results import fit_c_combined

        if not self.rows:
            return None
        if self.gripper is None:
            raise WorkbenchError("choose a gripper to fit C_combined")
        return fit_c_combined([a.dp_bar for a in self.rows], [a.force_n for a in self.rows],
                              self.gripper.a_tmax_mm2)
