"""The study file: what it may say, and errors that name the file, the line and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from gazemap.batch import read_study
from gazemap.cli import main as cli
from gazemap.errors import ConfigError, FormatError


def _study(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


@pytest.fixture()
def folders(tmp_path: Path) -> Path:
    for name in ("rec/p01", "rec/p02", "other/p01"):
        (tmp_path / name).mkdir(parents=True)
    (tmp_path / "refs").mkdir()
    for name in ("poster.png", "shelf.png"):
        (tmp_path / "refs" / name).write_bytes(b"")
    return tmp_path


def test_two_lines_make_a_study(folders):
    study = read_study(_study(folders, 'recordings = ["rec/*"]\nreferences = ["refs/*.png"]\n'))
    assert [p.name for p in study.recordings] == ["p01", "p02"]
    refs = tuple(str(folders / "refs" / n) for n in ("poster.png", "shelf.png"))
    assert study.recordings[0].references == refs
    assert study.recordings[0].route == {"path": str(folders / "rec" / "p01")}
    assert (study.report, study.exports, study.task_frames, study.tracker) == (True, (), 300, {})


def test_recording_tables_override_and_define(folders):
    (folders / "gaze.tsv").write_text("t\tx\ty\n")
    (folders / "scene.mp4").write_bytes(b"")
    study = read_study(_study(folders, """
recordings = ["rec/*"]
references = ["refs/*.png"]
occlusion = "off"
[tracker]
chunk_frames = 60
[recording.p02]
references = ["refs/shelf.png"]
start = 5
end = 65.5
fixations = "idt"
[recording.extra]
gaze = "gaze.tsv"
video = "scene.mp4"
columns = "time=t,x=x,y=y"
time_unit = "ms"
offset = -92.458
"""))
    p01, p02, extra = study.recordings
    assert (p01.occlusion, p01.fixations, p01.start) == ("off", "ivt", None)
    assert p02.references == (str(folders / "refs" / "shelf.png"),)
    assert (p02.start, p02.end, p02.fixations, p02.occlusion) == (5.0, 65.5, "idt", "off")
    assert extra.route["generic"]["offset"] == -92.458
    assert extra.route["generic"]["columns"] == {"time": "t", "x": "x", "y": "y"}
    assert extra.route["generic"]["time_unit"] == "ms"
    assert study.tracker == {"chunk_frames": 60}


def test_same_folder_names_are_told_apart(folders):
    text = 'recordings = ["rec/p01", "other/p01"]\nreferences = ["refs/poster.png"]\n'
    study = read_study(_study(folders, text))
    assert [p.name for p in study.recordings] == ["rec_p01", "other_p01"]


@pytest.mark.parametrize("text, expected", [
    ('recordings = ["rec/*"]\nreferences = ["refs/*.png"]\nocclusion = "sometimes"\n',
     "line 3: occlusion: must be one of auto, off"),
    ('recordings = ["rec/*"]\nreferences = ["refs/*.png"]\n\ncolour = "red"\n',
     "line 4: colour: unknown key"),
    ('recordings = "rec/*"\nreferences = ["refs/*.png"]\n', "line 1: recordings: must be a list"),
    ('recordings = ["rec/*"]\nreferences = ["pics/*.png"]\n',
     "line 2: references: 'pics/*.png' names no file"),
    ('recordings = ["rec/*"]\nreferences = ["refs/*.png"]\n[recording."a/b"]\ngaze = "g.csv"\n',
     "line 3: recording.a/b: a recording's name is its output folder's"),
    ('recordings = ["rec/*"]\nreferences = ["refs/*.png"]\n[tracker]\nchunk_frame = 60\n',
     "line 4: tracker.chunk_frame: is not a tracker setting"),
    ('recordings = ["rec/*"]\nreferences = ["refs/*.png"]\n[recording.p02]\nstart = 10\nend = 5\n',
     "line 5: recording.p02.end: must be after start"),
    ('recordings = ["rec/*"]\nreferences = ["refs/*.png"]\n[recording.p02]\nspeed = 2\n',
     "line 4: recording.p02.speed: unknown key"),
    ('recordings = ["rec/*"]\nreferences = ["refs/*.png"]\nexports = ["xlsx"]\n',
     "line 3: exports: 'xlsx' is not one of csv, parquet, eyetrace"),
])
def test_errors_name_line_and_key(folders, text, expected):
    path = _study(folders, text)
    with pytest.raises(ConfigError) as info:
        read_study(path)
    assert str(info.value).startswith(f"{path}: {expected}")


def test_bad_toml_names_its_line(folders):
    path = _study(folders, 'recordings = ["rec/*"]\nreferences = ["refs/*.png"\nreport = true\n')
    with pytest.raises(FormatError, match=r"study.toml: not valid TOML: .*line 3"):
        read_study(path)


def test_cli_bad_study_one_line_exit_2(folders, capsys):
    path = _study(folders, 'recordings = ["rec/*"]\nreferences = ["refs/*.png"]\nreport = "yes"\n')
    assert cli(["batch", str(path), "--out", str(folders / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"gazemap: error: {path}: line 3: report: must be true or false, not 'yes'"
    assert not (folders / "out").exists()


def test_keyframe_recordings_need_no_references(folders):
    study = read_study(_study(folders, """
recordings = ["rec/*"]
references = ["refs/poster.png"]
[recording.p01]
keyframe = 120
method = "chain"
aois = "refs/shelf.png"
"""))
    p01, p02 = study.recordings
    assert (p01.keyframe, p01.method, p01.references) == (120, "chain", ())
    assert p01.aois == str(folders / "refs" / "shelf.png")
    assert (p02.keyframe, p02.method) == (None, "anchor")


def test_chain_needs_a_keyframe(folders):
    path = _study(folders, 'recordings = ["rec/*"]\nreferences = ["refs/*.png"]\nmethod = "chain"\n')
    with pytest.raises(ConfigError, match="line 3: method: the chain method maps onto a keyframe"):
        read_study(path)
