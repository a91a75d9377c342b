"""Gripper configurations: one TOML file per gripper/membrane. A new membrane is a new file, never a code change.

Shipped grippers live in the package (`workbench/grippers/*.toml`); a gripper saved in the workspace
(`$WORKBENCH_HOME/grippers/NAME.toml`) overrides a shipped one of the same name, which is how a calibration is
stored without writing into the installed package.
"""

from __future__ import annotations

import math
import pickle
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from . import forces, leak, workspace
from .atomic import write_text
from .errors import ConfigError

SHIPPED_DIR = Path(__file__).parent / "grippers"


# a change in any of these is another gripper to the part: its C_combined must be measured again, so a calibration
# (fitted on the old one's results) does not carry over to it
PHYSICAL_FIELDS = ("diameter_mm", "porous_diameter_mm", "a_tmax_mm2", "membrane", "granulate", "filling")


def physical_changes(old: "Gripper", new: "Gripper") -> list[str]:
    """The PHYSICAL_FIELDS in which `new` differs from `old` (numbers to 1e-6 relative: a form's rounding is no
    change)."""
    changed = []
    for key in PHYSICAL_FIELDS:
        a, b = getattr(old, key), getattr(new, key)
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            if not math.isclose(a, b, rel_tol=1e-6):
                changed.append(key)
        elif (a or "").strip() != (b or "").strip():
            changed.append(key)
    return changed


@dataclass
class Gripper:
    name: str
    description: str = ""
    diameter_mm: float = 150.0
    porous_diameter_mm: float = 95.0
    a_tmax_mm2: float | None = None  # pi D^2 / 4 unless given
    dp_max_bar: float = 0.42
    threshold_c: float = 0.15  # success threshold on C_combined (paper, 3.3)
    # gating pre-filter (paper 4.6): more open porous area than this and every method answers "not graspable"
    gate_max_porous_permeability: float = 0.10
    # the pump, optional (workbench/leak.py): without it, holes under the porous area reject a part
    pump_flow_m3_h: float | None = None  # suction capacity at 0 bar
    pump_ultimate_vacuum_bar: float | None = None  # where the capacity falls to 0 (linear in between)
    pump_curve: list | None = None  # or [[dp_bar, m3_h], ...], dp rising
    leak_cd: float = 0.61  # orifice discharge coefficient of holes (calibrated from attempts' reached dp)
    membrane: str = ""
    granulate: str = ""
    filling: str = ""
    methods: dict = field(default_factory=dict)  # method name -> calibrated parameters / learned state
    intervals: dict = field(default_factory=dict)  # method name -> {"q_c", "level", "n"}: conformal half-widths
    path: str = ""

    def __post_init__(self):
        if self.a_tmax_mm2 is None:
            self.a_tmax_mm2 = forces.disc_area_mm2(self.diameter_mm)
        self.validate()

    def validate(self) -> None:
        from .validation import gripper_problems

        # the rules live in workbench/validation.py, shared with the CLI, TUI and imports; the pump's in leak.py
        problems = gripper_problems(self) + leak.pump_problems(self)
        if problems:
            raise ConfigError(f"gripper {self.name!r}: " + "; ".join(problems))

    def check_dp(self, dp_bar: float | None) -> float:
        """The pressure difference to use: the maximum by default, else dp_bar within (0, dp_max_bar]."""
        if dp_bar is None:
            return self.dp_max_bar
        if not 0 < dp_bar <= self.dp_max_bar:
            raise ConfigError(f"--dp {dp_bar} is outside (0, {self.dp_max_bar}] bar for gripper {self.name!r}")
        return float(dp_bar)

    def force_n(self, c_combined: float, dp_bar: float | None = None) -> float:
        return forces.force_n(c_combined, self.dp_max_bar if dp_bar is None else dp_bar, self.a_tmax_mm2)

    def calibration(self, method: str) -> dict | None:
        return self.methods.get(method)

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):
            if f.name in ("path",):
                continue
            val = getattr(self, f.name)
            if val is None or val == "" and f.name not in ("description",):
                continue
            out[f.name] = val
        return out

    @classmethod
    def from_dict(cls, data: dict, path: str = "") -> "Gripper":
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"{path or data.get('name')}: unknown gripper field(s): {', '.join(sorted(unknown))}")
        if "name" not in data:
            raise ConfigError(f"{path}: gripper has no name")
        try:
            return cls(**data, path=path)
        except TypeError as exc:
            raise ConfigError(f"{path}: {exc}") from None


# path -> (the file's identity when read, the Gripper it made, pickled): a 55 kB gripper file takes ~9 ms to parse
# and a screen or command reads every file several times; each caller still gets its own object to change
_read: dict[str, tuple[tuple, bytes]] = {}


def _identity(path: Path) -> tuple | None:
    """What says the file is the one read before: inode (a save is an atomic rename, so a new one), time, size."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def load_file(path: str | Path) -> Gripper:
    path = Path(path)
    seen = _identity(path)
    kept = _read.get(str(path))
    if seen is not None and kept is not None and kept[0] == seen:
        return pickle.loads(kept[1])
    g = _parse_file(path)
    if seen is not None:
        _read[str(path)] = (seen, pickle.dumps(g))
    return g


def _parse_file(path: Path) -> Gripper:
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read gripper configuration: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: cannot read gripper configuration: nested too deeply") from None
    data.setdefault("name", path.stem)
    try:
        return Gripper.from_dict(data, str(path))
    except ConfigError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ConfigError(f"{path}: {exc}") from None  # which file is wrong, whatever the problem


def user_dir() -> Path:
    return workspace.subdir("grippers")


def available(errors: list | None = None) -> dict[str, Gripper]:
    """Every gripper by name: shipped ones, overridden by the workspace's. A broken file is skipped (and its
    ConfigError appended to `errors`), so one bad file does not take every other gripper down with it."""
    found: dict[str, Gripper] = {}
    for d in (SHIPPED_DIR, user_dir()):
        for p in sorted(d.glob("*.toml")):
            try:
                g = load_file(p)
            except ConfigError as exc:
                exc.path = p
                if errors is not None:
                    errors.append(exc)
                continue
            found[g.name] = g
    return found


def files_state() -> tuple:
    """Every gripper file as it is on disk now (shipped and the workspace's): equal while none was added, removed or
    changed (what a screen keeps a read gripper by)."""
    return tuple((str(p), _identity(p)) for d in (SHIPPED_DIR, user_dir()) for p in sorted(d.glob("*.toml")))


def get(name: str = "default") -> Gripper:
    if not isinstance(name, str) or not name.strip():
        raise ConfigError("a gripper name cannot be empty (give --gripper NAME; the shipped one is 'default')")
    errors: list = []
    grippers = available(errors)
    for exc in errors:  # the file that would be `name` is broken: say what is wrong with it, never "unknown" and
        # never the shipped gripper of that name in its place (a broken workspace default.toml is not replaced)
        if getattr(exc, "path", None) is not None and exc.path.stem == name:
            raise exc
    if name in grippers:
        return grippers[name]
    raise ConfigError(f"unknown gripper {name!r} (available: {', '.join(sorted(grippers))})")


def training_hint(name: str) -> str:
    """What to do when a gripper has no training objects with measured C_combined (for error messages)."""
    if name == "default":  # the shipped paper-training dataset holds the paper's values for this gripper
        return "run `workbench dataset build paper-training`"
    return (f"register measured results for it: `workbench results add OBJECT --gripper {name} --dp BAR "
            f"--force N`, or the TUI's Register screen")


def save(gripper: Gripper) -> Path:
    """Write the gripper to the workspace atomically (a killed process never leaves half a file)."""
    import tomli_w

    gripper.validate()
    path = user_dir() / f"{gripper.name}.toml"
    write_text(path, tomli_w.dumps(_clean(gripper.to_dict())))
    gripper.path = str(path)
    return path


def _clean(obj):
    """TOML has no null: drop None values, turn tuples into lists."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj
