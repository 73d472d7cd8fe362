"""Target-estimate MSD against radio message loss (forage, kinematic, reference engine).

``.venv/bin/python scripts/drop_rate_study.py [--seeds 1 2 3] [--out docs/figures/msd_vs_drop_rate.png]``
prints the table and writes the figure shown in the README.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from study_figure import finish_and_save

from fishuav_swarm.config import load_config
from fishuav_swarm.engine.reference import ReferenceEngine

DROP_RATES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)


def msd_for(drop_rate: float, seed: int, steps: int) -> tuple[float, float]:
    engine = ReferenceEngine(load_config("forage", overrides={"swarm": {"drop_rate": drop_rate},
                                                              "mission": {"seed": seed}}), "kinematic")
    rows = [engine.step().metrics for _ in range(steps)]
    return (float(np.mean([r["msd_target_diffusion"] for r in rows[5:]])),
            float(np.mean([r["msd_target_noncooperative"] for r in rows[5:]])))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--steps", type=int, default=300, help="network steps per run (300 = 60 s)")
    parser.add_argument("--out", type=Path, default=Path("docs/figures/msd_vs_drop_rate.png"))
    args = parser.parse_args()
    results = {p: np.array([msd_for(p, s, args.steps) for s in args.seeds]) for p in DROP_RATES}
    print("| drop rate | diffusion MSD m^2 (mean over seeds) | x lossless | non-cooperative MSD m^2 |")
    print("|---|---|---|---|")
    base = results[0.0][:, 0].mean()
    for p, r in results.items():
        print(f"| {p:.1f} | {r[:, 0].mean():.3f} | {r[:, 0].mean() / base:.2f} | {r[:, 1].mean():.3f} |")
    fig = Figure(figsize=(6.4, 4.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    rates = np.array(DROP_RATES)
    for column, label, style in ((0, "ATC diffusion", "o-"), (1, "non-cooperative", "s--")):
        mean = np.array([results[p][:, column].mean() for p in DROP_RATES])
        spread = np.array([results[p][:, column].std() for p in DROP_RATES])
        ax.errorbar(rates, mean, yerr=spread, fmt=style, capsize=3, label=label)
    ax.axhline(1.5 * base, color="grey", ls=":", label="1.5 x lossless diffusion")
    ax.set_xlabel("probability an ATC exchange is lost [1]")
    ax.set_ylabel("target MSD, time average [m²]")
    ax.set_title(f"Estimation error vs radio message loss (forage, N=27, seeds {args.seeds})")
    return finish_and_save(fig, ax, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
