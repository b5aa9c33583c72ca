from __future__ import annotations

import numpy as np
import pytest

from gazemap.errors import FormatError, MissingFileError
from gazemap.video import VideoReader, VideoWriter, bracket, nearest, probe


def _numbered(i: int, w: int = 96, h: int = 64) -> np.ndarray:
    """A frame whose 8 bars spell the frame number in binary (robust to compression)."""
    img = np.zeros((h, w), np.uint8)
    for bit in range(8):
        if (i >> bit) & 1:
            img[:, bit * (w // 8): (bit + 1) * (w // 8)] = 255
    return img


def _decode_number(img: np.ndarray) -> int:
    w = img.shape[1]
    return sum(1 << bit for bit in range(8)
               if img[:, bit * (w // 8) + 2: (bit + 1) * (w // 8) - 2].mean() > 128)


@pytest.fixture(scope="module")
def numbered_video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "n.mp4"
    with VideoWriter(path, 96, 64, fps=30) as w:
        for i in range(150):
            w.write(_numbered(i), i / 30)
    return path


def test_probe_counts_frames_and_times(numbered_video):
    info = probe(numbered_video)
    assert (info.width, info.height, info.frame_count) == (96, 64, 150)
    np.testing.assert_allclose(info.frame_times - info.frame_times[0], np.arange(150) / 30,
                               atol=1e-4)
    assert abs(info.fps - 30) < 0.01


def test_sequential_decoding_in_order(numbered_video):
    with VideoReader(numbered_video) as r:
        got = [(i, _decode_number(img)) for i, img in r.frames()]
    assert [i for i, _ in got] == list(range(150))
    assert [n for _, n in got] == list(range(150))


def test_gray_frames_are_views_of_the_luma_plane(numbered_video):
    with VideoReader(numbered_video) as r:
        _, img = next(iter(r.frames()))
        assert img.dtype == np.uint8 and img.shape == (64, 96)
        assert not img.flags["OWNDATA"]


@pytest.mark.parametrize("index", [0, 1, 29, 77, 148, 149])
def test_random_access_is_frame_exact(numbered_video, index):
    with VideoReader(numbered_video) as r:
        assert _decode_number(r.read(index)) == index


def test_random_access_in_any_order(numbered_video):
    order = [120, 3, 64, 64, 149, 0, 90]
    with VideoReader(numbered_video) as r:
        assert [_decode_number(r.read(i)) for i in order] == order
        with pytest.raises(IndexError):
            r.read(150)


def test_section_decoding(numbered_video):
    with VideoReader(numbered_video) as r:
        got = [_decode_number(img) for _, img in r.frames(40, 47)]
    assert got == list(range(40, 47))


def test_missing_and_broken_videos(tmp_path, numbered_video):
    with pytest.raises(MissingFileError):
        probe(tmp_path / "none.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00\x01not a video" * 100)
    with pytest.raises(FormatError, match="junk.mp4"):
        probe(junk)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(numbered_video.read_bytes()[:2000])
    with pytest.raises(FormatError, match="cut.mp4"):
        probe(cut)


def test_bracket_exact_weights():
    ft = np.array([0.0, 1.0, 3.0])
    i0, i1, w = bracket(ft, np.array([-1.0, 0.0, 0.25, 1.0, 2.5, 3.0, 9.0]))
    assert i0.tolist() == [0, 0, 0, 1, 1, 2, 2]
    assert i1.tolist() == [0, 0, 1, 2, 2, 2, 2]
    np.testing.assert_allclose(w, [0, 0, 0.25, 0, 0.75, 0, 0])


def test_nearest_with_tolerance():
    ft = np.array([0.0, 1.0, 3.0])
    idx = nearest(ft, np.array([-0.05, 0.4, 0.5, 0.6, 2.1, 3.2, 4.0]), tolerance=0.3)
    assert idx.tolist() == [0, -1, -1, -1, -1, 2, -1]
    assert nearest(ft, np.array([0.4, 0.5, 0.6, 2.1])).tolist() == [0, 0, 1, 2]


def _neon_frame_times() -> np.ndarray:
    """The Neon recording's first frame times (s from the first), or times like them: its
    frame 1 comes 12.6 ms after frame 0, the rest 33.3 ms apart."""
    from conftest import SHARED_DATA

    path = SHARED_DATA / "neon_multipart" / "Neon Scene Camera v1 ps1.time"
    if path.is_file():
        ns = np.fromfile(path, "<u8")[:40].astype(np.int64)
        return (ns - ns[0]) / 1e9
    return np.r_[0.0, 0.0126 + np.arange(39) / 30]


@pytest.mark.parametrize("times", ["neon", "jittered"])
def test_writer_takes_any_increasing_frame_times(tmp_path, times):
    rng = np.random.default_rng(3)
    t = _neon_frame_times() if times == "neon" else np.cumsum(rng.uniform(0.002, 0.08, 40))
    assert np.diff(t).min() < 1 / 30 / 2  # closer than half a frame interval somewhere
    path = tmp_path / "irregular.mp4"
    with VideoWriter(path, 96, 64, fps=30) as w:
        for i, ti in enumerate(t):
            w.write(_numbered(i), ti)
    info = probe(path)
    assert info.frame_count == len(t)
    np.testing.assert_allclose(info.frame_times - info.frame_times[0], t - t[0], atol=1.5 / 90000)
    with VideoReader(path) as r:
        assert [_decode_number(img) for _, img in r.frames(0, len(t))] == list(range(len(t)))
