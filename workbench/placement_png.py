"""The placement map as a PNG an operator can read on its own: axes in the part's coordinates (mm) with ticks, a
scale bar, the force colour bar, and a legend for the best position and the positions without a prediction."""

from __future__ import annotations

import math

import numpy as np

MARGIN_LEFT, MARGIN_RIGHT, MARGIN_TOP, MARGIN_BOTTOM = 64, 150, 34, 60
BEST_RGB, NONE_RGB, INK, PAPER = (255, 255, 255), (40, 40, 40), (0, 0, 0), (255, 255, 255)


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """Round tick values (1, 2 or 5 × 10^k apart) covering [lo, hi]."""
    if hi <= lo:
        return [lo]
    raw = (hi - lo) / max(1, n)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    return [round(first + i * step, 9) for i in range(int((hi - first) / step + 1e-9) + 1)]


def round_down(value: float) -> float:
    """The largest 1, 2 or 5 × 10^k not above value."""
    mag = 10 ** math.floor(math.log10(value))
    return max(m * mag for m in (1, 2, 5) if m * mag <= value * (1 + 1e-9))


def layout(pm, cell_px: int | None = None) -> dict:
    """Where the map lies in the picture: cell size and the pixel of a position (x_mm, y_mm)."""
    ny, nx = pm.force_n.shape
    cell = cell_px or max(4, min(24, 480 // max(nx, ny, 1)))
    return {"cell": cell, "x0": MARGIN_LEFT, "y0": MARGIN_TOP, "w": nx * cell, "h": ny * cell}


def pixel_of(lay: dict, pm, x_mm: float, y_mm: float) -> tuple[int, int]:
    """The picture pixel at the middle of the cell of position (x_mm, y_mm) (+y up)."""
    step_x = pm.x_mm[1] - pm.x_mm[0] if len(pm.x_mm) > 1 else 1.0
    step_y = pm.y_mm[1] - pm.y_mm[0] if len(pm.y_mm) > 1 else 1.0
    ix = (x_mm - pm.x_mm[0]) / step_x
    iy = (y_mm - pm.y_mm[0]) / step_y
    ny = pm.force_n.shape[0]
    c = lay["cell"]
    return int(lay["x0"] + (ix + 0.5) * c), int(lay["y0"] + (ny - 1 - iy + 0.5) * c)


def image(pm, cell_px: int | None = None):
    """A PIL image of the map with its axes, scale, colour bar and legend."""
    from PIL import Image, ImageDraw, ImageFont

    from .placement import map_rgb
    from .render import colormap

    lay = layout(pm, cell_px)
    c, x0, y0, w, h = lay["cell"], lay["x0"], lay["y0"], lay["w"], lay["h"]
    img = Image.new("RGB", (x0 + w + MARGIN_RIGHT, y0 + h + MARGIN_BOTTOM), PAPER)
    img.paste(Image.fromarray(map_rgb(pm), "RGB").resize((w, h), Image.NEAREST), (x0, y0))
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    d.rectangle([x0 - 1, y0 - 1, x0 + w, y0 + h], outline=INK)
    hi = float(np.nanmax(pm.force_n)) if np.isfinite(pm.force_n).any() else 0.0
    d.text((x0, 6), f"{pm.method}: force at each gripper centre, Δp {pm.dp_bar:g} bar".replace("Δp", "dp"),
           fill=INK, font=font)
    # axes in the part's own coordinates: a tick's pixel is where that coordinate's position is drawn
    for t in nice_ticks(float(pm.x_mm[0]), float(pm.x_mm[-1])):
        px, _ = pixel_of(lay, pm, t, float(pm.y_mm[0]))
        d.line([px, y0 + h, px, y0 + h + 4], fill=INK)
        d.text((px - 10, y0 + h + 6), f"{t:g}", fill=INK, font=font)
    d.text((x0 + w // 2 - 20, y0 + h + 20), "x / mm", fill=INK, font=font)
    for t in nice_ticks(float(pm.y_mm[0]), float(pm.y_mm[-1])):
        _, py = pixel_of(lay, pm, float(pm.x_mm[0]), t)
        d.line([x0 - 5, py, x0 - 1, py], fill=INK)
        d.text((6, py - 6), f"{t:g}", fill=INK, font=font)
    d.text((6, y0 - 16), "y / mm", fill=INK, font=font)
    # scale bar: a round length of about a fifth of the map
    step = (pm.x_mm[1] - pm.x_mm[0]) if len(pm.x_mm) > 1 else 1.0
    span_mm = round_down(max(step, (pm.x_mm[-1] - pm.x_mm[0]) / 4))
    bar_px = int(span_mm / step * c)
    by = y0 + h + 40
    d.rectangle([x0, by, x0 + bar_px, by + 4], fill=INK)
    d.text((x0 + bar_px + 6, by - 4), f"{span_mm:g} mm", fill=INK, font=font)
    # colour bar of the force and the legend
    cx = x0 + w + 16
    for k in range(h):
        rgb = colormap(np.array([1.0 - k / max(1, h - 1)]))[0].astype(int)
        d.line([cx, y0 + k, cx + 14, y0 + k], fill=tuple(int(v) for v in rgb))
    d.text((cx + 20, y0), f"{hi:.0f} N", fill=INK, font=font)
    d.text((cx + 20, y0 + h - 10), "0 N", fill=INK, font=font)
    ly = y0 + h // 2 - 12
    d.rectangle([cx + 20, ly, cx + 30, ly + 10], fill=BEST_RGB, outline=INK)
    d.text((cx + 36, ly), "best", fill=INK, font=font)
    d.rectangle([cx + 20, ly + 16, cx + 30, ly + 26], fill=NONE_RGB, outline=INK)
    d.text((cx + 36, ly + 16), "no prediction", fill=INK, font=font)
    return img


def save(pm, path, cell_px: int | None = None) -> None:
    import io

    from .atomic import write_bytes

    buf = io.BytesIO()
    image(pm, cell_px).save(buf, format="PNG")
    write_bytes(path, buf.getvalue())
