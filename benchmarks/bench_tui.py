"""The TUI's speed targets (issues 6 and 15): the first screen under 2 s after launch; the first verdict in a fresh
workspace under 5 s; re-assessing a part whose grid is cached under 0.3 s.
Each is timed from F5, sent as a terminal sends it, to every method's row filled and the next frame composed
(Pilot's own key press would add its wait for the whole process to go quiet).

    .venv/bin/python benchmarks/bench_tui.py [--repeat 3] [--skip-assess]

1. launch → first screen: the real `workbench` in an 80 × 24 pseudo-terminal until the top bar is drawn, next to
   `workbench --version` (the CLI and plugin imports alone, which the TUI cannot avoid).
2. assess a part with every registered method in a fresh workspace (first use: the paper-training dataset is built
   and methods that need training are fitted), then assess it again in a new app (the part is read again, its
   grids come from the disk cache; F5 once the method workers the screen starts as it opens are up, as after a
   typed path) and with a new Δp (grids from memory).

Wall seconds, and CPU seconds (cpu_s) of the app, its method workers and the server that starts them: on a shared
machine the wall is the machine's load, the CPU is the work.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402


def first_screen_s(home: Path) -> float:
    import pexpect

    env = dict(os.environ, WORKBENCH_HOME=str(home), TERM="xterm-256color")
    t0 = time.perf_counter()
    child = pexpect.spawn(sys.executable, ["-m", "workbench"], env=env, dimensions=(24, 80), encoding="utf-8",
                          codec_errors="replace", timeout=60)
    child.expect("gripper")
    elapsed = time.perf_counter() - t0
    child.sendcontrol("q")
    child.expect(pexpect.EOF)
    child.close()
    return elapsed


def cli_only_s(home: Path) -> float:
    env = dict(os.environ, WORKBENCH_HOME=str(home))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "workbench", "--version"], env=env, check=True, capture_output=True)
    return time.perf_counter() - t0


def _cpu_of(pid: int | None) -> float:
    """CPU seconds (user + system) of a live process so far; 0 once it has gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, TypeError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_now(screen) -> float:
    """CPU seconds of this process, its method workers and the server that starts them clean (workbench.budget)."""
    from multiprocessing import forkserver

    pool = getattr(screen, "_pool", None)
    pids = pool.pids() if pool is not None else []
    server = getattr(forkserver._forkserver, "_forkserver_pid", None)
    return time.process_time() + sum(_cpu_of(p) for p in [*pids, server])


def _f5(app) -> None:
    """F5 as a terminal sends it: a key event into the app's driver, handled by its bindings as a real key is.
    (Pilot's `press` also waits until the whole process has gone quiet, 40 ms at least and up to seconds while the
    methods' results come in: a test harness's wait, not the operator's.)"""
    from textual import events

    key = events.Key("f5", None)
    key.set_sender(app)
    app._driver.send_message(key)


async def _answered(app, done, timeout_s: float = 60.0) -> None:
    """Until `done()` holds (every row filled) and the screen's next frame after that has been composed (what a
    terminal would be sent: the test driver is headless, so nothing is written)."""
    frames = []
    real_display = app._display

    def display(screen, renderable) -> None:
        frames.append(time.perf_counter())
        real_display(screen, renderable)

    app._display = display
    try:
        end = time.perf_counter() + timeout_s
        while not done():
            if time.perf_counter() > end:
                raise TimeoutError("the methods did not all answer")
            await asyncio.sleep(0.002)
        filled = time.perf_counter()
        while not (frames and frames[-1] > filled) and time.perf_counter() < filled + 0.5:
            await asyncio.sleep(0.002)
    finally:
        app._display = real_display


async def assess_s(part: Path, dp: str | None = None, app=None, typed: bool = False) -> tuple[float, object, dict]:
    """Seconds from F5 to every method's row filled and drawn; (seconds, app, predictions). The screen gets the
    CPU seconds of each (`cpu_s`, `dp_again_cpu_s`): of the app, its method workers and their server (a worker that
    ended meanwhile, replaced, is not counted). `typed`: F5 once the method workers the screen starts as it opens
    are up, as after an operator has typed a path (a second or more); else at once."""
    from textual.widgets import DataTable, Input

    from workbench.tui.app import WorkbenchApp

    app = app or WorkbenchApp()
    async with app.run_test(size=(80, 24)) as pilot:
        screen = app.screen
        screen.query_one("#path", Input).value = str(part)
        if dp:
            screen.query_one("#dp", Input).value = dp
        table = screen.query_one("#methods", DataTable)
        await pilot.pause()
        while typed and not (screen._pool is not None and len(screen._pool.pids()) == screen.POOL_WORKERS):
            await asyncio.sleep(0.01)
        c0 = cpu_now(screen)
        t0 = time.perf_counter()
        _f5(app)
        screen.first_verdict_s = None  # the first method to answer with a C (and so a verdict)

        def all_rows() -> bool:
            if screen.first_verdict_s is None and any(p.c_combined is not None for p in screen._predictions.values()):
                screen.first_verdict_s = time.perf_counter() - t0
            return bool(table.row_count and screen._order and len(screen._predictions) == len(screen._order))

        await _answered(app, all_rows, timeout_s=600.0)
        elapsed = time.perf_counter() - t0
        screen.cpu_s = cpu_now(screen) - c0
        if screen.first_verdict_s is None:
            screen.first_verdict_s = elapsed
        if dp is None:  # the same app again with another Δp: grids from memory
            screen.query_one("#dp", Input).value = "0.3"
            await pilot.pause()
            c1 = cpu_now(screen)
            t1 = time.perf_counter()
            _f5(app)
            await _answered(app, lambda: len(screen._predictions) == len(screen._order)
                            and all(p.dp_bar == 0.3 for p in screen._predictions.values()))
            screen.dp_again_s = time.perf_counter() - t1
            screen.dp_again_cpu_s = cpu_now(screen) - c1
        return elapsed, screen, dict(screen._predictions)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-assess", action="store_true", help="only the launch times")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        home = Path(tmp) / "home"
        home.mkdir()
        launch = [first_screen_s(home) for _ in range(args.repeat)]
        cli = [cli_only_s(home) for _ in range(args.repeat)]
        rows.append({"what": "launch → first screen (pty 80×24)", "median_s": statistics.median(launch),
                     "best_s": min(launch), "cpu_s": "-", "target_s": 2.0})
        rows.append({"what": "  of which `workbench --version` (CLI + plugins)", "median_s": statistics.median(cli),
                     "best_s": min(cli), "cpu_s": "-", "target_s": "-"})
        if not args.skip_assess:
            import trimesh

            os.environ["WORKBENCH_HOME"] = str(home)
            part = Path(tmp) / "plate.stl"
            trimesh.creation.box((200, 200, 10)).export(part)
            first, screen, preds = asyncio.run(assess_s(part))
            rows.append({"what": "first verdict, fresh workspace (a calibrated method's C)",
                         "median_s": screen.first_verdict_s, "best_s": screen.first_verdict_s, "cpu_s": "-",
                         "target_s": 5.0})
            rows.append({"what": f"first assess, {len(preds)} methods (first use: dataset + fits)",
                         "median_s": first, "best_s": first, "cpu_s": screen.cpu_s, "target_s": "-"})
            again, dp_again, again_cpu, dp_cpu = [], [], [], []
            for _ in range(args.repeat):
                s, screen, preds = asyncio.run(assess_s(part, typed=True))
                again.append(s)
                dp_again.append(screen.dp_again_s)
                again_cpu.append(screen.cpu_s)
                dp_cpu.append(screen.dp_again_cpu_s)
            rows.append({"what": "re-assess, new app (grids from disk cache, path typed)", "median_s": statistics.median(again),
                         "best_s": min(again), "cpu_s": statistics.median(again_cpu), "target_s": 0.3})
            rows.append({"what": "re-assess, new Δp (grids in memory)", "median_s": statistics.median(dp_again),
                         "best_s": min(dp_again), "cpu_s": statistics.median(dp_cpu), "target_s": 0.3})
            for name, p in preds.items():
                rows.append({"what": f"  {name}", "median_s": p.seconds, "best_s": p.seconds, "cpu_s": "-",
                             "target_s": "error: " + p.error[:40] if p.error else "-"})
        rows.append({"what": f"load average at the end: {os.getloadavg()[0]:.1f}", "median_s": "-", "best_s": "-",
                     "cpu_s": "-", "target_s": "-"})
    report("bench_tui", rows)


if __name__ == "__main__":
    main()
