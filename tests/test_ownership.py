"""No command replaces or deletes a file it did not write (gazemap.ownership)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from gazemap.cli import main as cli
from gazemap.errors import ConfigError
from gazemap.ownership import MANIFEST, check_folder, owned_dir, owned_file


def _map(rec: Path, out: Path, cache: Path, *extra: str, refs: list[Path] | None = None) -> int:
    refs = refs if refs is not None else sorted((rec / "references").glob("*.png"))
    args = ["map", str(rec), *sum((["--reference", str(r)] for r in refs), []), "--out", str(out),
            "--cache-dir", str(cache), *extra]
    return cli(args)


def _user_folder(root: Path, rec: Path) -> Path:
    """A folder of the user's: notes and the reference image they mean to map onto."""
    folder = root / "myproject"
    folder.mkdir()
    (folder / "notes.txt").write_text("participant 3, second visit\n")
    ref = sorted((rec / "references").glob("*.png"))[0]
    shutil.copy(ref, folder / "phone.png")
    return folder


def test_map_refuses_a_folder_of_the_users_and_leaves_it_as_it_was(tmp_path, calm_rec, capsys):
    folder = _user_folder(tmp_path, calm_rec)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert _map(calm_rec, folder, tmp_path / "c", refs=[folder / "phone.png"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(folder) in err and "notes.txt" in err and "--force" in err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_map_with_force_writes_beside_the_users_files(tmp_path, calm_rec):
    folder = _user_folder(tmp_path, calm_rec)
    notes = (folder / "notes.txt").read_bytes()
    assert _map(calm_rec, folder, tmp_path / "c", "--force", refs=[folder / "phone.png"]) == 0
    assert (folder / "notes.txt").read_bytes() == notes and (folder / "phone.png").is_file()
    assert (folder / "gaze.csv").is_file() and (folder / "phone" / "homographies.csv").is_file()
    files = json.loads((folder / MANIFEST).read_text())["files"]
    assert "notes.txt" not in files and "phone.png" not in files and files["gaze.csv"] == "map"


def test_remapping_replaces_only_what_mapping_wrote(tmp_path, calm_rec):
    out, cache = tmp_path / "out", tmp_path / "c"
    refs = sorted((calm_rec / "references").glob("*.png"))
    assert _map(calm_rec, out, cache, refs=refs[:2]) == 0
    assert cli(["analyze", str(out)]) == 0 and cli(["report", str(out)]) == 0
    (out / "notes.txt").write_text("mine")
    kept = {n: (out / n).read_bytes() for n in ("fixations.csv", "aoi_metrics.csv", "report.html")}
    old_ref = refs[1].stem
    assert (out / old_ref / "homographies.csv").is_file()
    (out / old_ref / "my_drawing.png").write_bytes(b"x")
    assert _map(calm_rec, out, cache, refs=refs[:1]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert {n: (out / n).read_bytes() for n in kept} == kept  # analyze and report outputs stay
    assert json.loads((out / "run.json").read_text())["references"] == [refs[0].stem]
    # the reference mapped before and not now: what mapping wrote is gone, the rest stays
    left = {p.name for p in (out / old_ref).iterdir()}
    assert "my_drawing.png" in left and "heatmap_samples.png" in left  # the user's; analyze's
    assert not left & {"gaze.csv", "homographies.csv", "reference.png"}


def test_no_input_is_overwritten_even_with_force(tmp_path, calm_rec, capsys):
    rec = tmp_path / "rec"
    shutil.copytree(calm_rec, rec)
    before = {p: p.read_bytes() for p in rec.rglob("*") if p.is_file()}
    assert _map(rec, rec, tmp_path / "c", "--force") == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "input" in err and str(rec / "gaze.csv") in err
    assert {p: p.read_bytes() for p in rec.rglob("*") if p.is_file()} == before


def test_synth_refuses_a_folder_of_the_users(tmp_path, capsys):
    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "thesis.pdf").write_bytes(b"%PDF")
    assert cli(["synth", str(folder), "--seconds", "0.2", "--size", "64x36"]) == 2
    assert "thesis.pdf" in capsys.readouterr().err
    assert sorted(p.name for p in folder.iterdir()) == ["thesis.pdf"]
    assert cli(["synth", str(folder), "--seconds", "0.2", "--size", "64x36", "--force"]) == 0
    assert (folder / "thesis.pdf").read_bytes() == b"%PDF" and (folder / "scene.mp4").is_file()


def test_a_file_gazemap_did_not_write_is_not_replaced(tmp_path):
    target = tmp_path / "gaze.csv"
    target.write_text("the user's own\n")
    with pytest.raises(ConfigError, match="not written by gazemap"):
        with owned_file(target, "export") as tmp:
            tmp.write_text("ours")
    assert target.read_text() == "the user's own\n"
    with owned_file(tmp_path / "new.csv", "export") as tmp:
        tmp.write_text("ours")
    with owned_file(tmp_path / "new.csv", "export") as tmp:  # ours now: replaced
        tmp.write_text("ours again")
    assert (tmp_path / "new.csv").read_text() == "ours again"
    assert json.loads((tmp_path / MANIFEST).read_text())["files"] == {"new.csv": "export"}


def test_an_older_output_without_a_manifest_is_recognised(tmp_path):
    out = tmp_path / "old"
    (out / "a").mkdir(parents=True)
    (out / "run.json").write_text(json.dumps({"gazemap_version": "0.1.0", "references": ["a"]}))
    for name in ("gaze.csv", "scene_gaze.csv", "aois.json", "a/gaze.csv", "a/homographies.csv"):
        (out / name).write_text("old")
    (out / "notes.txt").write_text("mine")
    check_folder(out, "map")  # no error
    with owned_dir(out, "map") as tmp:
        (tmp / "b").mkdir()
        for name in ("gaze.csv", "run.json", "b/gaze.csv"):
            (tmp / name).write_text("new")
    assert (out / "notes.txt").read_text() == "mine" and (out / "gaze.csv").read_text() == "new"
    assert not (out / "a").exists() and (out / "b" / "gaze.csv").read_text() == "new"


def test_a_failed_write_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "out"
    with owned_dir(out, "map") as tmp:
        (tmp / "gaze.csv").write_text("first")
    with pytest.raises(RuntimeError), owned_dir(out, "map") as tmp:
        (tmp / "gaze.csv").write_text("second")
        raise RuntimeError("interrupted")
    assert (out / "gaze.csv").read_text() == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_no_command_replaces_another_commands_files(tmp_path, calm_rec, capsys):
    """A synthetic recording is synth's: map, even with --force, does not write its
    gaze.csv over the recording's; export does not either."""
    other = tmp_path / "other"
    shutil.copytree(calm_rec, other)
    before = (other / "gaze.csv").read_bytes()
    ref = sorted((calm_rec / "references").glob("*.png"))[0]
    for extra in ((), ("--force",)):
        assert _map(calm_rec, other, tmp_path / "c", *extra, refs=[ref]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "gaze.csv" in err and "did not write" in err
    assert (other / "gaze.csv").read_bytes() == before
    with pytest.raises(ConfigError, match="not written by gazemap"):
        with owned_file(other / "gaze.csv", "export") as tmp:
            tmp.write_text("x")
    assert (other / "gaze.csv").read_bytes() == before
