"""How far per-part intervals could take the decisions, from a `workbench validate --json` result: per method,
the point ceiling (what the point C separates at all), the covering oracle (a perfect residual-scale model:
C ± |own error|), how many parts such an oracle would in addition have to leave uncovered (chosen knowing their
error) to reach issue 13's targets, and what the method's real per-part intervals decided.

    workbench validate --gripper default -m cushion --json > cushion.json
    python benchmarks/decision_oracle.py cushion.json [more.json ...] [--grasp 9 --reject 7]
"""

from __future__ import annotations

import argparse
import json
import math

from workbench.decisions import oracle, uncovered_needed


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--grasp", type=int, default=9, help="target: graspable objects decided grasp")
    ap.add_argument("--reject", type=int, default=7, help="target: ungraspable objects decided reject")
    ap.add_argument("--level", type=float, default=0.9, help="coverage level (parts an interval may miss)")
    a = ap.parse_args(argv)
    print("| method | n (graspable / not) | point ceiling grasp / reject | covering oracle grasp / reject | "
          "parts to leave uncovered for the targets (allowed) | real: grasp / reject, false grasp, coverage |")
    print("| --- | --- | --- | --- | --- | --- |")
    for path in a.files:
        res = json.load(open(path))
        thr = res["threshold_c"]
        for name, m in res["methods"].items():
            rows = m.get("per_object") or []
            if m.get("error") or not rows:
                continue
            n = len([r for r in rows if r.get("predicted_c") is not None])
            allowed = n - math.ceil(a.level * n)
            o = oracle(rows, thr, allowed)
            need = uncovered_needed(o, a.grasp, a.reject)
            d, iv = m.get("decisions") or {}, m.get("intervals") or {}
            real = (f"{d['graspable_grasp']} / {d['ungraspable_reject']}, {d['false_grasps']}, "
                    f"{iv.get('coverage', 0):.0%}" if d.get("n") else "–")
            print(f"| {name}{' (--fast)' if res.get('fast') else ''} | {o['n']} ({o['n_graspable']} / "
                  f"{o['n_ungraspable']}) | {o['point']['grasp']} / {o['point']['reject']} | "
                  f"{o['covering']['grasp']} / {o['covering']['reject']} | "
                  f"{'impossible' if need is None else need} ({allowed}) | {real} |")


if __name__ == "__main__":
    main()
