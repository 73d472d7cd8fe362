"""How often the diffusion nodes must create a new exchange subscription: the radio graph's churn vs N.

    .venv/bin/python scripts/subscription_churn.py [--n 27,81,243] [--steps 100] [--cache 4]

Flies the reference engine (evade, kinematic, seed 7) and replays, per agent, the diffusion node's rule
(``DiffusionNode._subscribe_neighbors``: subscribe to every current neighbour, keep the ``--cache`` most recent
former ones, drop the rest) on the engine's radio graph. Prints subscriptions created per tick (each one is a
DDS discovery event with every process of the graph) and the mean number held per agent.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np

from fishuav_swarm.config import load_config
from fishuav_swarm.engine.reference import ReferenceEngine


def churn(n: int, steps: int, cache: int) -> dict[str, float]:
    engine = ReferenceEngine(load_config("evade", overrides={"swarm": {"n": n}}), "kinematic")
    held: dict[int, collections.OrderedDict[int, None]] = {k: collections.OrderedDict() for k in range(n)}
    created, held_counts = [], []
    for _ in range(steps):
        record = engine.step()
        adjacency = np.asarray(record.adjacency, dtype=bool)
        ids = np.asarray(record.ids)
        new = 0
        for row, k in enumerate(ids):
            subs = held[int(k)]
            current = [int(ids[c]) for c in np.flatnonzero(adjacency[row]) if c != row]
            for sender in current:
                if sender in subs:
                    subs.move_to_end(sender)
                else:
                    subs[sender] = None
                    new += 1
            former = [s for s in subs if s not in set(current)]
            for sender in former[:max(0, len(former) - cache)]:
                del subs[sender]
        created.append(new)
        held_counts.append(np.mean([len(held[int(k)]) for k in ids]))
    return {"n": n, "created_first_tick": created[0], "created_per_tick": float(np.mean(created[1:])),
            "created_per_agent_per_tick": float(np.mean(created[1:])) / n,
            "held_per_agent": float(np.mean(held_counts))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", default="27,81,243")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--cache", type=int, default=4)
    args = parser.parse_args()
    print("| N | created at step 0 | created per tick after | per agent per tick | held per agent |")
    print("|---:|---:|---:|---:|---:|")
    for n in (int(x) for x in args.n.split(",")):
        r = churn(n, args.steps, args.cache)
        print(f"| {n} | {r['created_first_tick']} | {r['created_per_tick']:.2f} "
              f"| {r['created_per_agent_per_tick']:.3f} | {r['held_per_agent']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
