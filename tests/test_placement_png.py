"""`workbench place --png`: the map with axes in the part's coordinates, a scale bar and a legend."""

from __future__ import annotations

import numpy as np

from workbench import placement_png
from workbench.placement import PlacementMap


def a_map():
    xs, ys = np.arange(-50.0, 51.0, 10.0), np.arange(-20.0, 21.0, 10.0)
    c = np.full((len(ys), len(xs)), 0.1)
    c[1, 8] = 0.3  # the best position: x 30, y -10
    c[0, 0] = np.nan  # no prediction there
    return PlacementMap(xs, ys, c, c * 100, 0.42, "m")


def test_ticks_are_round_and_cover_the_range():
    assert placement_png.nice_ticks(-50, 50) == [-40.0, -20.0, 0.0, 20.0, 40.0]
    assert placement_png.nice_ticks(0, 7, 5) == [0, 2, 4, 6]
    assert placement_png.round_down(37) == 20 and placement_png.round_down(60) == 50


def test_the_png_puts_each_position_at_its_coordinates_with_axes_and_legend(tmp_path):
    from PIL import Image

    pm = a_map()
    path = tmp_path / "map.png"
    placement_png.save(pm, path, cell_px=10)
    img = np.asarray(Image.open(path).convert("RGB"))
    lay = placement_png.layout(pm, 10)
    # room around the map for the axes, the scale bar and the legend
    assert img.shape[1] > lay["x0"] + lay["w"] + 100 and img.shape[0] > lay["y0"] + lay["h"] + 40
    px, py = placement_png.pixel_of(lay, pm, 30.0, -10.0)
    assert tuple(img[py, px]) == placement_png.BEST_RGB  # the best position, drawn where x 30, y -10 is
    px, py = placement_png.pixel_of(lay, pm, -50.0, -20.0)
    assert tuple(img[py, px]) == placement_png.NONE_RGB  # bottom-left: +y is up
    # tick marks below the map at x = -40 … 40 mm: ink under the frame at each tick's pixel
    for t in (-40, 0, 40):
        tx, _ = placement_png.pixel_of(lay, pm, t, 0)
        assert tuple(img[lay["y0"] + lay["h"] + 2, tx]) == placement_png.INK
