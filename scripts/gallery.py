"""The README's scenario gallery: one small top view per scenario (docs/figures/gallery/NAME.png).

Flies every scenario with the reference engine (kinematic vehicles, seed 1, at most 150 s, no bag or GIF), then
crops the top view (x-y) out of the run's trajectories_3d.png and shrinks it.

    .venv/bin/python scripts/gallery.py [--scenarios forage,evade,...] [--runs DIR] [--width 300]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from PIL import Image

from fishuav_swarm.config import scenario_names

ROOT = Path(__file__).resolve().parents[1]
TOP_VIEW = (0.50, 0.06, 0.95, 0.93)  # the right panel of trajectories_3d.png, as fractions of the figure


def fly(scenario: str, run_dir: Path) -> Path:
    subprocess.run([sys.executable, "-m", "fishuav_swarm.run", "--engine", "reference", "--scenario", scenario,
                    "--seed", "1", "--vehicle", "kinematic", "--duration", "150", "--no-animation", "--no-record",
                    "--quiet", "--out", str(run_dir)], check=True, cwd=ROOT)
    return run_dir / "figures" / "trajectories_3d.png"


def thumbnail(figure: Path, out: Path, width: int) -> None:
    image = Image.open(figure)
    w, h = image.size
    left, top, right, bottom = TOP_VIEW
    crop = image.crop((int(left * w), int(top * h), int(right * w), int(bottom * h)))
    crop.thumbnail((width, width * 2))
    out.parent.mkdir(parents=True, exist_ok=True)
    crop.save(out, optimize=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(scenario_names()))
    parser.add_argument("--runs", type=Path, default=Path("/tmp/fishuav-gallery"), help="run directories")
    parser.add_argument("--width", type=int, default=300, help="thumbnail width, px")
    parser.add_argument("--reuse", action="store_true", help="use existing run directories")
    args = parser.parse_args(argv)
    for scenario in args.scenarios.split(","):
        figure = args.runs / scenario / "figures" / "trajectories_3d.png"
        if not (args.reuse and figure.exists()):
            figure = fly(scenario, args.runs / scenario)
        thumbnail(figure, ROOT / "docs" / "figures" / "gallery" / f"{scenario}.png", args.width)
        print(f"docs/figures/gallery/{scenario}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
