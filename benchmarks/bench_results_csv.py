"""`results add --csv` onto as many stored attempts: 5k/10k/20k rows (issue #19: at most 2 s for 20k onto 20k,
linear). Prints a table; run: PYTHONPATH=.:plugins python benchmarks/bench_results_csv.py"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path



def main() -> None:
    import trimesh

    rows = []
    for n in (5_000, 10_000, 20_000):
        home = tempfile.mkdtemp(prefix="bench-results-")
        os.environ["WORKBENCH_HOME"] = home
        from workbench.cli import main as wb_main
        from workbench.store import Store

        part = Path(home) / "plate.stl"
        trimesh.creation.box((200, 200, 10)).export(part)
        with Store() as st:
            st.add_dataset("bench")
            st.add_object("bench", "plate", part)
        for k, name in enumerate(("first.csv", "second.csv")):
            p = Path(home) / name
            lines = ["dp_bar,force_n,operator,timestamp"]
            lines += [f"0.{20 + i % 20},{100 + (i % 97) + k * 0.5},op{i % 7},2026-01-01T00:00:{i % 60:02d}+00:00"
                      for i in range(n)]
            p.write_text("\n".join(lines) + "\n")
        argv = ["results", "add", "plate", "--csv"]
        try:
            wb_main([*argv, str(Path(home) / "first.csv")])
        except SystemExit:
            pass
        t0 = time.perf_counter()
        try:
            wb_main([*argv, str(Path(home) / "second.csv")])
        except SystemExit:
            pass
        rows.append((f"{n} rows onto {n}", time.perf_counter() - t0))
    print(f"{'results add --csv':<24}{'seconds':>10}")
    for what, s in rows:
        print(f"{what:<24}{s:>10.2f}")


if __name__ == "__main__":
    main()
