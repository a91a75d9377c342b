"""The HTML report: parses as HTML, holds the JSON's numbers, escapes names from files, is self-contained, and a
batch writes one per part with an index."""

from __future__ import annotations

import json
from html.parser import HTMLParser

import pytest

FAST = ("-m", "acs", "-m", "permeability")


class Page(HTMLParser):
    """The parts of a page the tests read: the methods table's cells by row, tags seen, images' sources."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags: list[str] = []
        self.rows: dict[str, list[str]] = {}
        self.images: list[str] = []
        self.links: list[str] = []
        self.text: list[str] = []
        self._in_methods = False
        self._row = None
        self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        if tag == "table" and a.get("id") == "methods":
            self._in_methods = True
        elif tag == "tr" and self._in_methods and "data-method" in a:
            self._row = a["data-method"]
            self.rows[self._row] = []
        elif tag == "td" and self._row is not None:
            self._cell = []
        elif tag == "img":
            self.images.append(a.get("src", ""))
        elif tag in ("link", "script"):
            self.links.append(tag)

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self.rows[self._row].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr":
            self._row = None
        elif tag == "table":
            self._in_methods = False

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)


def parse(path) -> Page:
    page = Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    return page


@pytest.fixture
def plate(tmp_path):
    import trimesh

    p = tmp_path / "plate200.stl"
    trimesh.creation.box((200, 160, 10)).export(p)
    return p


def test_report_holds_the_same_numbers_as_the_json(plate, tmp_path, cli, fresh_home):
    env = {"WORKBENCH_HOME": str(fresh_home)}
    r = cli("predict", plate, *FAST, "--json", "--no-record", env=env)
    assert r.returncode == 0, r.stderr
    (res,) = json.loads(r.stdout)
    out = tmp_path / "r.html"
    r = cli("report", plate, *FAST, "--out", out, "--mass", "3", "--safety", "2", env=env)
    assert r.returncode == 0, r.stderr
    assert f"report written to {out}" in r.stdout
    page = parse(out)
    assert page.tags[0] == "html" and "table" in page.tags
    assert set(page.rows) == set(res["predictions"])
    acs = res["predictions"]["acs"]
    cells = page.rows["acs"]
    # method, C, interval, F at dp_max, graspable, decision, required dp
    assert cells[1] == f"{acs['c_combined']:.3f}"
    assert cells[2] == f"{acs['interval'][0]:.3f}–{acs['interval'][1]:.3f}"
    assert cells[3] == f"{acs['force_n']:.1f}"  # predict's default Δp is the maximum
    assert cells[4].startswith("yes" if acs["graspable"] else "no")
    assert cells[5] == acs["decision"]
    # F = m g S = C dp A_tmax (Eq. 1): dp = 3 kg * 9.81 * 2 / (C * 0.1 N/mm²/bar * pi 75² mm²)
    import math

    dp = 3 * 9.81 * 2 / (acs["c_combined"] * 0.1 * math.pi * 75**2)
    assert cells[6] == (f"{dp:.3f}" if dp <= 0.42 else f"> 0.42 ({dp:.2f})")
    assert page.rows["permeability"][1] == "–"  # a classifier gives no C
    # self-contained: inline images only, no external stylesheet or script; the placement map of a large part
    assert page.images and all(src.startswith("data:image/png;base64,") for src in page.images)
    assert len(page.images) == 2, "height grid and placement map"
    assert not page.links
    text = " ".join(page.text)
    from workbench import __version__, gripper, history

    assert "calibration fingerprint" in text and history.calibration_fingerprint(gripper.get("default")) in text
    assert f"workbench {__version__}" in text
    # the report was recorded, with the mass it was asked for
    r = cli("history", "--json", env=env)
    (a,) = json.loads(r.stdout)
    assert a["source"] == "report" and a["options"]["mass_kg"] == 3.0
    assert {m["method"]: m["c_combined"] for m in a["methods"]}["acs"] == pytest.approx(acs["c_combined"])


def test_a_script_in_a_file_name_is_text_not_markup(tmp_path, fresh_home):
    import trimesh

    from workbench import assess, geometry, gripper, report

    p = tmp_path / "<script>alert('x')<\\script>.stl"
    trimesh.creation.box((60, 60, 10)).export(p)
    g = gripper.get("default")
    res = assess.assess(geometry.load(p), g, ["acs", "permeability"])
    res["warnings"] = ["<b>bold</b> claim from a reader"]
    out = report.write_report(res, g, tmp_path / "x.html", mass_kg=1.0)
    html = out.read_text(encoding="utf-8")
    assert "<script>" not in html and "<b>bold" not in html
    assert "&lt;script&gt;alert(&#39;x&#39;)" in html and "&lt;b&gt;bold&lt;/b&gt;" in html
    page = parse(out)
    assert "script" not in page.tags and page.tags.count("b") == 1  # the gripper's name only
    assert any("<script>alert('x')" in t for t in page.text)  # the operator still reads the real name
    # the 60 mm square is gated (C = 0): no vacuum holds it
    assert page.rows["acs"][1] == "0.000" and page.rows["acs"][6] == "none (C = 0)"


def test_predict_report_dir_writes_a_report_per_part_and_an_index(tmp_path, cli, fresh_home):
    import trimesh

    parts = tmp_path / "parts"
    parts.mkdir()
    trimesh.creation.box((60, 60, 10)).export(parts / "a.stl")
    trimesh.creation.box((120, 120, 10)).export(parts / "b b.stl")
    (parts / "broken.stl").write_text("solid nothing\nendsolid\n")
    out = tmp_path / "reports"
    r = cli("predict", parts, *FAST, "--executor", "serial", "--report-dir", out,
            env={"WORKBENCH_HOME": str(fresh_home)})
    assert r.returncode == 2  # the broken part
    assert sorted(p.name for p in out.iterdir()) == ["a.html", "b_b.html", "index.html"]
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="a.html"' in index and 'href="b_b.html"' in index and "broken.stl" in index and "error" in index
    for name in ("a.html", "b_b.html"):
        assert "acs" in parse(out / name).rows


def test_report_of_a_record_shows_what_was_said_then(tmp_path, fresh_home):
    import trimesh

    from workbench import assess, geometry, gripper, history, report

    p = tmp_path / "sq.stl"
    trimesh.creation.box((100, 100, 10)).export(p)
    g = gripper.get("default")
    res = assess.assess(geometry.load(p), g, ["acs"])
    aid = history.record(res, g, "predict")
    p.unlink()  # the part is gone: the workspace's copy draws the picture
    out = report.report_of_record(aid)
    page = parse(out)
    c = res["predictions"]["acs"].c_combined
    assert page.rows["acs"][1] == f"{c:.3f}" and len(page.images) == 1
    assert out.parent == fresh_home / "reports" and f"assessment #{aid}" in out.read_text(encoding="utf-8")
