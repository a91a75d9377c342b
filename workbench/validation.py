"""Input rules at the boundary, in one place: the CLI, the TUI, file imports and gripper files all check values
here before anything is stored or fitted, so a value that would poison a fit (an infinite force, a Δp of 1e-200,
a negative interval half-width, a boolean read as 1 mm) is refused with a one-line reason.

Each check returns the cleaned value or raises a WorkbenchError (ConfigError for gripper files) whose message
starts with `where` when one is given (a row number, a file).
"""

from __future__ import annotations

import math

from . import forces
from .errors import ConfigError, WorkbenchError

MAX_ID = 2**63 - 1  # SQLite's INTEGER range: a larger id can name no row
# below 1 mbar no vacuum gripper holds a part measurably, and Δp·A_tmax underflows the fit well before 1e-200
MIN_DP_BAR = 1e-3
# a pull-off force above 10x Δp_max·A_tmax (C_combined = 10 at full vacuum) is a typo or a unit slip, never a grasp
FORCE_FACTOR = 10.0


def _at(where: str) -> str:
    return f"{where}: " if where else ""


def is_number(value) -> bool:
    """An int or a float, never a boolean (TOML's `true` is not 1 mm)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def as_float(value, what: str, where: str = "", unit: str = "") -> float:
    """A finite float from a number or its text; booleans and NaN/inf are refused."""
    if isinstance(value, bool):
        raise WorkbenchError(f"{_at(where)}{what} must be a number, not {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise WorkbenchError(f"{_at(where)}{what} {value!r} is not a number") from None
    if not math.isfinite(x):
        raise WorkbenchError(f"{_at(where)}{what} = {x:g}{' ' + unit if unit else ''} must be a finite number")
    return x


def max_force_n(gripper) -> float:
    """The most force an attempt of this gripper may claim: FORCE_FACTOR x Δp_max·A_tmax."""
    return FORCE_FACTOR * forces.force_n(1.0, gripper.dp_max_bar, gripper.a_tmax_mm2)


def attempt(dp_bar, force_n, gripper, where: str = "") -> tuple[float, float]:
    """A raw pull-off attempt: Δp in [MIN_DP_BAR, dp_max_bar] bar, force finite, >= 0 N (a part that was not
    held is a 0 N attempt, a real measurement) and below FORCE_FACTOR x Δp_max·A_tmax."""
    dp = as_float(dp_bar, "Δp", where, "bar")
    force = as_float(force_n, "force", where, "N")
    top = max_force_n(gripper)
    if MIN_DP_BAR <= dp <= gripper.dp_max_bar and 0 <= force < top:
        return dp, force  # the common case, without building a message
    if not MIN_DP_BAR <= dp <= gripper.dp_max_bar:
        raise WorkbenchError(f"{_at(where)}Δp = {dp:g} bar is outside [{MIN_DP_BAR:g}, {gripper.dp_max_bar:g}] bar, "
                             f"the range of gripper {gripper.name!r}")
    if force < 0:
        raise WorkbenchError(f"{_at(where)}force = {force:g} N must be >= 0")
    if force >= top:
        raise WorkbenchError(f"{_at(where)}force = {force:g} N is not physical for gripper {gripper.name!r}: it must "
                             f"stay below {FORCE_FACTOR:g} x Δp_max·A_tmax = {top:.4g} N (a unit slip?)")
    return dp, force


def c_combined(value, where: str = "", what: str = "C_combined") -> float:
    """A directly known C_combined: a finite number in [0, 1] (paper, section 2.2)."""
    c = as_float(value, what, where)
    if not 0 <= c <= 1:
        raise WorkbenchError(f"{_at(where)}{what} = {c:g} must lie in [0, 1] (paper, section 2.2)")
    return c


def fitted_c(value: float, where: str = "") -> float:
    """A fitted C_combined is stored only when finite."""
    if value is None or not math.isfinite(value):
        raise WorkbenchError(f"{_at(where)}the fitted C_combined is not a finite number ({value}); check the attempts")
    return float(value)


def record_id(value, what: str = "attempt id") -> int:
    """A database id: an integer in [1, 2^63 - 1]."""
    if isinstance(value, bool):
        raise WorkbenchError(f"{what} must be a whole number, not {value!r}")
    try:
        i = int(value)
    except (TypeError, ValueError, OverflowError):
        raise WorkbenchError(f"{what} {value!r} is not a whole number") from None
    if not 1 <= i <= MAX_ID:
        raise WorkbenchError(f"{what} {i} is out of range (1 to {MAX_ID})")
    return i


def name(value, what: str = "name") -> str:
    """A name (object, dataset, gripper, operator): text, stripped, not empty, without NUL characters."""
    if not isinstance(value, str):
        raise WorkbenchError(f"{what} must be text, not {value!r}")
    s = value.strip()
    if not s:
        raise WorkbenchError(f"{what} cannot be empty")
    if "\x00" in s:
        raise WorkbenchError(f"{what} {s[:40]!r} contains a NUL character")
    return s


def text(value, what: str = "text") -> str:
    """Free text (operator, notes, source): stripped, without NUL characters; may be empty."""
    s = "" if value is None else str(value).strip()
    if "\x00" in s:
        raise WorkbenchError(f"{what} {s[:40]!r} contains a NUL character")
    return s


# -- gripper files -------------------------------------------------------------------------------------------
POSITIVE_FIELDS = ("diameter_mm", "porous_diameter_mm", "a_tmax_mm2", "dp_max_bar")
UNIT_FIELDS = ("threshold_c", "gate_max_porous_permeability")  # in [0, 1]
TEXT_FIELDS = ("description", "membrane", "granulate", "filling")


def gripper_problems(g) -> list[str]:
    """What is wrong with a gripper's fields (empty when nothing): numbers typed (not booleans) and ranged,
    `methods` and `intervals` tables of tables, interval half-widths >= 0."""
    problems = []
    if not isinstance(g.name, str) or not g.name or not all(ch.isalnum() or ch in "-_." for ch in g.name):
        problems.append("name must be non-empty letters, digits, '-', '_' or '.'")
    for key in POSITIVE_FIELDS:
        val = getattr(g, key)
        if not is_number(val) or not math.isfinite(val) or val <= 0:
            problems.append(f"{key} must be a positive number, not {val!r}")
    if not problems and g.porous_diameter_mm > g.diameter_mm:
        problems.append("porous_diameter_mm cannot exceed diameter_mm")
    for key in UNIT_FIELDS:
        val = getattr(g, key)
        if not is_number(val) or not 0 <= val <= 1:
            problems.append(f"{key} must be a number in [0, 1], not {val!r}")
    for key in TEXT_FIELDS:
        if not isinstance(getattr(g, key), str):
            problems.append(f"{key} must be text")
    for key in ("methods", "intervals"):
        table = getattr(g, key)
        if not isinstance(table, dict):
            problems.append(f"{key} must be a table (one [{key}.NAME] per method), not {table!r}")
            continue
        for method, entry in table.items():
            if not isinstance(entry, dict):
                problems.append(f"{key}.{method} must be a table, not {entry!r}")
    if isinstance(g.intervals, dict):
        for method, iv in g.intervals.items():
            if isinstance(iv, dict):
                problems.extend(interval_problems(method, iv))
    return problems


def interval_problems(method: str, iv: dict) -> list[str]:
    """An interval entry: q_c a finite half-width >= 0, level in (0, 1), n a count >= 0."""
    out = []
    q = iv.get("q_c")
    if q is not None and not (is_number(q) and math.isfinite(q) and q >= 0):
        out.append(f"intervals.{method}.q_c must be a half-width >= 0, not {q!r}")
    level = iv.get("level")
    if level is not None and not (is_number(level) and 0 < level < 1):
        out.append(f"intervals.{method}.level must be in (0, 1), not {level!r}")
    n = iv.get("n")
    if n is not None and not (isinstance(n, int) and not isinstance(n, bool) and n >= 0):
        out.append(f"intervals.{method}.n must be a count >= 0, not {n!r}")
    return out


def check_gripper(g) -> None:
    problems = gripper_problems(g)
    if problems:
        raise ConfigError(f"gripper {g.name!r}: " + "; ".join(problems))
