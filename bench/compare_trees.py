"""Whether two source trees map alike: every scene mapped by the tree at ``--base`` (a
commit, checked out as a git worktree) and by this one, their ``gaze.csv`` and
``<reference>/homographies.csv`` compared byte for byte, and their times beside.

    python bench/compare_trees.py --base COMMIT [--scenes calm fast crowd walk closeup]
                                  [--seconds 6] [--seed 1] [--out bench_out/trees]

A change meant to leave behaviour as it was (a move of code, a rename) must print
"identical" for every scene.  Each scene is rendered once by this tree into ``--out``;
both trees map it in fresh processes, with every reference and no cache.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_JOB = """
import sys
from pathlib import Path
from gazemap import open_recording
from gazemap.mapping import map_recording, write_result
from gazemap.references import load_reference
import gazemap
rec, out = Path(sys.argv[1]), Path(sys.argv[2])
assert Path(gazemap.__file__).is_relative_to(sys.argv[3]), gazemap.__file__  # the tree asked for
refs = [load_reference(p) for p in sorted((rec / "references").glob("*.png"))]
write_result(map_recording(open_recording(rec), refs), out)
"""


def _map(src: Path, rec: Path, out: Path) -> float:
    t = time.perf_counter()
    env = {"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"}
    done = subprocess.run([sys.executable, "-c", _JOB, str(rec), str(out), str(src)], env=env,
                          capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"mapping {rec} with {src} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - t


def _differences(a: Path, b: Path) -> list[str]:
    names = ["gaze.csv"] + sorted(p.relative_to(a).as_posix() for p in a.glob("*/homographies.csv"))
    diff = []
    for name in names:
        x, y = (a / name), (b / name)
        if not y.is_file() or x.read_bytes() != y.read_bytes():
            lines = list(zip(x.read_text().splitlines(), y.read_text().splitlines() if y.is_file() else [],
                             strict=False))
            first = next((k for k, (u, v) in enumerate(lines) if u != v), len(lines))
            diff.append(f"{name} (line {first + 1})")
    return diff


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the commit to compare with")
    ap.add_argument("--scenes", nargs="+", default=["calm", "fast", "crowd", "walk", "closeup"])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out/trees"))
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    from gazemap.synth import SynthOptions, synthesize

    out = args.out.resolve()
    base = out / "base_tree"
    if base.exists():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base], check=True,
                   capture_output=True)
    try:
        print("| scene | base s | this s | outputs |\n|---|---|---|---|")
        for scene in args.scenes:
            rec = out / "rec" / f"{scene}_{args.seed}_{args.seconds:g}s"
            if not rec.exists():
                synthesize(rec, SynthOptions(scene=scene, seconds=args.seconds, seed=args.seed))
            times = [_map(src, rec, out / tag / scene) for tag, src in
                     (("base", base / "src"), ("this", ROOT / "src"))]
            diff = _differences(out / "base" / scene, out / "this" / scene)
            print(f"| {scene} | {times[0]:.1f} | {times[1]:.1f} | "
                  f"{'identical' if not diff else 'differ: ' + ', '.join(diff)} |", flush=True)
            for tag in ("base", "this"):
                subprocess.run(["rm", "-rf", str(out / tag / scene)], check=True)
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)


if __name__ == "__main__":
    main()
