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
