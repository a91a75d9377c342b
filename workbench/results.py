"""Experimental results: C_combined from raw pull-off attempts (paper, section 2.2, Eq. 1 and Figure 5)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import forces
from .errors import WorkbenchError


@dataclass(frozen=True)
class FitResult:
    c_combined: float
    r2: float | None  # None when it is undefined (fewer than 2 attempts, or all forces equal)
    se: float | None  # standard error of the slope; None for a single attempt
    n_attempts: int

    def to_dict(self) -> dict:
        return asdict(self)


def fit_c_combined(dp_bar, force_n, a_tmax_mm2: float) -> FitResult:
    """Least-squares slope of F over dp * A_tmax through the origin.

    Eq. 1: F = C_combined * dp * A_tmax, with dp in bar turned into N/mm^2 (1 bar = 0.1 N/mm^2). R^2 is the
    uncentred one of a regression through the origin, 1 - SS_res / sum(F^2), as the model has no intercept; the
    standard error is sqrt(SS_res / (n - 1) / sum(x^2)).
    """
    dp = np.asarray(dp_bar, dtype=float).ravel()
    f = np.asarray(force_n, dtype=float).ravel()
    if dp.shape != f.shape:
        raise WorkbenchError(f"fit: {len(dp)} pressure differences but {len(f)} forces")
    if len(dp) == 0:
        raise WorkbenchError("fit: no attempts")
    if not (np.all(np.isfinite(dp)) and np.all(np.isfinite(f))):
        raise WorkbenchError("fit: pressure differences and forces must be finite numbers")
    if np.any(dp <= 0):
        raise WorkbenchError("fit: every pressure difference must be above 0 bar")
    if not a_tmax_mm2 > 0:
        raise WorkbenchError("fit: A_tmax must be positive")
    x = dp * forces.N_PER_MM2_PER_BAR * a_tmax_mm2  # dp * A_tmax in N
    sxx = float(x @ x)
    if not (sxx > 0 and math.isfinite(sxx)):  # Δp so small (or large) that Δp·A_tmax squared under/overflows
        raise WorkbenchError("fit: the pressure differences are too small to fit C_combined (Δp·A_tmax underflows)")
    c = float(x @ f) / sxx
    n = len(x)
    ss_res = float(np.sum((f - c * x) ** 2))
    ss_tot = float(f @ f)
    r2 = 1.0 - ss_res / ss_tot if n >= 2 and ss_tot > 0 else None
    se = math.sqrt(ss_res / (n - 1) / sxx) if n >= 2 else None
    return FitResult(c, r2, se, n)


# -- CSV files of results ------------------------------------------------------------------------------------
# One header line, then one row per attempt or per directly known value. Columns (case-insensitive; order free):
#   object      object name (optional when the command names the object)
#   dataset     the object's dataset (optional; an export writes it; the command's --dataset overrides it)
#   gripper     gripper name (optional; default: the command's --gripper, else "default")
#   dp_bar      pressure difference in bar (alias: dp)       } a raw attempt
#   force_n     maximum pull-off force in N (alias: force)   }
#   dp_reached_bar  the Δp the gauge read during the attempt (alias: reached; optional, for the leak model)
#   c_combined  a directly known C_combined (alias: c)       - instead of dp_bar/force_n
#   operator    who measured (optional; default: --operator or the login name)
#   timestamp   when (optional ISO 8601; default: now) - kept so an exported file re-imports unchanged
#   source      where a direct C_combined comes from (optional; e.g. "paper"; default: "direct")
# Fields follow RFC 4180: a field holding a comma, a quote or a newline is quoted (exports quote every field), so
# any text round-trips. Lines starting with '#' before the header line are comments; after it every line is data
# (an object named "#3" is a row, never a comment). Blank lines are skipped. A malformed row (an unterminated
# quote, a stray quote, too many values) is refused with its line number; line numbers are the file's.

CSV_ALIASES = {"dp": "dp_bar", "force": "force_n", "reached": "dp_reached_bar", "c": "c_combined", "name": "object"}
CSV_COLUMNS = ("object", "dataset", "gripper", "dp_bar", "force_n", "dp_reached_bar", "c_combined", "operator",
               "timestamp", "source")


def write_csv(path, columns, rows) -> None:
    """Rows (dicts) as a CSV every reader here reads back unchanged: every data field quoted (a name starting
    with '#', holding a comma, quote or newline stays one field); the header's plain column names are not."""
    import csv

    with open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(columns) + "\r\n")
        csv.DictWriter(fh, list(columns), restval="", quoting=csv.QUOTE_ALL).writerows(rows)


def csv_records(path):
    """(line number, values) of each non-blank record of a CSV file, with the '#' comment lines before its
    header left out; a malformed record raises a WorkbenchError with its line."""
    import csv
    from pathlib import Path

    path = Path(path)
    try:
        fh = open(path, newline="", encoding="utf-8-sig")
    except OSError as exc:
        raise WorkbenchError(f"{path}: cannot read: {exc.strerror or exc}") from None
    with fh:
        reader = csv.reader(fh, strict=True)
        header_seen = False
        line = 1
        while True:
            try:
                values = next(reader)
            except StopIteration:
                return
            except UnicodeDecodeError:
                raise WorkbenchError(f"{path}: not UTF-8 text (near line {reader.line_num + 1})") from None
            except csv.Error as exc:
                raise WorkbenchError(f"{path}: line {line}: malformed CSV row: {exc}") from None
            start, line = line, reader.line_num + 1
            if not values or all(not v.strip() for v in values):
                continue
            if not header_seen and values[0].lstrip().startswith("#"):
                continue
            header_seen = True
            yield start, values


def read_results_csv(path) -> list[dict]:
    """Rows of a results CSV as dicts with a `line` number; values are kept as text for the caller to check."""
    records = csv_records(path)
    first = next(records, None)
    if first is None:
        raise WorkbenchError(f"{path}: no header line")
    header_line, header = first
    cols = [CSV_ALIASES.get(c.strip().lower(), c.strip().lower()) for c in header]
    unknown = [c for c in cols if c not in CSV_COLUMNS]
    if unknown:
        raise WorkbenchError(f"{path}: line {header_line}: unknown column(s) {', '.join(unknown)} "
                             f"(known: {', '.join(CSV_COLUMNS)})")
    if not ({"dp_bar", "force_n"} <= set(cols) or "c_combined" in cols):
        raise WorkbenchError(f"{path}: needs columns dp_bar and force_n, or c_combined")
    out = []
    for number, values in records:
        if len(values) > len(cols):
            raise WorkbenchError(f"{path}: line {number}: {len(values)} values for {len(cols)} columns")
        row = dict(zip(cols, [v.strip() for v in values] + [""] * (len(cols) - len(values))))
        row["line"] = number
        out.append(row)
    return out


def parse_number(text: str, what: str, where: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        raise WorkbenchError(f"{where}: {what} {text!r} is not a number") from None
