"""Look at the report as a person would: headless Chromium (Debian's `chromium`) prints each report to PDF and
takes a PNG screenshot at A4 width; the table says whether every page is A4 and how many pages each report needs
(the target: one page for a part, the placement map included), and where the PNGs are to look at.

    python benchmarks/check_report.py [--out DIR] [--methods acs,permeability,cpd]

Exit status 1 when a report does not fit (more pages than --max-pages, or a page that is not A4), 2 when
Chromium is missing (`apt-get install chromium`).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zlib
from pathlib import Path

A4_PT = (595.0, 842.0)  # 210 x 297 mm at 72 pt/inch
A4_PX = (794, 1123)  # at 96 px/inch: the screenshot's window


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def run_chromium(exe: str, args: list[str], timeout: float = 120) -> None:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-pdf-header-footer",
               f"--user-data-dir={profile}", *args]
        subprocess.run(cmd, check=True, capture_output=True, timeout=timeout)


def pdf_pages(path: Path) -> list[tuple[float, float]]:
    """(width, height) in pt of each page of a PDF (its /MediaBox entries, inflated object streams included)."""
    data = path.read_bytes()
    chunks = [data]
    for m in re.finditer(rb"stream\r?\n(.*?)endstream", data, re.S):
        try:
            chunks.append(zlib.decompress(m.group(1)))
        except zlib.error:
            pass
    blob = b"\n".join(chunks)
    n_pages = len(re.findall(rb"/Type\s*/Page(?!s)", blob))
    boxes = [tuple(float(x) for x in m.groups()[2:]) for m in
             re.finditer(rb"/MediaBox\s*\[\s*([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s*\]", blob)]
    box = boxes[0] if boxes else (0.0, 0.0)
    return [box] * n_pages


def make_reports(out: Path, methods: list[str]) -> list[Path]:
    import trimesh

    from workbench import report

    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box((60, 60, 10)).export(parts / "square60.stl")
    trimesh.creation.cylinder(radius=50, height=20, sections=64).export(parts / "disc100.stl")
    trimesh.creation.box((320, 200, 10)).export(parts / "plate320x200.stl")
    made = []
    for p in sorted(parts.iterdir()):
        path, _ = report.assess_and_report(str(p), "default", methods, out / f"{p.stem}.html", mass_kg=2.0,
                                           safety=2.0, record=False)
        made.append(path)
    return made


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="Folder for the reports, PDFs and PNGs (default: a temp folder).")
    ap.add_argument("--methods", default="acs,permeability,cpd")
    ap.add_argument("--max-pages", type=int, default=1)
    args = ap.parse_args()
    exe = chromium()
    if exe is None:
        print("check_report: chromium not found (apt-get install chromium)", file=sys.stderr)
        return 2
    out = Path(args.out or tempfile.mkdtemp(prefix="check-report-"))
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("WORKBENCH_HOME", str(out / "home"))
    reports = make_reports(out, [m for m in args.methods.split(",") if m])
    bad = 0
    print(f"{'report':<22} {'KiB':>6} {'pages':>5} {'page size pt':>14} {'A4':>3}  png")
    for html in reports:
        pdf, png = html.with_suffix(".pdf"), html.with_suffix(".png")
        url = html.resolve().as_uri()
        run_chromium(exe, [f"--print-to-pdf={pdf}", url])
        run_chromium(exe, [f"--screenshot={png}", f"--window-size={A4_PX[0]},{A4_PX[1]}", url])
        pages = pdf_pages(pdf)
        a4 = bool(pages) and all(abs(w - A4_PT[0]) < 2 and abs(h - A4_PT[1]) < 2 for w, h in pages)
        fits = a4 and len(pages) <= args.max_pages
        bad += not fits
        size = f"{pages[0][0]:.0f}x{pages[0][1]:.0f}" if pages else "-"
        print(f"{html.name:<22} {html.stat().st_size / 1024:>6.0f} {len(pages):>5} {size:>14} "
              f"{'yes' if a4 else 'no':>3}  {png}" + ("" if fits else "   <- does not fit"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
