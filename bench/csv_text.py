"""trajectories.csv formatting: the compiled cells (``outputs._trajectory_text``) against the object arrays and
``repr`` (``outputs._trajectory_text_oracle``), on the blocks of a real run.

A reference run (default: forage, N = 1000, kinematic, seed 2, 10 s) is flown with an in-process ``RunWriter``
whose blocks (25 steps each) are kept; then each block is formatted by both functions, alternating, ``--rounds``
times, and the best CPU time (``time.process_time``) per block of each is printed with the ratio, the text
checked equal. The CSV child of a run of N >= 200 spends its time in this function.

    .venv/bin/python bench/csv_text.py [--scenario forage] [--n 1000] [--duration 10] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from fishuav_swarm import outputs
from fishuav_swarm.config import load_config
from fishuav_swarm.engine import reference


def _record_blocks(scenario: str, n: int, duration: float, seed: int) -> list[list[outputs._Step]]:
    blocks: list[list[outputs._Step]] = []
    original = outputs._trajectory_text

    def keep(held: list[outputs._Step]) -> str:
        blocks.append(held)
        return original(held)

    outputs._trajectory_text = keep
    os.environ[reference.CSV_PROCESS_ENV] = "0"
    try:
        config = load_config(scenario, overrides={"swarm": {"n": n}, "mission": {"seed": seed}})
        with tempfile.TemporaryDirectory() as out:
            reference.run_reference(config, vehicle="kinematic", duration=duration, out_dir=out, show_progress=False,
                                    record=False)
    finally:
        outputs._trajectory_text = original
    return blocks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="forage")
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    blocks = _record_blocks(args.scenario, args.n, args.duration, args.seed)
    outputs._trajectory_text(blocks[0])  # compile / load the kernels
    best = {"oracle": float("inf"), "compiled": float("inf")}
    for _ in range(args.rounds):
        for name, function in (("oracle", outputs._trajectory_text_oracle), ("compiled", outputs._trajectory_text)):
            start = time.process_time()
            texts = [function(held) for held in blocks]
            best[name] = min(best[name], time.process_time() - start)
            if name == "oracle":
                expected = texts
            elif texts != expected:
                raise SystemExit("the compiled text differs from the oracle's")
    rows = sum(len(s.floats) for held in blocks for s in held)
    print(f"{args.scenario} N={args.n}, {len(blocks)} blocks, {rows} rows, load {os.getloadavg()[0]:.1f}")
    for name, seconds in best.items():
        per_block, per_row = 1e3 * seconds / len(blocks), 1e6 * seconds / rows
        print(f"  {name:9s} {per_block:8.1f} ms CPU per block ({per_row:.2f} us per row)")
    print(f"  speed-up {best['oracle'] / best['compiled']:.2f}x; texts equal")


if __name__ == "__main__":
    main()
