"""What the cushion can reach and what it seals, on one height grid (docs/cushion.md).

* Reach: a ball of radius rho (the cushion's smallest bending radius) lowered from above onto the height field
  touches its lower envelope, the grey closing of the heights with a spherical structuring element (dilation:
  the ball's lowest point when it rests above each cell; erosion: the lowest the ball's surface gets over each
  cell). A cell is contact where its height is within `tol` of that envelope, within the indentation depth delta
  of the highest point under the disc (the cushion sinks only so far) and no steeper than the slip-off angle.
  Permeable cells are never contact; only cells in the disc of the gripper's diameter can be contact, but the part
  just beyond it (within the largest rho) still holds the ball up.
* Seal: air leaks in from outside the disc and through permeable cells along non-contact cells (4-connected: the
  contact is 8-connected, the membrane is continuous between diagonal contact cells). Contact plus the non-contact
  cells no leak reaches (enclosed pockets, `workbench_acs_plus.features.pockets`) is sealed; the sealed region
  that counts is its 8-connected components that overlap the porous area, where the vacuum is drawn.
  With the `seal_gap_mm` option only cells the membrane touches within that gap block air, whatever tolerance
  counts contact area (tried once, not the default: docs/cushion.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench import lazy
from workbench.grid import HeightGrid
from workbench_acs.contact import EPS_MM
from workbench_acs_plus.features import pockets

ndimage = lazy.module("scipy.ndimage")  # imported on first use: every command loads this plugin

FEATURES = ("seal", "leak_porous", "contact_rim", "contact_porous", "pocket")
SEAL_GAP_MM = 0.5  # the `seal_gap_mm` option's value: air passes where the membrane stands off more than this
_LOW_MM = -1.0e6  # "no surface here" for the closing: the ball falls past it
_HIGH_MM = 1.0e6
_EIGHT = np.ones((3, 3), bool)  # ndimage.generate_binary_structure(2, 2)


@dataclass
class Disc:
    """A grid cut to a window round the gripper's disc, with the masks every candidate shares."""

    surface_mm: np.ndarray  # heights of the window (NaN where permeable): what the ball rests on
    height_mm: np.ndarray  # the same inside the disc only, NaN elsewhere: what can be contact
    d_grid_mm: float
    x_mm: np.ndarray  # cell centres relative to the disc centre
    y_mm: np.ndarray
    disc: np.ndarray
    porous: np.ndarray
    rim: np.ndarray
    permeable: np.ndarray  # permeable cells inside the disc (air sources)
    slope_deg: np.ndarray  # local surface inclination; 0 where no neighbour has a height
    top_mm: float  # highest surface point under the disc (NaN: no surface)


def prepare(grid: HeightGrid, diameter_mm: float, porous_diameter_mm: float, margin_mm: float = 0.0) -> Disc:
    """Cut the grid to the disc plus `margin_mm` plus two cells all round (so that the outside of the disc forms
    one ring of air). The part just beyond the disc edge still holds the ball up (e.g. the walls of a slot running
    out of the disc); the envelope of a ball of radius rho depends on heights within 2 rho, so a margin of
    2 x the largest rho makes every envelope inside the disc independent of the window."""
    centre = grid.reference_centre_mm()
    d = grid.d_grid_mm
    g = grid.cut(diameter_mm + 2 * margin_mm + 4 * d, centre)
    x, y = g.cell_centres_mm()
    x, y = x - centre[0], y - centre[1]
    r = np.hypot(x, y)
    disc = g.inside_mask & (r <= diameter_mm / 2 + EPS_MM)
    porous = disc & (r <= porous_diameter_mm / 2 + EPS_MM)
    surface = np.where(g.inside_mask & ~g.permeable & np.isfinite(g.height_mm), g.height_mm, np.nan)
    h = np.where(disc, surface, np.nan)
    top = float(np.nanmax(h)) if np.isfinite(h).any() else float("nan")
    return Disc(surface, h, float(d), x, y, disc, porous, disc & ~porous, disc & ~np.isfinite(h),
                slope_deg(surface, d), top)


def slope_deg(h: np.ndarray, d_grid_mm: float) -> np.ndarray:
    """Inclination per cell from the mean of the forward and backward differences in x and y (central where both
    neighbours have a height, one-sided at an outline, 0 with neither)."""

    def axis_gradient(axis):
        pad = [(0, 0), (0, 0)]
        pad[axis] = (1, 1)
        p = np.pad(h, pad, constant_values=np.nan)
        sl = [slice(None), slice(None)]
        sl[axis] = slice(2, None)
        fwd = p[tuple(sl)] - h
        sl[axis] = slice(None, -2)
        bwd = h - p[tuple(sl)]
        both = np.stack([fwd, bwd])
        n = np.isfinite(both).sum(axis=0)
        return np.where(n > 0, np.nansum(both, axis=0) / np.maximum(n, 1), 0.0) / d_grid_mm

    with np.errstate(invalid="ignore"):
        gx, gy = axis_gradient(1), axis_gradient(0)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


def ball(rho_mm: float, d_grid_mm: float):
    """Footprint and structuring element of a ball of radius rho: s(r) = sqrt(rho^2 - r^2) - rho <= 0, the height
    of the ball's lower surface above its lowest point at horizontal distance r."""
    k = int(np.floor(rho_mm / d_grid_mm + 1e-9))
    y, x = np.mgrid[-k : k + 1, -k : k + 1] * d_grid_mm
    r2 = x ** 2 + y ** 2
    footprint = r2 <= rho_mm ** 2 + 1e-9
    s = np.where(footprint, np.sqrt(np.maximum(rho_mm ** 2 - r2, 0.0)) - rho_mm, 0.0)
    return footprint, s


def envelope_mm(h: np.ndarray, rho_mm: float, d_grid_mm: float) -> np.ndarray:
    """The lowest surface a ball of radius rho lowered from above reaches over each cell (grey closing). >= h
    wherever h has a height; NaN cells are no surface (the ball may drop past them)."""
    footprint, s = ball(rho_mm, d_grid_mm)
    k = footprint.shape[0] // 2
    # padded by the ball's radius: a ball touching a cell at the border on a slope has its centre beyond it
    hf = np.pad(np.where(np.isfinite(h), h, _LOW_MM), k + 1, constant_values=_LOW_MM)
    bottom = ndimage.grey_dilation(hf, footprint=footprint, structure=s, mode="constant", cval=_LOW_MM)
    env = ndimage.grey_erosion(bottom, footprint=footprint, structure=s, mode="constant", cval=_HIGH_MM)
    return env[k + 1 : k + 1 + h.shape[0], k + 1 : k + 1 + h.shape[1]]


def contact_mask(disc: Disc, envelope: np.ndarray, depth_mm: float, tol_mm: float,
                 slope_max_deg: float) -> np.ndarray:
    """Reachable contact: on the ball's envelope (within tol), within the indentation depth of the top, not
    steeper than the slip-off angle, inside the disc and not permeable."""
    h = disc.height_mm
    with np.errstate(invalid="ignore"):
        c = (envelope - h <= tol_mm) & (h >= disc.top_mm - depth_mm - EPS_MM)
        if slope_max_deg < 90.0:
            c &= disc.slope_deg <= slope_max_deg
    return c & disc.disc & np.isfinite(h)


def seal_masks(disc: Disc, contact: np.ndarray):
    """(sealed region that counts, leaky cells): contact plus enclosed pockets, the 8-connected components of it
    that overlap the porous area; leaky = disc cells air reaches from outside or through a permeable cell."""
    pocket = pockets(contact, disc.permeable, disc.disc)
    sealed = (contact | pocket) & disc.disc
    labels, n = ndimage.label(sealed, structure=_EIGHT)
    keep = np.zeros(n + 1, bool)
    keep[np.unique(labels[disc.porous & sealed])] = True
    keep[0] = False
    return keep[labels], disc.disc & ~sealed, pocket


def _frac(mask, zone) -> float:
    n = int(zone.sum())
    return float((mask & zone).sum()) / n if n else 0.0


def features(disc: Disc, contact: np.ndarray, touching: np.ndarray | None = None) -> dict:
    """seal: sealed region (overlapping the porous area) / disc; leak_porous: leaky cells / porous area;
    contact_rim, contact_porous: reachable contact per zone; pocket: enclosed pockets / disc. The seal is formed
    by `touching` (the contact within the seal gap; default: `contact`): a cell counted as contact by a looser
    tolerance must not block an air channel the membrane does not close."""
    sealed, leaky, pocket = seal_masks(disc, contact if touching is None else touching)
    return {"seal": _frac(sealed, disc.disc), "leak_porous": _frac(leaky, disc.porous),
            "contact_rim": _frac(contact, disc.rim), "contact_porous": _frac(contact, disc.porous),
            "pocket": _frac(pocket, disc.disc)}


def seal_tol_mm(tol_mm: float, seal_gap_mm) -> float:
    """The tolerance of the cells that seal: "tol" the contact tolerance itself (the default), else the contact
    tolerance but at most the seal gap."""
    return float(tol_mm) if seal_gap_mm == "tol" else min(float(tol_mm), float(seal_gap_mm))


def candidate_features(disc: Disc, envelope: np.ndarray, depth_mm: float, tol_mm: float, slope_max_deg: float,
                       seal_gap_mm="tol") -> dict:
    contact = contact_mask(disc, envelope, depth_mm, tol_mm, slope_max_deg)
    st = seal_tol_mm(tol_mm, seal_gap_mm)
    touching = contact if st == tol_mm else contact_mask(disc, envelope, depth_mm, st, slope_max_deg)
    return features(disc, contact, touching)


def feature_table(grid: HeightGrid, rho_mm, depth_mm, tol_mm, slope_max_deg, diameter_mm: float,
                  porous_diameter_mm: float, seal_gap_mm="tol") -> np.ndarray:
    """Every feature of FEATURES for every candidate: array (n_rho, n_depth, n_tol, n_slope, len(FEATURES)).
    One closing per rho; the rest is masks."""
    disc = prepare(grid, diameter_mm, porous_diameter_mm, 2 * max(rho_mm))
    out = np.zeros((len(rho_mm), len(depth_mm), len(tol_mm), len(slope_max_deg), len(FEATURES)))
    if not np.isfinite(disc.top_mm):
        out[..., FEATURES.index("leak_porous")] = 1.0  # no surface: everything leaks
        return out
    for i, rho in enumerate(rho_mm):
        env = envelope_mm(disc.surface_mm, float(rho), disc.d_grid_mm)
        for j, depth in enumerate(depth_mm):
            for k, tol in enumerate(tol_mm):
                for m, slope in enumerate(slope_max_deg):
                    f = candidate_features(disc, env, float(depth), float(tol), float(slope), seal_gap_mm)
                    out[i, j, k, m] = [f[name] for name in FEATURES]
    return out
