"""One answer per part for the operator: the recommended method's decision, C, interval, force and the Δp a mass
needs, with one sentence of reason; and the number formatting that never contradicts a verdict.

The recommendation is `decisions.recommend(result, gripper)` (the method validation marked); for a gripper without
decision records, the method with the narrowest validated interval (the gripper's split-conformal half-width q_c
comes from every leave-one-out residual, so the narrowest is the best leave-one-out method) among those that
answered.
"""

from __future__ import annotations

import math
import re

from . import forces
from .methods import GATE, SUMMARY, prediction_field as _get

G_M_S2 = 9.81



def _answered(p) -> bool:
    return not _get(p, "error") and _get(p, "c_combined") is not None


def best_loo_method(predictions: dict, gripper) -> str | None:
    """The answered method with the smallest validated interval half-width; None if no answered method has one."""
    scored = [(float(gripper.intervals[name]["q_c"]), name) for name, p in predictions.items()
              if _answered(p) and name in (gripper.intervals or {}) and "q_c" in gripper.intervals[name]]
    return min(scored)[1] if scored else None


def recommend(result: dict, gripper) -> dict | None:
    """The recommendation for an `assess` result: keys method, decision, c_combined, interval, force_n, reason.
    The validated choice (`decisions.recommend`: no false grasp in leave-one-out, most parts decided) where the
    gripper has decision records; else the answered method with the narrowest validated interval."""
    from . import decisions

    rec = decisions.recommend(result, gripper)
    if rec is None:
        preds = result.get("predictions") or {}
        name = best_loo_method(preds, gripper)
        if name is None:
            return None
        p = preds[name]
        rec = {"method": name, "decision": _get(p, "decision"), "c_combined": _get(p, "c_combined"),
               "interval": _get(p, "interval"), "force_n": _get(p, "force_n"), "reason": None}
    rec = dict(rec)
    rec["reason"] = reason(rec["method"], result, gripper, rec.get("reason"))
    return rec


def measured_phrases(details: dict) -> list[str]:
    """What a method measured, from the generic keys of its details (no method is known by name here)."""
    out = []
    gate = details.get(GATE)
    if isinstance(gate, dict) and gate.get("passed") is False:
        return [f"gated: the porous area is {gate.get('s_a_permeability_porous', 0):.0%} open "
                f"(more than {gate.get('max', 0):.0%})"]
    for key, what in (("seal", "seal over {:.0%} of the rim"), ("contact_porous", "contact over {:.0%} of the "
                                                                                    "porous area"),
                      ("s_a_extended", "contact over {:.0%} of the disc"), ("s_porous", "contact over {:.0%} of "
                                                                                         "the porous area")):
        v = details.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(what.format(v))
            break
    for key, what in (("pocket", "pockets {:.0%}"), ("leak_porous", "leaks {:.0%} of the porous area")):
        v = details.get(key)
        if isinstance(v, (int, float)) and v > 0.005:
            out.append(what.format(v))
    top = details.get("top_object")
    if isinstance(top, str):
        near = next((n for n in details.get("neighbours") or [] if n.get("object") == top), None)
        c = f" (C {near['c_combined']:.2f})" if near and near.get("c_combined") is not None else ""
        out.append(f"most similar to {top}{c}")
    if not out and isinstance(details.get(SUMMARY), str):
        out.append(details[SUMMARY])
    return out


def reason(name: str, result: dict, gripper, why: str | None = None) -> str:
    """One sentence: why this method (the core's words when it gave them), what it measured, and how many of the
    other methods agree with its decision."""
    preds = result.get("predictions") or {}
    p = preds.get(name)
    iv = (gripper.intervals or {}).get(name) or {}
    if not why:
        why = f"{name}: best leave-one-out interval (±{float(iv['q_c']):.2f})" if "q_c" in iv else name
    why = why.rstrip(".")
    details = _get(p, "details") or {}
    said = measured_phrases(details)
    decision = _get(p, "decision")
    others = [q for n, q in preds.items() if n != name and _answered(q) and _get(q, "decision")]
    agree = sum(1 for q in others if _get(q, "decision") == decision)
    tail = f"{agree} of {len(others)} others agree" if others else ""
    return "; ".join([why] + said + ([tail] if tail else [])) + "."


# ------------------------------------------------------------------------------------------------ mass and Δp

def required_dp_bar(c_combined: float | None, mass_kg: float, safety: float, gripper) -> float | None:
    """Least Δp that holds mass × g × safety at this C: Δp = m g S / (C A_tmax); inf when C is 0, None without C."""
    if c_combined is None:
        return None
    return float(forces.min_dp_bar(mass_kg, safety, c_combined, gripper.a_tmax_mm2, G_M_S2))


def dp_text(dp_bar: float | None, gripper, short: bool = False) -> str:
    """The required Δp, or why it is refused (above the gripper's Δp_max); `short` fits 6 characters."""
    if dp_bar is None:
        return "–"
    if not math.isfinite(dp_bar):
        return "none" if short else "none holds"
    if dp_bar > gripper.dp_max_bar:
        return "over" if short else f"{dp_bar:.2f}>max"
    return f"{dp_bar:.3f}"


def mass_refused(dp_bar: float | None, gripper) -> bool:
    return dp_bar is not None and (not math.isfinite(dp_bar) or dp_bar > gripper.dp_max_bar)


# ------------------------------------------------------------------------------------------------ numbers

def c_text(value: float | None, threshold: float, decimals: int = 3) -> str:
    """C rounded to `decimals`, with more digits where rounding would put it on the other side of the threshold
    (0.1468 against 0.15 is "0.147", never "0.15" beside a "no")."""
    if value is None or not math.isfinite(value):
        return "–"
    d = decimals
    while d < 6 and (round(value, d) >= threshold) != (value >= threshold):
        d += 1
    return f"{value:.{d}f}"


def interval_text(interval, threshold: float, decimals: int = 2) -> str:
    if not interval:
        return "–"
    return f"{c_text(interval[0], threshold, decimals)}–{c_text(interval[1], threshold, decimals)}"


# ------------------------------------------------------------------------------------------------ warnings

def is_units_warning(text: str) -> bool:
    """A loader's warning that the file's units are probably not the ones read."""
    return "--units" in text or "probably in" in text


def for_tui(text: str) -> str:
    """A loader's warning with its CLI advice turned into the Assess control that fixes it."""
    text = re.sub(r"use --units (\w+) or --units (\w+)", r"set the units box to \1 or \2", text)
    text = re.sub(r"use --units (\w+)", r"set the units box to \1", text)
    text = re.sub(r"--approach (\S+)", r"the approach box: \1", text)
    return text
