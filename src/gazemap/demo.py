"""``make demo``: synthesize a small gallery recording and run the main job on it."""

from __future__ import annotations

import sys
from pathlib import Path

from .cli import main as cli


def run(out: Path) -> int:
    rec = out / "recording"
    steps = [
        ["synth", str(rec), "--scene", "calm", "--seconds", "10", "--size", "1280x720"],
        ["info", str(rec)],
    ]
    for step in steps:
        print(f"\n$ gazemap {' '.join(step)}", flush=True)
        code = cli(step)
        if code:
            return code
    print(f"\ndemo outputs are in {out.resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1] if len(sys.argv) > 1 else "demo_out")))
