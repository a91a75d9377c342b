"""Pictures of a height grid: an RGB image with toggleable layers, as half-block terminal text or a PNG."""

from __future__ import annotations

import numpy as np

# a few anchors of viridis, interpolated: perceptually ordered and readable in 256 colours
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
PERMEABLE_RGB = (40, 40, 40)
UNGRASPABLE_RGB = (220, 50, 47)
CONTACT_RGB = (38, 139, 210)
OUTSIDE_RGB = (0, 0, 0)
CIRCLE_RGB = (255, 255, 255)
POROUS_RGB = (255, 165, 0)


def colormap(t: np.ndarray) -> np.ndarray:
    t = np.clip(np.nan_to_num(t, nan=0.0), 0, 1) * (len(_VIRIDIS) - 1)
    i = np.minimum(t.astype(int), len(_VIRIDIS) - 2)
    f = (t - i)[..., None]
    return _VIRIDIS[i] * (1 - f) + _VIRIDIS[i + 1] * f


def grid_rgb(grid, layers: dict | None = None, masks: dict | None = None, circles: list | None = None) -> np.ndarray:
    """(ny, nx, 3) uint8, row 0 at the top (+y up). `layers` switches height/permeable/masks/circles on and off;
    `masks` maps a name to (bool array, rgb) drawn over the heights (e.g. ungraspable cells, contact area);
    `circles` are (diameter_mm, rgb) drawn about the grid's reference centre."""
    layers = {"height": True, "permeable": True, "circles": True, **(layers or {})}
    h = grid.height_mm
    valid = ~np.isnan(h)
    if valid.any() and layers.get("height", True):
        lo, hi = np.nanmin(h), np.nanmax(h)
        rgb = colormap((h - lo) / (hi - lo) if hi > lo else np.full(h.shape, 0.5))
    else:
        rgb = np.full(h.shape + (3,), 120.0)
    if layers.get("permeable", True):
        rgb[grid.permeable] = PERMEABLE_RGB
    for name, (mask, colour) in (masks or {}).items():
        if layers.get(name, True):
            rgb[mask] = colour
    rgb[~grid.inside_mask] = OUTSIDE_RGB
    if circles and layers.get("circles", True):
        r = grid.radius_mm()
        for diameter, colour in circles:
            ring = np.abs(r - diameter / 2) <= grid.d_grid_mm * 0.75
            rgb[ring] = colour
    return np.flipud(rgb).astype(np.uint8)


# the coverage layer: seen cells green (light at the sample threshold, dark where seen many times over), the
# under-sampled ones yellow, the unknown ones (unseen inside the part) violet, apart from the open ones beyond it
SEEN_LOW_RGB, SEEN_HIGH_RGB = np.array([199, 233, 192], float), np.array([0, 109, 44], float)
THIN_RGB = (240, 228, 66)
UNKNOWN_RGB = (170, 110, 255)


def _seen_scale(cells) -> tuple[int, int]:
    """The counts the green ramp spans: the threshold to the 95th percentile of the seen cells (a few dense cells
    where views overlap must not wash the rest out)."""
    seen = cells.count[cells.seen]
    lo = cells.min_count
    return lo, max(lo + 1, int(np.percentile(seen, 95))) if seen.size else lo + 1


def coverage_rgb(grid, cells, circles: list | None = None) -> np.ndarray:
    """(ny, nx, 3) uint8 of `cells` (`clouds.coverage_cells` on `grid`): each cell's sample count against the
    threshold instead of its height, row 0 at the top; `circles` as in `grid_rgb`."""
    lo, hi = _seen_scale(cells)
    t = np.clip(np.log(np.maximum(cells.count, 1) / lo) / np.log(hi / lo), 0, 1)[..., None]
    rgb = SEEN_LOW_RGB * (1 - t) + SEEN_HIGH_RGB * t
    rgb[cells.thin] = THIN_RGB
    rgb[cells.unknown] = UNKNOWN_RGB
    rgb[cells.open] = PERMEABLE_RGB
    rgb[~grid.inside_mask] = OUTSIDE_RGB
    for diameter, colour in circles or []:
        rgb[np.abs(grid.radius_mm() - diameter / 2) <= grid.d_grid_mm * 0.75] = colour
    return np.flipud(rgb).astype(np.uint8)


def coverage_legend(cells) -> list[tuple[str, tuple]]:
    lo, hi = _seen_scale(cells)
    items = [(f"seen: {lo} sample{'s' if lo > 1 else ''} (min_count)", tuple(SEEN_LOW_RGB.astype(int))),
             (f"seen: {hi}+ samples", tuple(SEEN_HIGH_RGB.astype(int)))]
    if lo > 1:
        items.append((f"under-sampled: 1-{lo - 1}", THIN_RGB))
    if cells.cloud:
        items.append(("unknown: unseen inside the part", UNKNOWN_RGB))
    return items + [("open: beyond the part" if cells.cloud else "open", PERMEABLE_RGB),
                    ("gripper circle", CIRCLE_RGB), ("porous area", POROUS_RGB)]


def downsample(rgb: np.ndarray, max_w: int, max_h: int) -> np.ndarray:
    ny, nx = rgb.shape[:2]
    step = max(1, int(np.ceil(max(nx / max_w, ny / max_h))))
    return rgb[::step, ::step]


def halfblock_text(rgb: np.ndarray, max_width: int = 80, max_rows: int = 40):
    """rich Text: each character shows two stacked cells (upper half block, fg = top cell, bg = bottom cell)."""
    from rich.style import Style
    from rich.text import Text

    img = downsample(rgb, max_width, max_rows * 2)
    if img.shape[0] % 2:
        img = np.concatenate([img, np.zeros((1,) + img.shape[1:], np.uint8)])
    text = Text()
    for y in range(0, img.shape[0], 2):
        for x in range(img.shape[1]):
            t, b = img[y, x], img[y + 1, x]
            text.append("▀", Style(color=f"rgb({t[0]},{t[1]},{t[2]})", bgcolor=f"rgb({b[0]},{b[1]},{b[2]})"))
        text.append("\n")
    return text


def save_png(rgb: np.ndarray, path, scale: int = 3) -> None:
    from PIL import Image

    img = Image.fromarray(rgb, "RGB")
    if scale > 1:
        img = img.resize((img.width * scale, img.height * scale), Image.NEAREST)
    img.save(path)


def legend(grid, extra: list[tuple[str, tuple]] | None = None) -> list[tuple[str, tuple]]:
    h = grid.height_mm
    lo = float(np.nanmin(h)) if np.isfinite(h).any() else 0.0
    hi = float(np.nanmax(h)) if np.isfinite(h).any() else 0.0
    items = [(f"low {lo:.1f} mm", tuple(_VIRIDIS[0].astype(int))), (f"high {hi:.1f} mm", tuple(_VIRIDIS[-1].astype(int))),
             ("permeable", PERMEABLE_RGB), ("gripper circle", CIRCLE_RGB), ("porous area", POROUS_RGB)]
    return items + (extra or [])
