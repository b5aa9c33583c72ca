from __future__ import annotations

from pathlib import Path

import pytest

from gazemap.synth import SynthOptions, synthesize

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _render(root: Path, scene: str, seconds: float = 2.0, size: tuple[int, int] = (320, 180),
            seed: int = 0) -> Path:
    out = root / f"{scene}_{size[0]}_{seed}"
    if not out.exists():
        synthesize(out, SynthOptions(scene=scene, seconds=seconds, width=size[0], height=size[1],
                                     seed=seed))
    return out


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("synth")


@pytest.fixture(scope="session")
def calm_rec(synth_root: Path) -> Path:
    return _render(synth_root, "calm")


@pytest.fixture(scope="session")
def crowd_rec(synth_root: Path) -> Path:
    return _render(synth_root, "crowd", seconds=3.0)


@pytest.fixture(scope="session")
def render(synth_root: Path):
    def make(scene: str, **kw) -> Path:
        return _render(synth_root, scene, **kw)

    return make


@pytest.fixture(scope="session")
def small(render):
    """A 3 s calm clip at 640x360, large enough to map."""
    return render("calm", seconds=3.0, size=(640, 360), seed=5)


@pytest.fixture(scope="session")
def mapped(small):
    """(MappingResult, references) of ``small``."""
    from gazemap import open_recording
    from gazemap.mapping import map_recording
    from gazemap.references import load_reference

    refs = [load_reference(p) for p in sorted((small / "references").glob("*.png"))]
    return map_recording(open_recording(small), refs), refs
