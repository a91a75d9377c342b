"""The height grid as a terminal picture (half-block cells) with toggleable layers, and its legend.

Masks from a method: a method may put boolean numpy arrays in `Prediction.details` under keys starting with
`mask_` (e.g. `mask_contact`, `mask_ungraspable`). Each must have the shape of the grid the method was given, or of
that grid cut at the gripper diameter (`grid.cut(gripper.diameter_mm)`); the picture finds which by shape, moves the
mask onto the displayed grid (all share one lattice) and offers it as a layer named after the rest of the key.
Nothing here knows any method by name.
"""

from __future__ import annotations

import numpy as np
from rich.text import Text
from textual.widget import Widget
from textual.widgets import Static

from ..grid import place_mask
from ..methods import MASK_PREFIX

# colours for mask layers: the two the paper's figures use by their meaning, then a palette for any other
# holes through the part and the uncovered margin (the permeability layer) apart: a hole is a leak, a margin is not
MASK_COLOURS = {"ungraspable": (220, 50, 47), "contact": (38, 139, 210), "holes": (236, 0, 140),
                "margin": (181, 137, 0)}
PALETTE = [(211, 54, 130), (133, 153, 0), (42, 161, 152), (203, 75, 22), (108, 113, 196)]
BASE_LAYERS = [("height", "Height"), ("permeable", "Permeable cells"), ("circles", "Gripper/porous circles")]
# a point cloud's picture also offers its coverage (samples per cell against min_count), off until chosen: it
# replaces the heights
COVERAGE_LAYER = ("coverage", "Coverage (samples)")


def mask_colour(name: str, index: int) -> tuple[int, int, int]:
    return MASK_COLOURS.get(name, PALETTE[index % len(PALETTE)])


def display_grid(grid, gripper):
    """The part as the gripper sees it: the grid cut a little wider than the gripper, so both circles show."""
    return grid.cut(gripper.diameter_mm + 4 * grid.d_grid_mm)


def method_masks(details: dict, grid, gripper, shown) -> dict[str, np.ndarray]:
    """The `mask_*` arrays of a prediction's details, moved onto the displayed grid `shown`."""
    masks = {}
    candidates = None
    for key, value in (details or {}).items():
        if not (key.startswith(MASK_PREFIX) and isinstance(value, np.ndarray) and value.dtype == bool
                and value.ndim == 2):
            continue
        if candidates is None:
            candidates = [grid, grid.cut(gripper.diameter_mm)]
        src = next((g for g in candidates if g.shape == value.shape), None)
        if src is None:
            continue  # a mask of some other grid: not ours to guess where it lies
        masks[key[len(MASK_PREFIX):]] = place_mask(value, src, shown)
    return masks


class GridPicture(Widget):
    """Half-block picture of a grid; it redraws at its own size."""

    DEFAULT_CSS = "GridPicture { width: 1fr; height: 1fr; }"

    def __init__(self, **kw):
        super().__init__(**kw)
        self.rgb: np.ndarray | None = None
        self.placeholder = "no part yet"

    def show(self, rgb: np.ndarray | None, placeholder: str = "") -> None:
        self.rgb = rgb
        if placeholder:
            self.placeholder = placeholder
        self.refresh()

    def render(self):
        from ..render import halfblock_text

        if self.rgb is None:
            return Text(self.placeholder, style="dim")
        w, h = max(1, self.size.width), max(1, self.size.height)
        text = halfblock_text(self.rgb, max_width=w, max_rows=h)
        text.rstrip()
        return text


class Legend(Static):
    """Colour swatches with labels."""

    def show(self, items: list[tuple[str, tuple]]) -> None:
        text = Text()
        for label, rgb in items:
            if rgb is None:  # a line of text (an axis, a title) without a swatch
                text.append(f"{label}\n", style="dim")
                continue
            r, g, b = (int(c) for c in rgb[:3])
            text.append("██ ", style=f"rgb({r},{g},{b})")
            text.append(f"{label}\n")
        text.rstrip()
        self.update(text)


def coverage_for(grid, shown, geom):
    """The coverage cells of a method's `grid` on the displayed grid `shown`; None for a mesh (every cell of a
    mesh is known: the layer is not offered)."""
    if grid is None or geom is None or geom.is_mesh:
        return None
    from ..clouds import coverage_cells

    return coverage_cells(grid, shown, cloud=True)


def layer_choices(masks: dict, coverage) -> list[tuple[str, str]]:
    """(key, label) of the layers a picture offers: the base ones, the coverage of a cloud, the method's masks."""
    return (BASE_LAYERS + ([COVERAGE_LAYER] if coverage is not None else [])
            + [(k, f"{k.replace('_', ' ').capitalize()} cells") for k in masks])


def picture(grid, gripper, layers: dict, masks: dict[str, np.ndarray], coverage=None):
    """(rgb, legend items) for a displayed grid with its masks and the gripper and porous-area circles; with the
    coverage layer on (and `coverage`, `coverage_for`'s cells), each cell's sample count instead."""
    from .. import render

    circles = [(gripper.diameter_mm, render.CIRCLE_RGB), (gripper.porous_diameter_mm, render.POROUS_RGB)]
    if coverage is not None and layers.get(COVERAGE_LAYER[0], False):
        rgb = render.coverage_rgb(grid, coverage, circles if layers.get("circles", True) else None)
        return rgb, _sized(render.coverage_legend(coverage), gripper)
    coloured = {name: (mask, mask_colour(name, i)) for i, (name, mask) in enumerate(masks.items())}
    rgb = render.grid_rgb(grid, layers=layers, masks=coloured, circles=circles)
    extra = [(f"{name} cells", colour) for name, (_, colour) in coloured.items() if layers.get(name, True)]
    return rgb, _sized(render.legend(grid, extra), gripper)


def _sized(items, gripper):
    """The legend's circles with their diameters."""
    return [(f"{label}" + (f" {gripper.diameter_mm:g} mm" if label == "gripper circle" else "")
             + (f" {gripper.porous_diameter_mm:g} mm" if label == "porous area" else ""), rgb)
            for label, rgb in items]
