"""Add scan: another partial scan of the point cloud on the Assess screen, stitched onto the scans before it by the
core's `stitch.stitch_files` (what `workbench predict SCAN... --stitch` runs), then the merged part assessed in its
place. A scan that does not register is refused with its numbers and the part stays as it was; the merged cloud can
be saved as a PLY file (as `--save-merged` writes it: the surface the gripper meets, as assessed).

The set of scans is a plain model (`ScanSet`); the dialog reads and stitches in a thread worker with progress.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Label, ProgressBar, Static

from .common import WorkProgress, error_text, thread_worker, worker_progress


def _same_file(a, b) -> bool:
    return bool(a) and bool(b) and Path(a).expanduser().resolve() == Path(b).expanduser().resolve()


@dataclass(frozen=True)
class ScanSet:
    """The scans one part on screen was stitched from: the first is the reference frame; `registrations` (the
    core's `stitch.Registration`, one per scan, the first the identity) once stitched, with the merged cloud's
    file (`merged_path`, in the workspace) that the Assess screen assesses."""

    paths: tuple[str, ...]
    registrations: tuple = ()
    merged_path: str = ""
    warnings: tuple[str, ...] = ()

    @classmethod
    def for_part(cls, current: "ScanSet | None", part_path: str) -> "ScanSet":
        """The set a new scan joins: the stitched set on screen, else one starting with the part on screen."""
        if current is not None and _same_file(current.merged_path, part_path):
            return current
        return cls((str(part_path),))

    def problem_adding(self, path: str) -> str | None:
        """Why `path` cannot join the set (None when it can)."""
        if not path.strip():
            return "Type the path of another scan of this part."
        p = Path(path.strip()).expanduser()
        if not p.is_file():
            return f"{p}: no such file"
        if any(_same_file(p, q) for q in self.paths):
            return f"{p.name} is already one of this part's scans"
        return None

    def command(self, extra: str = "") -> str:
        """The same stitching on the command line."""
        return "workbench predict " + " ".join(Path(p).name for p in self.paths) + " --stitch" + extra

    def lines(self) -> list[str]:
        """Each scan with its registration's numbers."""
        if not self.registrations:
            return [f"{Path(self.paths[0]).name}: the part on screen (the reference frame)"]
        first = self.registrations[0].source
        out = [f"{first}: the reference frame"]
        for r in self.registrations[1:]:
            out.append(f"{r.source} registered onto the scans before it: fitness {r.fitness:.2f}, inlier RMSE "
                       f"{r.rmse_mm:.2f} mm, {r.points} points, {r.free_space:.0%} where the others saw empty space"
                       + (" (ambiguous: check the merged cloud)" if r.ambiguous else ""))
        return out

    def notes(self, part_path: str) -> list[str]:
        """What the Assess screen says about the part on screen when it is this set's merged cloud."""
        if not self.registrations or not _same_file(self.merged_path, part_path):
            return []
        regs = "; ".join(f"{r.source} fitness {r.fitness:.2f}, RMSE {r.rmse_mm:.2f} mm"
                         + (" (ambiguous)" if r.ambiguous else "") for r in self.registrations[1:])
        return [f"stitched from {len(self.paths)} scans: {regs} (a: add a scan, save merged)"] + list(self.warnings)


def scan_notes(scans: ScanSet | None, part_path: str | None) -> list[str]:
    return scans.notes(part_path) if scans is not None and part_path else []


def merged_file(points) -> Path:
    """The merged cloud in the workspace, named by its content (in the first scan's frame, every point): the part
    the Assess screen then reads like any scan (its approach and top surface applied as for one), and the
    history can reopen."""
    import hashlib

    import numpy as np

    from .. import stitch, workspace

    h = hashlib.sha256(np.ascontiguousarray(points).tobytes()).hexdigest()
    path = workspace.subdir("scans") / f"stitched-{h[:16]}.ply"
    if not path.exists():
        stitch.save_ply(points, path)
    return path


class Stitched(Message):
    def __init__(self, scans: ScanSet):
        super().__init__()
        self.scans = scans


class StitchRefused(Message):
    def __init__(self, problem: str):
        super().__init__()
        self.problem = problem


class MergedSaved(Message):
    def __init__(self, path: str | None, problem: str | None = None, points: int = 0):
        super().__init__()
        self.path, self.problem, self.points = path, problem, points


class AddScanDialog(ModalScreen[ScanSet | None]):
    """Add a scan (Enter), save the merged cloud (ctrl+s), Escape closes (stopping a stitch under way). Dismissed
    with the new ScanSet once a scan registered; a refused one leaves the dialog open with the numbers."""

    DEFAULT_CSS = """
    AddScanDialog .dialog { width: 78; }
    AddScanDialog .form-row Label { width: 13; color: $text-muted; }
    AddScanDialog .form-row Button { margin-left: 1; }
    AddScanDialog #scan-list { margin: 1 0; }
    AddScanDialog #scan-progress { display: none; }
    AddScanDialog #scan-progress.-running { display: block; }
    AddScanDialog #scan-status { height: auto; }
    """
    BINDINGS = [
        Binding("escape", "close", "Close", id="add-scan.close"),
        Binding("ctrl+s", "save", "Save merged", id="add-scan.save"),
    ]

    def __init__(self, scans: ScanSet, units: str | None, assessed_points=None):
        """`units`: what the scans are read in (None: the file's, else mm); `assessed_points`: the merged cloud as
        assessed, when the part on screen is this set's merged cloud (else nothing to save yet)."""
        super().__init__(classes="dialog-screen")
        self.scans, self.units, self.points = scans, units, assessed_points

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog"):
            yield Label("Add a scan of this part", classes="dialog-title")
            yield Static(self._list_text(), id="scan-list")
            with Horizontal(classes="form-row"):
                yield Label("Scan")
                yield Input(placeholder="another scan of this part", id="scan-path",
                            compact=True)
                yield Button("Add", id="add", variant="primary", compact=True)
            yield ProgressBar(id="scan-progress", show_eta=False)
            yield Static("", id="scan-status")
            with Horizontal(classes="form-row"):
                yield Label("Save merged")
                yield Input(placeholder="OUT.ply", id="save-path", compact=True, disabled=self.points is None)
                yield Button("Save", id="save", compact=True, disabled=self.points is None)
            yield Static("Enter: add and stitch · ctrl+s: save merged · Esc: close", classes="dialog-hint")

    def _list_text(self) -> Text:
        text = Text()
        for line in self.scans.lines():
            text.append(f"{line}\n")
        if self.scans.registrations:
            text.append(f"CLI: {self.scans.command(' --save-merged OUT.ply')}", style="dim")
        text.rstrip()
        return text

    def on_mount(self) -> None:
        self.query_one("#scan-path", Input).focus()

    def _status(self, text, style: str = "") -> None:
        self.query_one("#scan-status", Static).update(Text(text, style=style) if isinstance(text, str) else text)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "add":
            self.action_add()
        elif event.button.id == "save":
            self.action_save()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        if event.input.id == "save-path":
            self.action_save()
        else:
            self.action_add()

    # ------------------------------------------------------------------ adding a scan
    def action_add(self) -> None:
        if self.query_one("#scan-progress", ProgressBar).has_class("-running"):
            return  # one stitch at a time
        path = self.query_one("#scan-path", Input).value
        problem = self.scans.problem_adding(path)
        if problem:
            self._status(problem, "bold red")
            return
        paths = self.scans.paths + (str(Path(path.strip()).expanduser()),)
        bar = self.query_one("#scan-progress", ProgressBar)
        bar.add_class("-running")
        bar.update(total=len(paths) - 1, progress=0)
        self._status(f"reading and stitching {len(paths)} scans …", "dim")
        self._stitch(paths, self.units)

    @thread_worker("stitch", ask_before_quit=False)
    def _stitch(self, paths: tuple[str, ...], units: str | None) -> None:
        from .. import stitch
        from ..progress import Cancelled

        try:
            merged, regs, noted, _ = stitch.stitch_files(list(paths), units, False, worker_progress(self, "stitch"))
            path = merged_file(merged)
        except Cancelled:
            return
        except Exception as exc:  # noqa: BLE001 - a scan that does not register (or cannot be read) is a message
            self.post_message(StitchRefused(error_text(exc)))
            return
        self.post_message(Stitched(ScanSet(tuple(paths), tuple(regs), str(path), tuple(noted))))

    def on_work_progress(self, message: WorkProgress) -> None:
        if message.key == "stitch":
            self.query_one("#scan-progress", ProgressBar).update(total=message.total, progress=message.done)
            self._status(f"{message.text} …", "dim")

    def on_stitched(self, message: Stitched) -> None:
        self.dismiss(message.scans)

    def on_stitch_refused(self, message: StitchRefused) -> None:
        self.query_one("#scan-progress", ProgressBar).remove_class("-running")
        text = Text("refused, the part stays as it was: ", style="bold red")
        text.append(message.problem, style="red")
        self._status(text)
        self.query_one("#scan-path", Input).focus()

    # ------------------------------------------------------------------ saving the merged cloud
    def action_save(self) -> None:
        if self.points is None:
            self._status("Nothing to save yet: add a scan first (the part on screen is one scan).", "bold red")
            return
        out = self.query_one("#save-path", Input).value.strip()
        if not out or Path(out).suffix.lower() != ".ply":
            self._status("Save merged: give a file name ending in .ply", "bold red")
            return
        self._save(str(Path(out).expanduser()))

    @thread_worker("stitch-save", ask_before_quit=False)
    def _save(self, out: str) -> None:
        from .. import stitch

        try:
            stitch.save_ply(self.points, out)
        except Exception as exc:  # noqa: BLE001 - a file not written is a message
            self.post_message(MergedSaved(None, error_text(exc)))
            return
        self.post_message(MergedSaved(out, points=len(self.points)))

    def on_merged_saved(self, message: MergedSaved) -> None:
        if message.problem:
            self._status(f"not saved: {message.problem}", "bold red")
        else:
            self._status(f"merged cloud ({message.points} points) written to {message.path}", "green")

    def action_close(self) -> None:
        self.workers.cancel_group(self, "stitch")
        self.dismiss(None)


def open_for(screen, geom, scans: ScanSet | None, part_path: str | None, units: str | None, file_units: str):
    """From the Assess screen: the dialog for the cloud on screen (`geom`), and once a scan registered, the
    merged part assessed in place of the one on screen. Returns the problem when there is no cloud to add to."""
    from textual.widgets import Select

    if geom is None or not part_path:
        return "Add scan: assess a point cloud first; further scans of it are stitched onto it."
    if geom.is_mesh:
        return "Add scan: the part on screen is a mesh; scans to stitch are point clouds."
    current = ScanSet.for_part(scans, part_path)
    points = geom.vertices if current.registrations else None
    read_in = None if units in (None, file_units) else units

    def done(result: ScanSet | None) -> None:
        if result is None:
            return
        screen.scan_set = result
        screen.query_one("#path", Input).value = result.merged_path
        select = screen.query_one("#units", Select)
        if select.value not in (file_units, "mm"):
            select.value = "mm"  # the merged cloud is written in mm whatever the scans were read in
        screen.action_run()

    screen.app.push_screen(AddScanDialog(current, read_in, points), done)
    return None
