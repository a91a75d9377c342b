"""The force model of the paper, Eq. 1, with units in the names."""

from __future__ import annotations

import math

N_PER_MM2_PER_BAR = 0.1  # 1 bar = 0.1 MPa = 0.1 N/mm^2


def disc_area_mm2(diameter_mm: float) -> float:
    return math.pi * diameter_mm**2 / 4.0


def force_n(c_combined: float, dp_bar: float, a_tmax_mm2: float) -> float:
    # Eq. 1: F_achievable = C_combined * dp * A_tmax
    return c_combined * dp_bar * N_PER_MM2_PER_BAR * a_tmax_mm2


def c_from_force(force_n_: float, dp_bar: float, a_tmax_mm2: float) -> float:
    return force_n_ / (dp_bar * N_PER_MM2_PER_BAR * a_tmax_mm2)


def min_dp_bar(mass_kg: float, safety: float, c_combined: float, a_tmax_mm2: float, g: float = 9.81) -> float:
    """Least pressure difference that holds a mass with a safety factor: dp = m g S / (C A_tmax)."""
    if c_combined <= 0:
        return math.inf
    return mass_kg * g * safety / (c_combined * N_PER_MM2_PER_BAR * a_tmax_mm2)


G_M_S2 = 9.81
LOAD_CASES = ("vertical", "horizontal")
SAFETY_DEFAULT = 2.0  # porous, rough or oily parts; 1.5 is the usual floor for smooth, dense ones
SAFETY_WARN_BELOW = 1.5


def holding_force_n(mass_kg: float, accel_m_s2: float = 0.0, safety: float = SAFETY_DEFAULT,
                    load_case: str = "vertical", friction: float | None = None) -> float:
    """The force the gripper must hold, as vacuum-cup sizing does it:
    vertical (suction face horizontal, lifted and accelerated along the gripper axis): F = m (g + a) S;
    horizontal (suction face horizontal, accelerated sideways; friction mu carries the shear): F = m (g + a / mu) S.
    """
    if load_case not in LOAD_CASES:
        raise ValueError(f"load case must be one of {', '.join(LOAD_CASES)}")
    if mass_kg <= 0 or safety <= 0 or accel_m_s2 < 0:
        raise ValueError("mass and safety factor must be positive, acceleration not negative")
    if load_case == "vertical":
        return mass_kg * (G_M_S2 + accel_m_s2) * safety
    if friction is None or friction <= 0:
        raise ValueError("the horizontal load case needs --friction MU > 0 (membrane on the part)")
    return mass_kg * (G_M_S2 + accel_m_s2 / friction) * safety


def required_dp_bar(force_required_n: float, c_combined: float | None, a_tmax_mm2: float) -> float:
    """Eq. 1 solved for the pressure difference: dp = F / (C A_tmax); infinite when C is 0 (nothing holds)."""
    if c_combined is None or c_combined <= 0:
        return math.inf
    return force_required_n / (c_combined * N_PER_MM2_PER_BAR * a_tmax_mm2)


def load_check(c_combined: float | None, interval, gripper, force_required_n: float,
               dp_limit_bar: float | None = None) -> dict:
    """The Δp a part needs for a load: from the interval's lower end (what the gripper holds at the interval's
    level) and from the point C; `holds` only when the lower end's Δp is within what the gripper reaches:
    Δp_max, or less where a leak under the porous area limits the pump (`dp_limit_bar`, workbench/leak.py)."""
    a = gripper.a_tmax_mm2
    dp_point = required_dp_bar(force_required_n, c_combined, a)
    low = interval[0] if interval else c_combined
    dp_low = required_dp_bar(force_required_n, low, a)
    dp_max = gripper.dp_max_bar if dp_limit_bar is None else min(gripper.dp_max_bar, dp_limit_bar)
    limit = f"Δp_max {dp_max:g} bar" if dp_limit_bar is None else f"the {dp_max:.3g} bar the pump reaches through the holes"
    if dp_low <= dp_max:
        reason = f"needs {dp_low:.3f} bar at the interval's lower end C {low:.3f} ({limit})"
    elif dp_point <= dp_max:
        reason = (f"refused: the interval's lower end C {low:.3f} needs {_bar(dp_low)} > {limit} "
                  f"(the point C {c_combined:.3f} would need {dp_point:.3f} bar: test it)")
    else:
        reason = f"refused: needs {_bar(dp_point)} even at the point C, above {limit}"
    return {"force_required_n": force_required_n, "dp_required_bar": _finite(dp_low),
            "dp_required_point_bar": _finite(dp_point), "dp_max_bar": dp_max, "holds": bool(dp_low <= dp_max),
            "reason": reason}


def _bar(dp: float) -> str:
    return "infinite Δp (C 0)" if not math.isfinite(dp) else f"{dp:.3f} bar"


def _finite(x: float):
    return x if math.isfinite(x) else None


def load_spec(mass_kg: float, accel_m_s2: float = 0.0, safety: float = SAFETY_DEFAULT, load_case: str = "vertical",
              friction: float | None = None) -> tuple[dict, list[str]]:
    """The checked load options of `predict --mass` as one dict (with the holding force), and warnings."""
    from .errors import WorkbenchError

    if not (mass_kg > 0 and math.isfinite(mass_kg)):
        raise WorkbenchError("--mass must be a positive number of kg")
    if not (accel_m_s2 >= 0 and math.isfinite(accel_m_s2)):
        raise WorkbenchError("--accel must be a number of m/s² >= 0")
    if not (safety >= 1 and math.isfinite(safety)):
        raise WorkbenchError("--safety must be at least 1 (a factor below 1 holds less than the load)")
    if load_case == "horizontal" and not (friction is not None and friction > 0):
        raise WorkbenchError("--load-case horizontal needs --friction MU > 0 (membrane on the part, e.g. 0.5)")
    warnings = []
    if safety < SAFETY_WARN_BELOW:
        warnings.append(f"safety factor {safety:g} is below {SAFETY_WARN_BELOW:g}, the usual floor even for smooth, "
                        f"dense parts (use {SAFETY_DEFAULT:g} for porous, rough or oily ones)")
    force = holding_force_n(mass_kg, accel_m_s2, safety, load_case, friction)
    return ({"mass_kg": mass_kg, "accel_m_s2": accel_m_s2, "safety": safety, "load_case": load_case,
             "friction": friction, "force_required_n": force}, warnings)


def apply_load(predictions: dict, gripper, load: dict) -> None:
    """Each answered prediction (JSON dicts) gains `load`: the Δp it needs for the load, refused above Δp_max."""
    for p in predictions.values():
        if p.get("error") or p.get("c_combined") is None:
            continue
        gate = (p.get("details") or {}).get("gate") or {}
        reached, ungated = gate.get("dp_reached_bar"), gate.get("ungated_c_combined")
        if reached is not None and ungated is not None and gate.get("passed", True) and gate.get("dp_factor"):
            # a leak: C was scaled to the reached Δp; the load needs the part's own C at a Δp the pump can reach
            f = gate["dp_factor"]
            iv = p.get("interval")
            p["load"] = load_check(ungated, [iv[0] / f, iv[1] / f] if iv and f > 0 else None, gripper,
                                   load["force_required_n"], dp_limit_bar=reached)
            continue
        p["load"] = load_check(p["c_combined"], p.get("interval"), gripper, load["force_required_n"])
