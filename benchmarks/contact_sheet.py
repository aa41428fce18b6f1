"""Contact sheet of every PNG one demo and one ``plan --figures`` run write (issue 15: look at them all).

Usage::

    python benchmarks/contact_sheet.py [--out tests/artifacts/contact_sheet.png] [--keep DIR]

Runs ``mts-gcs demo --headless --sim-time`` (scenario II, seed 1; the same run at any machine
speed) and ``mts-gcs plan scenarios/scenario-1.json --figures`` in a scratch folder, then tiles
all PNGs with their file names into one image.  About a minute on a warm numba cache.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def mts_gcs(*args: str) -> None:
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "gcs.cli.main", *args], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=900)
    if r.returncode != 0:
        raise SystemExit(f"mts-gcs {' '.join(args)} failed ({r.returncode}): {r.stderr[-1500:]}")


def contact_sheet(pngs: list[Path], out: Path, columns: int = 3) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    rows = -(-len(pngs) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(7 * columns, 5.6 * rows))
    for ax in axes.ravel():
        ax.axis("off")
    for ax, p in zip(axes.ravel(), pngs, strict=False):
        ax.imshow(mpimg.imread(p))
        ax.set_title(f"{p.parent.name}/{p.name}", fontsize=11)
    fig.suptitle("mts-gcs: every figure of one demo (scenario II, seed 1) and one plan --figures (scenario I)",
                 fontsize=14)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=70)
    plt.close(fig)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "tests" / "artifacts" / "contact_sheet.png"))
    ap.add_argument("--keep", default=None, help="scratch folder to keep (default: a temporary one)")
    args = ap.parse_args()
    scratch = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="mts-sheet-"))
    demo, plan = scratch / "demo", scratch / "plan"
    mts_gcs("demo", "--headless", "--sim-time", "--speedup", "50", "--seed", "1", "--run-dir", str(demo))
    mts_gcs("plan", str(ROOT / "scenarios" / "scenario-1.json"), "--seed", "1", "--out", str(scratch / "plan.json"),
            "--figures", str(plan), "--quiet")
    pngs = sorted(demo.glob("*.png")) + sorted(plan.glob("*.png"))
    print(f"wrote {contact_sheet(pngs, Path(args.out))} ({len(pngs)} figures)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
