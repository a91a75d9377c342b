"""One answer per part: the recommended method, numbers that never contradict the verdict, the Δp a mass needs,
and the CLI's first line, batch lines, --csv and --strict."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from workbench import assess, gripper, recommendation as rec
from workbench.methods import Method, Prediction


def test_rounding_never_puts_a_value_on_the_other_side_of_the_threshold():
    # predict --conservative showed cushion's interval "0.15–0.47" beside "no": its lower end is 0.1468
    assert rec.interval_text([0.1468, 0.466], 0.15) == "0.147–0.47"
    assert rec.c_text(0.1499, 0.15) == "0.1499"
    assert rec.c_text(0.15, 0.15) == "0.150"
    assert rec.c_text(0.3018, 0.15) == "0.302"
    assert rec.c_text(None, 0.15) == "–"


def pred(name, c, decision="grasp", **details):
    return Prediction(name, c, 0.42, None if c is None else c * 100, c is not None and c >= 0.15, details,
                      interval=None if c is None else [c - 0.1, c + 0.1], decision=decision)


def test_the_recommendation_is_the_answered_method_with_the_narrowest_validated_interval():
    g = dataclasses.replace(gripper.get("default"), intervals={
        "a": {"q_c": 0.20, "n": 31}, "b": {"q_c": 0.12, "n": 31}, "c": {"q_c": 0.05, "n": 31}})
    result = {"predictions": {"a": pred("a", 0.3, seal=0.98), "b": pred("b", 0.25, seal=0.98),
                              "c": Prediction("c", None, 0.42, None, None, error="boom"),
                              "d": pred("d", 0.2, "test")}}
    r = rec.recommend(result, g)
    assert r["method"] == "b"  # c is narrower but failed; d has no validated interval
    assert r["decision"] == "grasp" and r["c_combined"] == 0.25
    assert r["reason"] == ("b: best leave-one-out interval (±0.12); "
                           "seal over 98% of the rim; 1 of 2 others agree.")
    assert rec.recommend({"predictions": {"d": pred("d", 0.2)}}, g) is None


def test_required_dp_for_a_mass_and_refused_above_dp_max():
    g = gripper.get("default")
    # dp = m g S / (C A_tmax): 2 kg, safety 2, C 0.3 on pi 75² mm² at 0.1 N/mm² per bar
    expected = 2 * 9.81 * 2 / (0.3 * 0.1 * np.pi * 75**2)
    assert rec.required_dp_bar(0.3, 2.0, 2.0, g) == pytest.approx(expected)
    assert not rec.mass_refused(expected, g)
    heavy = rec.required_dp_bar(0.3, 20.0, 2.0, g)
    assert heavy > g.dp_max_bar and rec.mass_refused(heavy, g) and rec.dp_text(heavy, g).endswith(">max")
    assert rec.dp_text(rec.required_dp_bar(0.0, 1.0, 2.0, g), g) == "none holds"


def test_units_warnings_name_the_tui_control():
    w = "p.stl: the part is only 4 mm across; if the file is in inches or centimetres, use --units in or --units cm"
    assert rec.is_units_warning(w)
    assert rec.for_tui(w).endswith("set the units box to in or cm")
    assert "--units" not in rec.for_tui("p.stl: probably in metres (use --units m)")


class Fails(Method):
    name = "fails-tiny"
    description = "test: fails as cpd does on a part with no similar training object"

    def predict(self, grid, gripper, state=None, dp_bar=None):
        raise ValueError("no training object is similar at all")


def test_a_method_failing_on_a_gated_part_answers_as_the_gated_others(shapes_dir):
    """cpd/ensemble said "error" on tiny parts where every other method said 0/"no" (the gate closed)."""
    from workbench import geometry

    g = gripper.get("default")
    square = geometry.load(shapes_dir / "square60.stl")
    p = assess.predict_one(Fails(), square, g)
    assert p.error is None and p.c_combined == 0.0 and p.graspable is False and p.decision == "reject"
    assert "no training object" in p.details["gate"]["ungated_error"]
    plate = geometry.load(shapes_dir / "plate.stl")
    assert "no training object" in assess.predict_one(Fails(), plate, g).error  # gate open: its error stands
    assert assess.predict_one(Fails(), square, g, options=assess.Options(gate=False)).error


# ------------------------------------------------------------------------------------------------ the CLI

def test_predict_table_starts_with_the_recommendation(cli, shapes_dir):
    r = cli("predict", shapes_dir / "plate.stl", "-m", "permeability", "-m", "acs", env={"COLUMNS": "200"})
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[1].startswith("recommended: acs · ")
    assert "acs: best leave-one-out interval" in lines[2]
    assert "interval" in r.stdout and "★ acs" in r.stdout


def test_strict_makes_a_units_warning_an_error(cli, tmp_path):
    import trimesh

    trimesh.creation.box((4.0, 4.0, 0.4)).export(tmp_path / "inches.stl")
    r = cli("predict", tmp_path / "inches.stl", "-m", "permeability")
    assert r.returncode == 0 and "warning" in r.stderr
    r = cli("predict", tmp_path / "inches.stl", "-m", "permeability", "--strict")
    assert r.returncode == 2 and "--strict" in r.stderr and "Traceback" not in r.stderr


def test_a_batch_is_one_line_per_part_with_csv_and_says_what_it_skipped(cli, shapes_dir, tmp_path):
    import shutil

    d = tmp_path / "parts"
    d.mkdir()
    shutil.copy(shapes_dir / "plate.stl", d / "plate.stl")
    shutil.copy(shapes_dir / "square60.stl", d / "square60.stl")
    (d / "drawing.pdf").write_bytes(b"%PDF-1.4\n")
    out = tmp_path / "out.csv"
    r = cli("predict", d, "-m", "permeability", "-m", "acs", "--jobs", "1", "--csv", out, env={"COLUMNS": "200"})
    assert r.returncode == 0, r.stderr
    assert "skipped" in r.stderr and "drawing.pdf: unsupported format .pdf" in r.stderr
    body = [ln for ln in r.stdout.splitlines() if ln.startswith("│")]
    assert len(body) == 2 and "plate.stl" in body[0] and "square60.stl" in body[1]
    assert "reject" in body[1]
    rows = list(csv.DictReader(out.open()))
    assert [row["file"].rsplit("/", 1)[1] for row in rows] == ["plate.stl", "square60.stl"]
    assert rows[0]["method"] == "acs" and rows[1]["decision"] == "reject" and float(rows[1]["c_combined"]) == 0.0
