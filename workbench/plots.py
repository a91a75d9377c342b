"""Terminal plots of calibration and validation results, drawn with plotext.

`draw_*` functions draw on any plotext-like object (the `plotext` module, or the `plt` of a textual-plotext
`PlotextPlot` widget, so the TUI reuses them); `*_text` functions return the built plot as a string for the CLI.
"""

from __future__ import annotations

import math

FIT_COLOURS = {"unmodified": "orange", "linear": "cyan", "quadratic": "magenta"}  # plotext's names
RICH_COLOURS = {"orange": "orange1"}  # the same colours in rich markup, where they are named otherwise


def draw_rmse_curve(plt, diameters_mm, curves_n: dict, best: dict | None = None, porous_mm: float | None = None,
                    title: str = "best RMSE over cut-off diameter (Fig. 13a)") -> None:
    """RMSE in N of the best parameter combination at each cut-off diameter, one line per fit; `best` maps a fit
    to its (diameter_mm, rmse_n) to mark; a vertical line at the porous-area diameter."""
    x = [float(d) for d in diameters_mm]
    lo, hi = math.inf, -math.inf
    for name, y in curves_n.items():
        y = [float(v) for v in y]
        # no plotext label: its legend box sits over the top-left of the curves; `rmse_curve_legend` goes beside
        plt.plot(x, y, color=FIT_COLOURS.get(name, "white"), marker="braille")
        finite = [v for v in y if math.isfinite(v)]
        if finite:
            lo, hi = min(lo, min(finite)), max(hi, max(finite))
    if porous_mm and x and x[0] <= porous_mm <= x[-1]:
        plt.vline(float(porous_mm), "gray")
    for name, (d, r) in (best or {}).items():
        plt.scatter([float(d)], [float(r)], color=FIT_COLOURS.get(name, "white"), marker="x")
    if math.isfinite(lo):
        pad = max((hi - lo) * 0.05, 0.5)
        plt.ylim(lo - pad, hi + pad)
    plt.title(title)
    plt.xlabel("cut-off diameter / mm")
    plt.ylabel("RMSE / N")


def rmse_curve_legend(curves_n: dict, porous_mm: float | None = None) -> str:
    """The line under (or beside) an RMSE curve that says which colour is which fit."""
    lines = ", ".join(f"[{RICH_COLOURS.get(c, c)}]━ {n}[/]" for n, c in ((n, FIT_COLOURS.get(n, "white"))
                                                                          for n in curves_n))
    return lines + ", x the best" + (f", grey line the {porous_mm:g} mm porous area" if porous_mm else "")


def draw_scatter(plt, measured, predicted, labels=None, threshold: float | None = None,
                 title: str = "predicted vs measured C_combined (Fig. 14)", name: str = "objects") -> None:
    """Predicted over measured values with the bisecting line (a perfect prediction lies on it) and, when given,
    the success threshold on both axes (the quadrants off the diagonal are false positives and negatives)."""
    pairs = [(float(m), float(p)) for m, p in zip(measured, predicted) if p is not None and m is not None]
    top = max([0.0] + [max(m, p) for m, p in pairs]) * 1.08 or 1.0
    plt.plot([0.0, top], [0.0, top], color="red", marker="braille", label="bisecting line")
    if threshold is not None:
        plt.hline(float(threshold), "gray")
        plt.vline(float(threshold), "gray")
    if pairs:
        plt.scatter([m for m, _ in pairs], [p for _, p in pairs], color="cyan", marker="dot", label=name)
    plt.xlim(0.0, top)
    plt.ylim(0.0, top)
    plt.title(title)
    plt.xlabel("measured C_combined")
    plt.ylabel("predicted")


def _build(draw, width: int, height: int, color: bool, *args, **kwargs) -> str:
    import plotext as plt

    plt.clear_figure()
    plt.plot_size(width, height)
    plt.theme("pro" if color else "clear")
    draw(plt, *args, **kwargs)
    text = plt.build()
    plt.clear_figure()
    return text if color else plt.uncolorize(text)


def rmse_curve_text(diameters_mm, curves_n: dict, best=None, porous_mm=None, width: int = 100, height: int = 22,
                    color: bool = True, **kw) -> str:
    return _build(draw_rmse_curve, width, height, color, diameters_mm, curves_n, best, porous_mm, **kw)


def scatter_text(measured, predicted, labels=None, threshold=None, width: int = 70, height: int = 26,
                 color: bool = True, **kw) -> str:
    return _build(draw_scatter, width, height, color, measured, predicted, labels, threshold, **kw)
