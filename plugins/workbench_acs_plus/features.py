"""Per-cell extensions of the analytical contact score (paper 4.3-4.5), counted for many cut-off diameters at once.

For one grid (prepared by `workbench_acs.contact.prepare`, i.e. the disc of the gripper's diameter) and one
(Z_grasp, width, Z_comb) this counts, per cut-off diameter, cumulatively over radius as acs does:

* `contact`: the contact cells of acs (steps IV-VI); with a graded width w > 0 the segments are formed from cells
  with roughness <= Z_grasp + 3 w (so a steep flank can join) and each contact cell counts with its graded
  graspability g_w(roughness) (4.5), else 1;
* `pocket`: enclosed pockets (4.3): cells inside the disc that are not contact but are enclosed by the contact
  area: holes of the contact mask, found by flooding the non-contact cells 4-connected from outside the disc
  (the contact is 8-connected: the membrane is continuous between diagonal cells, so air cannot pass there); a
  hole holding a permeable cell (a through-hole, or the part's outline) leaks and is not a pocket;
* the same two restricted to the porous area (4.4), a disc of the gripper's porous diameter; and n_total for
  both zones.
"""

from __future__ import annotations

import math

import numpy as np

from workbench import lazy
from workbench_acs import contact

ndimage = lazy.module("scipy.ndimage")  # imported on first use: every command loads this plugin
erfc = lazy.function("scipy.special", "erfc")

COUNT_KINDS = ("contact", "graded", "pocket")
_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)  # ndimage.generate_binary_structure(2, 1)
GRADE_REACH = 3.0  # a cell with roughness > Z_grasp + 3 w has g < 0.0014: it is left out of the segments


def graded_graspability(roughness_mm: np.ndarray, z_grasp_mm: float, width_mm: float) -> np.ndarray:
    """4.5: g_w(r) = P(r <= Z_grasp + N(0, w)) = 0.5 erfc((r - Z_grasp) / (w sqrt 2)), a smooth, monotone
    decreasing step; w = 0 is the binary rule (r <= Z_grasp: 1, else 0). Infinite roughness (permeable) gives 0."""
    r = np.asarray(roughness_mm, float)
    if width_mm <= 0:
        return (r <= z_grasp_mm).astype(float)
    with np.errstate(invalid="ignore"):
        g = 0.5 * erfc((r - z_grasp_mm) / (width_mm * math.sqrt(2.0)))
    return np.where(np.isfinite(r), g, 0.0)


def pockets(contact_mask: np.ndarray, permeable: np.ndarray, disc: np.ndarray) -> np.ndarray:
    """4.3: the non-contact cells of `disc` enclosed by the contact (not reachable, 4-connected through non-contact
    cells, from outside the disc), without the enclosed holes that hold a permeable cell (they leak)."""
    contact_mask = contact_mask & disc
    holes = ndimage.binary_fill_holes(contact_mask, structure=_CROSS) & ~contact_mask
    if not holes.any():
        return holes
    labels, n = ndimage.label(holes, structure=_CROSS)
    leaky = np.zeros(n + 1, bool)
    leaky[labels[holes & permeable]] = True
    leaky[0] = True
    return ~leaky[labels]


def counts_table(prep: contact.Prepared, z_grasp_mm: float, width_mm: float, z_comb_mm, porous_diameter_mm: float,
                 connectivity: int = 8, combine: str = "top") -> dict:
    """Counts for every Z_comb and every diameter of `prep`: arrays (len(z_comb), n_diameters) per kind in
    COUNT_KINDS, the porous-zone counts (len(z_comb),) as `<kind>_porous`, and `total` (n_diameters,) and
    `total_porous` (scalar)."""
    z_comb_mm = np.atleast_1d(np.asarray(z_comb_mm, float))
    nd = len(prep.diameters_mm)
    threshold = z_grasp_mm + GRADE_REACH * width_mm if width_mm > 0 else z_grasp_mm
    labels, maxima = contact.segments(prep, float(threshold), connectivity)
    region = prep.region
    r = prep.radius_mm[region]
    porous = r <= porous_diameter_mm / 2 + contact.EPS_MM
    permeable_all = ~np.isfinite(prep.height_mm)
    grade = graded_graspability(prep.roughness_mm[region], z_grasp_mm, width_mm)
    out = {k: np.zeros((len(z_comb_mm), nd)) for k in COUNT_KINDS}
    out.update({f"{k}_porous": np.zeros(len(z_comb_mm)) for k in COUNT_KINDS})
    disc = region.copy()
    for j, zc in enumerate(z_comb_mm):
        keep = np.concatenate([[False], contact.contact_segments(maxima, float(zc), combine)])
        c = keep[labels]
        c2d = np.zeros(region.shape, bool)
        c2d[region] = c
        pk = pockets(c2d, permeable_all, disc)[region]
        for kind, weights in (("contact", c.astype(float)), ("graded", np.where(c, grade, 0.0)),
                              ("pocket", pk.astype(float))):
            out[kind][j] = np.cumsum(np.bincount(prep.bin_index, weights=weights, minlength=nd + 1)[:nd])
            out[f"{kind}_porous"][j] = float(weights[porous].sum())
    out["total"] = prep.total_by_diameter.astype(float)
    out["total_porous"] = float(porous.sum())
    return out


# --------------------------------------------------------------------------------------------------- features
def _ratio(a, b):
    return np.where(b > 0, a / np.maximum(b, 1e-12), 0.0)


def feature_values(counts: dict, name: str, graded: bool):
    """One feature from counts (any leading shape; `total` broadcasts over the diameter axis, porous counts are
    given with a trailing length-1 axis)."""
    ck = "graded" if graded else "contact"
    t, tp = counts["total"], counts["total_porous"]
    if name == "s":  # Eq. 3 (graded: the graded contact)
        return _ratio(counts[ck], t)
    if name == "s_porous":  # 4.4: contact fraction under the porous area
        return _ratio(counts[f"{ck}_porous"] + 0 * counts[ck], tp + 0 * t)
    if name == "s_rim":  # 4.4: contact fraction on the rim, porous diameter < r <= D/2
        return _ratio(counts[ck] - counts[f"{ck}_porous"], t - tp)
    if name == "pocket":  # 4.3: enclosed pocket fraction of the disc
        return _ratio(counts["pocket"], t)
    if name == "pocket_porous":
        return _ratio(counts["pocket_porous"] + 0 * counts["pocket"], tp + 0 * t)
    if name == "pocket_rim":
        return _ratio(counts["pocket"] - counts["pocket_porous"], t - tp)
    raise ValueError(f"unknown feature {name!r}")


FEATURES = ("s", "s_porous", "s_rim", "pocket", "pocket_porous", "pocket_rim")
