# "How many attackers, and which tactic?" (issue 14): the pack scenario with K = 1..4 attackers from its pool
# (west, south, ahead, above), each tactic, dynamic vehicles, 10 seeds per cell (120 runs).
# python -m fishuav_swarm.sweep --plan studies/pack_size.yaml [--workers N]; finished runs are skipped.
scenario: pack
config: null
engine: reference
vehicle: dynamic
duration: null          # T_max = 300 s; a run also ends when the survivors reach the target
layout: packed
seeds: 0:10
set:
  attackers.count: [1, 2, 3, 4]
  attacker.tactic: [nearest, split, intercept]
out: sweeps/pack-size
keep_runs: false
domain_ids: 1:102
