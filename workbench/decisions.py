"""What an operator does with a part: grasp it, test it with one pull, or reject it.

The three-way decision reads the prediction interval against the gripper's success threshold on C_combined:
`grasp` when the interval's lower end reaches it, `reject` when its upper end stays below it (or the gate closed),
`test` when the interval straddles it, so one test pull settles the part. Without an interval the point value
decides between `grasp` and `reject`.
"""

from __future__ import annotations

from .methods import prediction_field as _get

GRASP, TEST, REJECT = "grasp", "test", "reject"
DECISIONS = (GRASP, TEST, REJECT)


def decide(c: float | None, interval, threshold_c: float, gated: bool = False) -> str | None:
    """The decision for one prediction; None when there is no C to decide on."""
    if c is None:
        return None
    if gated:
        return REJECT
    low, high = (interval if interval is not None else (c, c))
    if low >= threshold_c:
        return GRASP
    if high < threshold_c:
        return REJECT
    return TEST


def recommended_method(gripper, answered=None) -> str | None:
    """The method whose decisions to follow: the one `workbench validate --save-intervals` marked (no false grasp
    in leave-one-out, most parts decided); among `answered` when given, else the best stored decision record."""
    stored = {n: iv for n, iv in (gripper.intervals or {}).items() if isinstance(iv, dict)}
    if answered is not None:
        stored = {n: iv for n, iv in stored.items() if n in answered}
    flagged = [n for n, iv in stored.items() if iv.get("recommended")]
    if flagged:
        return flagged[0]
    safe = [(n, iv["quality"]) for n, iv in stored.items()
            if isinstance(iv.get("quality"), dict) and iv["quality"].get("false_grasps") == 0]
    if not safe:
        return None
    return max(safe, key=lambda nq: (nq[1].get("decided", 0), -nq[1].get("mean_width_c", 1.0)))[0]



def recommend(result: dict, gripper) -> dict | None:
    """The one verdict an operator reads first: the recommended method's decision for this part, with its
    interval, force and why. None when no answered method has a stored decision record (run
    `workbench validate --save-intervals`)."""
    preds = result.get("predictions") or {}
    answered = {n for n, p in preds.items() if not _get(p, "error") and _get(p, "decision")}
    name = recommended_method(gripper, answered)
    if name is None:
        return None
    p = preds[name]
    iv = gripper.intervals[name]
    q = iv.get("quality") or {}
    c, interval, decision = _get(p, "c_combined"), _get(p, "interval"), _get(p, "decision")
    thr = gripper.threshold_c
    gate = (_get(p, "details") or {}).get("gate")
    if gate and not gate.get("passed", True):
        why = f"the porous area is {gate['s_a_permeability_porous']:.0%} open: the gate rejects it"
    elif interval is None:
        why = f"C {c:.3f} {'reaches' if decision == GRASP else 'is below'} the threshold {thr:g} (no interval)"
    elif decision == GRASP:
        why = f"the interval's lower end {interval[0]:.3f} reaches the threshold {thr:g}"
    elif decision == REJECT:
        why = f"the interval's upper end {interval[1]:.3f} is below the threshold {thr:g}"
    else:
        why = f"the interval {interval[0]:.3f}–{interval[1]:.3f} straddles the threshold {thr:g}: one test pull decides"
    record = (f"; recommended: no false grasp in leave-one-out, {q['decided']}/{q['n']} parts decided"
              if q.get("n") else "")
    return {"method": name, "decision": decision, "c_combined": c, "interval": interval,
            "force_n": _get(p, "force_n"), "reason": f"{name}: {why}{record}"}


def oracle(rows, threshold_c: float, uncovered: int = 0) -> dict:
    """The most a symmetric interval around each part's point C could decide (the model family of
    `intervals`: C ± q σ(x)), given leave-one-out rows (`measured_c`, `predicted_c`, `gated`).

    `point`: any interval holding C decides grasp only where C ≥ C_thr and reject only where C < C_thr.
    `covering`: the narrowest interval that still covers the measured value, C ± |C − C_measured| (a perfect
    residual-scale model); no interval that covers every part decides more. `uncovered` parts may in addition
    be left out of their interval (the coverage level allows a few), each chosen knowing it gains a correct
    decision there: what an oracle with both kinds of knowledge reaches. Gated parts are rejected whatever the
    interval (the gate decides them)."""
    thr = threshold_c
    rows = [r for r in rows if r.get("predicted_c") is not None]
    out = {"n": len(rows), "n_graspable": sum(r["measured_c"] >= thr for r in rows)}
    out["n_ungraspable"] = out["n"] - out["n_graspable"]
    point = {GRASP: 0, REJECT: 0}
    covering = {GRASP: 0, REJECT: 0, "false_grasps": 0}
    gain = {GRASP: 0, REJECT: 0}  # parts `test` when covered that their point C decides rightly
    for r in rows:
        c, m, ok = r["predicted_c"], r["measured_c"], r["measured_c"] >= thr
        if r.get("gated"):
            point[REJECT] += not ok
            covering[REJECT] += not ok
            continue
        point[GRASP] += ok and c >= thr
        point[REJECT] += (not ok) and c < thr
        d = decide(c, (c - abs(c - m), c + abs(c - m)), thr)
        if d == GRASP:
            covering[GRASP] += ok
            covering["false_grasps"] += not ok  # never: the lower end is at most the measured value
        elif d == REJECT:
            covering[REJECT] += not ok
        elif ok and c >= thr:
            gain[GRASP] += 1
        elif not ok and c < thr:
            gain[REJECT] += 1
    out["point"] = point
    out["covering"] = covering
    out["gain_if_uncovered"] = gain
    # with k parts left uncovered, spent where they settle the most: grasps and rejects compete for them
    out["uncovered"] = uncovered
    out["best_grasp"] = covering[GRASP] + min(uncovered, gain[GRASP])
    out["best_reject"] = covering[REJECT] + min(uncovered, gain[REJECT])
    return out


def uncovered_needed(o: dict, grasp_target: int, reject_target: int) -> int | None:
    """How many parts an oracle (`oracle`) must leave uncovered to reach both targets; None if it cannot."""
    need_g = max(0, grasp_target - o["covering"][GRASP])
    need_r = max(0, reject_target - o["covering"][REJECT])
    if need_g > o["gain_if_uncovered"][GRASP] or need_r > o["gain_if_uncovered"][REJECT]:
        return None
    return need_g + need_r
