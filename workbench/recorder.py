"""What `predict` does with each finished part besides printing it: the history record and, with a report
folder, the part's HTML report and the folder's index. Above both `history` and `report`, so neither imports the
other's batch code (they imported each other while this lived in history)."""

from __future__ import annotations

import sqlite3
import warnings
from pathlib import Path

from .errors import WorkbenchError
from .history import RecordWarning, record


class Recorder:
    """What `predict` does with each finished part besides printing it: record it in the history (unless told
    not to) and, with a report folder, write its HTML report; `finish` writes the folder's index.html. A
    workspace that cannot be written is a warning on stderr, never a lost prediction."""

    def __init__(self, gripper, units: str = "mm", record: bool = True, report_dir=None, warn=None):
        self.gripper, self.units, self.record = gripper, units, record
        self.report_dir = Path(report_dir) if report_dir else None
        self.entries: list[dict] = []
        self._taken: set = set()
        self._store = None
        self._warned = False
        self.warn = warn or (lambda msg: warnings.warn(msg, RecordWarning, stacklevel=3))
        if self.report_dir is not None:
            self.report_dir.mkdir(parents=True, exist_ok=True)

    def add(self, res: dict, source: str) -> None:
        if "error" in res:
            self.entries.append({"file_name": Path(str(res["file"])).name, "report": None, "methods": [],
                                 "error": res["error"]})
            return
        aid = None
        if self.record:
            try:
                if self._store is None:
                    from .store import Store

                    self._store = Store()
                # no --units: the unit the part was read in (the file's, or mm assumed), so a reopen reads the same
                unit = self.units or (res.get("units") or {}).get("unit") or "mm"
                aid = record(res, self.gripper, source, store=self._store, extra={"units": unit})
                res["assessment_id"] = aid
            except (WorkbenchError, OSError, sqlite3.Error) as exc:
                if not self._warned:
                    self.warn(f"assessments not recorded in the history: {exc}")
                    self._warned = True
        if self.report_dir is not None:
            self._report(res, aid)

    def _report(self, res: dict, aid) -> None:
        from . import geometry, report

        name = report.report_name(str(res["file"]), self._taken)
        pm = None
        try:
            geom = geometry.load(res["file"], self.units, approach=(res.get("pose") or {}).get("name") or "+z",
                                 check_pose=False)
            opts = res.get("options") or {}
            from .assess import Options

            pm = report.placement_for(geom, self.gripper, options=Options(opts.get("gate", True),
                                                                           opts.get("conservative", False)))
        except WorkbenchError:
            pass
        report.write_report(res, self.gripper, self.report_dir / name, placement=pm, assessment_id=aid)
        self.entries.append({"file_name": Path(str(res["file"])).name, "report": name, "error": None,
                             "methods": report.method_rows(res, self.gripper, None, None)})

    def finish(self) -> Path | None:
        """Close the store; with a report folder, write its index.html (returned)."""
        if self._store is not None:
            self._store.close()
            self._store = None
        if self.report_dir is None or not self.entries:
            return None
        from . import report

        self.entries.sort(key=lambda e: e["file_name"])
        index = report.write_index(self.entries, self.report_dir / "index.html",
                                   f"Assessments with gripper {self.gripper.name}")
        self.entries = []
        return index
