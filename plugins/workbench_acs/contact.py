"""Steps IV-VII of the analytical contact score (paper 3.1.3) on a `HeightGrid`, for many diameters at once.

The segmentation (steps IV-VI) is done once per (grid, Z_grasp, Z_comb_segments) inside the disc of the largest
diameter of interest; every smaller cut-off diameter (step VII) is then a cumulative histogram of the contact and
total cells over radius, so a sweep of 1001 diameters costs one `bincount`, not 1001 segmentations.

Choices the paper leaves open (docs/methods.md explains each):
* roughness (step IV) is the sum of |dz| to the 8 neighbours; a neighbour that is permeable or outside the grid has
  no height and is skipped, and the sum is scaled by 8 / (neighbours with a height), so a cell at a border or next
  to a hole is judged by the same "8 x mean difference" as any other; a cell with no neighbour at all has roughness 0;
* permeable cells are never graspable and never contact;
* segments (step V) are 8-connected by default (`connectivity=4` is available);
* combination (step VI), mode "top": every segment whose maximum height lies within Z_comb of the highest segment's
  maximum joins the contact area (no chaining); mode "chain": segments sorted by maximum height join while each
  gap to the next is at most Z_comb;
* only cells inside the disc of the largest diameter take part in the segmentation: the gripper cannot touch what
  lies beyond its diameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench import lazy
from workbench.cache import grid_memo
from workbench.grid import HeightGrid

ndimage = lazy.module("scipy.ndimage")  # imported on first use: every command loads this plugin

EPS_MM = 1e-9  # the same tolerance as HeightGrid.cut: a cell centre on the circle is inside

_NEIGHBOURS_8 = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
# ndimage.generate_binary_structure(2, 1) and (2, 2), written out so that loading the plugin imports no scipy
_STRUCTURE = {4: np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool), 8: np.ones((3, 3), bool)}
COMBINE_MODES = ("top", "chain")


def diameters_mm(d_min_mm: float, d_max_mm: float, step_mm: float) -> np.ndarray:
    """The cut-off diameters of the sweep, rounded so that the same diameter is the same float everywhere."""
    n = int(round((d_max_mm - d_min_mm) / step_mm)) + 1
    return np.round(d_min_mm + step_mm * np.arange(n), 6)


def roughness_mm(height_mm: np.ndarray) -> np.ndarray:
    """Step IV: per cell the sum of |dz| to its 8 neighbours, skipping neighbours without a height, scaled to 8."""
    h = np.asarray(height_mm, float)
    ny, nx = h.shape
    padded = np.full((ny + 2, nx + 2), np.nan)
    padded[1:-1, 1:-1] = h
    total = np.zeros_like(h)
    n = np.zeros(h.shape, np.int8)
    for dy, dx in _NEIGHBOURS_8:
        nb = padded[1 + dy : 1 + dy + ny, 1 + dx : 1 + dx + nx]
        diff = np.abs(h - nb)
        ok = np.isfinite(diff)
        total += np.where(ok, diff, 0.0)
        n += ok
    return scale_to_8(total, n, h)


def scale_to_8(total: np.ndarray, n: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The sum of |dz| over the neighbours with a height, scaled to 8 neighbours; a permeable cell is never
    graspable (infinite roughness)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(n > 0, total * 8.0 / np.maximum(n, 1), 0.0)
    out[~np.isfinite(h)] = np.inf  # a permeable cell has no height: never graspable
    return out


@dataclass
class Prepared:
    """A grid cut to the analysis window, with everything that does not depend on Z_grasp or Z_comb."""

    height_mm: np.ndarray  # (ny, nx), NaN where permeable
    roughness_mm: np.ndarray
    segmentable: np.ndarray  # cells that take part in the segmentation (steps IV-VI)
    region: np.ndarray  # cells whose centres lie in the disc of the largest diameter (step VII counts these)
    radius_mm: np.ndarray
    diameters_mm: np.ndarray
    bin_index: np.ndarray  # per region cell: first diameter index whose disc holds it
    total_by_diameter: np.ndarray  # n_total per diameter (Eq. 3's denominator)
    grid: HeightGrid  # the cut grid the arrays above belong to


SEGMENT_REGIONS = ("disc", "part")


def prepare(grid: HeightGrid, diameters: np.ndarray, region_diameter_mm: float | None = None,
            segment_region: str = "disc", keep: bool = False) -> Prepared:
    """Cut the grid to a window holding the disc of the largest diameter (padded by two cells so that every cell
    inside keeps its neighbours) and count the lattice cells by radius once.

    `segment_region` "disc": only cells inside that disc are segmented (the gripper cannot touch beyond it);
    "part": the whole part is segmented first and the contact cut to the disc afterwards (the paper's order of
    steps V-VII), so a higher segment outside the disc can take the contact away from the cells inside it.
    `keep`: the window (cut, radii, roughness) stays with the grid (`grid_memo`) for the next call with other
    diameters: validate asks each part again with every fold's calibrated diameter."""
    diameters = np.asarray(diameters, float)
    region_d = float(diameters.max() if region_diameter_mm is None else region_diameter_mm)
    memo = grid_memo(grid, "acs-contact") if keep else {}
    key = (region_d, segment_region)
    if key not in memo:
        memo[key] = _window(grid, region_d, segment_region)
    g, r, region, segmentable, rough, h = memo[key]
    bin_index = np.searchsorted(diameters / 2 + EPS_MM, r[region], side="left")
    total = np.cumsum(np.bincount(bin_index, minlength=len(diameters) + 1)[: len(diameters)])
    return Prepared(h, rough, segmentable, region, r, diameters, bin_index, total, g)


def _window(grid: HeightGrid, region_d: float, segment_region: str) -> tuple:
    """What `prepare` makes of a grid that does not depend on the diameters: (cut grid, radii, region, segmentable,
    roughness, heights with NaN where permeable)."""
    centre = grid.reference_centre_mm()
    d = grid.d_grid_mm
    window_d = region_d + 4 * d
    if segment_region == "part":
        x, y = grid.cell_centres_mm()
        window_d = max(window_d, 2 * float(np.hypot(x - centre[0], y - centre[1]).max()) + 4 * d)
    elif segment_region != "disc":
        raise ValueError(f"unknown segment region {segment_region!r} (use one of {', '.join(SEGMENT_REGIONS)})")
    g = grid.cut(window_d, centre)
    r = g.radius_mm(centre)
    region = g.inside_mask & (r <= region_d / 2 + EPS_MM)
    segmentable = region if segment_region == "disc" else g.inside_mask
    rough = roughness_mm(g.height_mm)
    h = np.where(g.permeable, np.nan, g.height_mm)
    return g, r, region, segmentable, rough, h


def segments(prep: Prepared, z_grasp_mm: float, connectivity: int = 8):
    """Steps IV-V: graspable cells (not permeable, roughness <= Z_grasp) labelled into connected segments.
    Returns (labels of the region cells, 0 = not graspable; maxima of every segment, indexed by label - 1)."""
    graspable = prep.segmentable & np.isfinite(prep.height_mm) & (prep.roughness_mm <= z_grasp_mm)
    labels, n = ndimage.label(graspable, structure=_STRUCTURE[connectivity])
    if n == 0:
        return labels[prep.region], np.empty(0)
    maxima = ndimage.maximum(prep.height_mm, labels, index=np.arange(1, n + 1))
    return labels[prep.region], np.asarray(maxima, float)


def contact_segments(maxima: np.ndarray, z_comb_mm: float, mode: str = "top") -> np.ndarray:
    """Step VI: which segments (by label - 1) form the contact area, the combined segment holding the highest."""
    if len(maxima) == 0:
        return np.zeros(0, bool)
    if mode == "top":
        return maxima >= maxima.max() - z_comb_mm - EPS_MM
    if mode == "chain":
        order = np.argsort(-maxima, kind="stable")
        gaps = -np.diff(maxima[order])
        breaks = np.flatnonzero(gaps > z_comb_mm + EPS_MM)
        n_keep = breaks[0] + 1 if len(breaks) else len(maxima)
        keep = np.zeros(len(maxima), bool)
        keep[order[:n_keep]] = True
        return keep
    raise ValueError(f"unknown combine mode {mode!r} (use one of {', '.join(COMBINE_MODES)})")


def s_a_extended_table(prep: Prepared, z_grasp_mm, z_comb_mm, connectivity: int = 8,
                       combine: str = "top") -> np.ndarray:
    """Eq. 3 for every (Z_grasp, Z_comb) pair and every diameter: array (len(z_grasp), len(z_comb), n_diameters)."""
    z_grasp_mm, z_comb_mm = np.atleast_1d(z_grasp_mm), np.atleast_1d(z_comb_mm)
    nd = len(prep.diameters_mm)
    out = np.zeros((len(z_grasp_mm), len(z_comb_mm), nd))
    total = np.maximum(prep.total_by_diameter, 1)
    for i, zg in enumerate(z_grasp_mm):
        labels, maxima = segments(prep, float(zg), connectivity)
        for j, zc in enumerate(z_comb_mm):
            keep = np.concatenate([[False], contact_segments(maxima, float(zc), combine)])
            contact = keep[labels]
            n_contact = np.cumsum(np.bincount(prep.bin_index[contact], minlength=nd + 1)[:nd])
            out[i, j] = n_contact / total  # Eq. 3: S_a_extended = n_contact / n_total
    return out


def contact_mask(grid: HeightGrid, z_grasp_mm: float, z_comb_mm: float, diameter_mm: float,
                 connectivity: int = 8, combine: str = "top", region_diameter_mm: float | None = None,
                 segment_region: str = "disc") -> dict:
    """The contact cells of one grid at one diameter, for pictures and checks: the cut grid it refers to, masks of
    the contact and the graspable cells inside the disc, n_contact, n_total and S_a_extended."""
    prep = prepare(grid, np.array([diameter_mm], float), region_diameter_mm, segment_region)
    labels, maxima = segments(prep, z_grasp_mm, connectivity)
    keep = np.concatenate([[False], contact_segments(maxima, z_comb_mm, combine)])
    in_disc = np.zeros(prep.region.shape, bool)
    in_disc[prep.region] = prep.bin_index == 0
    contact = np.zeros(prep.region.shape, bool)
    contact[prep.region] = keep[labels] & (prep.bin_index == 0)
    graspable = np.zeros(prep.region.shape, bool)
    graspable[prep.region] = (labels > 0) & (prep.bin_index == 0)
    n_total = int(in_disc.sum())
    n_contact = int(contact.sum())
    return {"grid": prep.grid, "contact": contact, "graspable": graspable, "inside": in_disc,
            "n_contact": n_contact, "n_total": n_total,
            "s_a_extended": n_contact / n_total if n_total else 0.0}
