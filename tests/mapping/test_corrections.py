"""Corrections made by hand, as every command that reads a mapping sees them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gazemap.analysis import analyze
from gazemap.cli import main as cli
from gazemap.errors import FormatError
from gazemap.mapping import read_result, write_result
from gazemap.mapping.corrections import apply_corrections, read_corrections, write_corrections


@pytest.fixture()
def out(mapped, tmp_path):
    result, _ = mapped
    return write_result(result, tmp_path / "out")


def test_a_fixation_placed_elsewhere_moves_its_samples_and_the_metrics(out):
    plain = read_result(out)
    fixations = analyze(plain).fixations
    fix = fixations[fixations["reference"] != ""].iloc[0]
    ref = next(r for r in plain.references if r.name != fix["reference"])
    write_corrections(out, [{"onset": fix["onset"], "offset": fix["offset"], "reference": ref.name,
                             "x": ref.size[0] / 2, "y": ref.size[1] / 2}])
    corrected = read_result(out)
    g = corrected.gaze
    span = (g["timestamp"] >= fix["onset"]) & (g["timestamp"] <= fix["offset"]) & (g["status"] == "mapped")
    assert span.sum() > 0  # the fixation's usable samples
    assert (g.loc[span, "reference"] == ref.name).all() and (g.loc[span, "aoi"] == ref.name).all()
    assert np.allclose(g.loc[span, ["ref_x", "ref_y"]].to_numpy(), [ref.size[0] / 2, ref.size[1] / 2])
    assert corrected.run["corrections"] == 1
    hits = corrected.hits()
    assert set(hits.loc[hits["sample"].isin(np.flatnonzero(span)), "aoi"]) == {ref.name}
    before = analyze(plain).aoi_metrics.set_index("aoi")
    after = analyze(corrected).aoi_metrics.set_index("aoi")
    assert after.loc[ref.name, "fixation_count"] == before.loc[ref.name, "fixation_count"] + 1
    assert after.loc[fix["aoi"], "fixation_count"] == before.loc[fix["aoi"], "fixation_count"] - 1


def test_the_command_line_honours_them(out, capsys):
    plain = read_result(out)
    fix = analyze(plain).fixations.iloc[0]
    write_corrections(out, [{"onset": fix["onset"], "offset": fix["offset"], "off_reference": True}])
    assert cli(["analyze", str(out)]) == 0
    import pandas as pd

    metrics = pd.read_csv(out / "aoi_metrics.csv").set_index("aoi")
    base = analyze(plain).aoi_metrics.set_index("aoi")
    assert metrics.loc[fix["aoi"], "fixation_count"] == base.loc[fix["aoi"], "fixation_count"] - 1
    assert cli(["export", str(out), "--format", "csv"]) == 0
    exported = pd.read_csv(out / "export" / "csv" / "gaze.csv")
    span = (exported["timestamp"] >= fix["onset"]) & (exported["timestamp"] <= fix["offset"])
    assert set(exported.loc[span, "status"]) <= {"off_reference", "low_confidence"}


def test_a_new_mapping_keeps_them(mapped, out):
    write_corrections(out, [{"onset": 0.0, "offset": 1.0, "accepted": True}])
    write_result(mapped[0], out)
    assert read_corrections(out) == [{"onset": 0.0, "offset": 1.0, "accepted": True}]


def test_bad_corrections_are_named(out):
    (out / "corrections.json").write_text(json.dumps({"corrections": [{"onset": 1}]}))
    with pytest.raises(FormatError, match=r"corrections.json: correction 1 needs onset, offset"):
        read_result(out)


def test_apply_leaves_unusable_samples_alone(mapped):
    gaze = mapped[0].gaze
    low = gaze.index[gaze["status"] == "low_confidence"]
    t = gaze.loc[low[0], "timestamp"]
    out = apply_corrections(gaze, mapped[0].aois, [{"onset": t, "offset": t, "off_reference": True}])
    assert out.loc[low[0], "status"] == "low_confidence" and gaze is not out
