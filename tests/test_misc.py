from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pytest

import gazemap
from gazemap.cli import main
from gazemap.mapping.cache import ChunkCache, digest, fingerprint_file
from gazemap.progress import ProgressBar


def test_public_surface():
    assert set(gazemap.__all__) == {"CameraModel", "Gaze", "GazemapError", "MapConfig", "MappingResult",
                                    "Recording", "load_aois", "load_reference", "map_keyframe",
                                    "map_recording", "open_recording", "__version__"}
    assert gazemap.__version__
    from gazemap.mapping import map_recording

    assert all(getattr(gazemap, name) is not None for name in gazemap.__all__)
    assert gazemap.map_recording is map_recording
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        gazemap.no_such_name  # noqa: B018
    # the mapping API is loaded on first use: reading recordings stays light
    code = "import sys, gazemap; print('gazemap.mapping.engine' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_synth_list(capsys):
    assert main(["synth", "--list"]) == 0
    out = capsys.readouterr().out.split()
    assert {"calm", "fast", "crowd", "walk"} <= set(out)


def test_progress_bar_reports_rate_and_finishes_the_line():
    buf = io.StringIO()
    bar = ProgressBar("work", stream=buf, min_interval=0.0)
    for i in range(1, 6):
        bar(i, 5)
    text = buf.getvalue()
    assert "5/5 frames" in text and "frames/s" in text and text.endswith("\n")


def test_cache_keys_follow_content(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    a.write_bytes(b"x" * 200_000)
    b.write_bytes(b"x" * 199_999 + b"y")
    assert fingerprint_file(a) != fingerprint_file(b)
    assert digest(np.arange(3), {"k": 1}) == digest(np.arange(3), {"k": 1})
    assert digest(np.arange(3), {"k": 1}) != digest(np.arange(3), {"k": 2})
    cache = ChunkCache(tmp_path / "c", "0" * 64)
    assert cache.load(0) is None
    cache.save(0, {"h0": np.eye(3)})
    np.testing.assert_array_equal(cache.load(0)["h0"], np.eye(3))
    (cache.folder / "chunk_000001.npz").write_bytes(b"broken")
    assert cache.load(1) is None
