"""What the method budget's worker processes cost the warm answer (issue 18 item 6), in CPU seconds of the process
and its method workers together (wall time is the machine's load):

    .venv/bin/python benchmarks/bench_budget.py [--repeat 3]     (WORKBENCH_HOME set: that workspace, else a new one)

1. `workbench predict plate.stl` warm (a second run: grids and fits on disk), the command's CPU with its children;
   target 1.5 s.
2. the TUI: re-assess the part with a new Δp in the same app (grids in the workers' memory), CPU of the app and its
   method workers from F5 until every row is filled; target 0.3 s.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import report  # noqa: E402


def _cpu_of(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def predict_cpu_s(part: Path, home: Path) -> float:
    env = dict(os.environ, WORKBENCH_HOME=str(home))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-m", "workbench", "predict", str(part), "--no-record"], env=env, check=True,
                   capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


async def reassess_cpu_s(part: Path, repeat: int) -> list[float]:
    from textual.widgets import DataTable, Input

    from workbench.tui.app import WorkbenchApp

    app = WorkbenchApp()
    out = []
    async with app.run_test(size=(80, 24)) as pilot:
        screen = app.screen
        screen.query_one("#path", Input).value = str(part)
        table = screen.query_one("#methods", DataTable)
        await pilot.press("f5")
        while not (table.row_count and len(screen._predictions) == len(screen._order)):
            await pilot.pause(0.01)
        for k in range(repeat + 1):
            dp = 0.3 - 0.01 * k
            pool = getattr(screen, "_pool", None)
            pids = pool.pids() if pool is not None else []
            c0 = time.process_time() + sum(_cpu_of(p) for p in pids)
            screen.query_one("#dp", Input).value = f"{dp:g}"
            await pilot.press("f5")
            while not (len(screen._predictions) == len(screen._order)
                       and all(abs(p.dp_bar - dp) < 1e-9 for p in screen._predictions.values())):
                await pilot.pause(0.005)
            pids = pool.pids() if pool is not None else []
            if k:  # the first new Δp after the first assessment warms the second worker
                out.append(time.process_time() + sum(_cpu_of(p) for p in pids) - c0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import trimesh

    with tempfile.TemporaryDirectory() as tmp:
        home = Path(os.environ.get("WORKBENCH_HOME") or Path(tmp) / "home")  # a warm workspace saves the first use
        home.mkdir(exist_ok=True)
        os.environ["WORKBENCH_HOME"] = str(home)
        part = Path(tmp) / "plate.stl"
        trimesh.creation.box((200, 200, 10)).export(part)
        predict_cpu_s(part, home)  # first use: dataset, grids, fits
        warm = [predict_cpu_s(part, home) for _ in range(args.repeat)]
        again = asyncio.run(reassess_cpu_s(part, args.repeat))
    report("budget", [
        {"what": "workbench predict plate.stl, warm", "median_s": statistics.median(warm), "best_s": min(warm),
         "target_s": 1.5},
        {"what": "TUI re-assess, new Δp", "median_s": statistics.median(again), "best_s": min(again),
         "target_s": 0.3},
    ])


if __name__ == "__main__":
    main()
