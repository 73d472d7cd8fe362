"""Honest agents' target error with one liar among 27: plain ATC vs the resilient (gated) combine.

``.venv/bin/python scripts/liar_study.py [--liar 13] [--out docs/figures/liar_resilient.png]``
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


def honest_error(liar: int, resilient: bool, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    overrides = {"swarm": {"liar": liar, "resilient_combine": resilient}, "mission": {"seed": seed}}
    engine = ReferenceEngine(load_config("forage", overrides=overrides), "kinematic")
    target = np.asarray(engine.config.mission.target)
    t, err = [], []
    for _ in range(steps):
        record = engine.step()
        t.append(record.t)
        err.append(np.linalg.norm(record.w_food[record.ids != liar] - target, axis=1).mean())
    return np.array(t), np.array(err)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--liar", type=int, default=13)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--steps", type=int, default=450)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/liar_resilient.png"))
    args = parser.parse_args()
    fig = Figure(figsize=(6.8, 4.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    cases = ((-1, False, "no liar, plain ATC"), (args.liar, False, f"liar {args.liar}, plain ATC"),
             (args.liar, True, f"liar {args.liar}, resilient combine"))
    for liar, resilient, label in cases:
        t, err = honest_error(liar, resilient, args.seed, args.steps)
        ax.plot(t, err, label=label)
        print(f"{label:32s} mean honest error after 10 s: {err[t >= 10].mean():.2f} m, max {err[t >= 10].max():.2f} m")
    ax.axhline(2.0, color="grey", ls=":", label="2 m")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("mean honest-agent target error [m]")
    ax.set_title("One spoofing agent among 27 (forage, kinematic)")
    ax.set_yscale("log")
    return finish_and_save(fig, ax, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
